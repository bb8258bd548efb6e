"""The report's figures (PNG, matplotlib Agg): route x–y plots by category (Appendix C),
normalized-heading histograms (Figs. 5.21–5.22), interval charts by category (Figs. 5.12,
5.16, 5.28, 5.35)."""

from __future__ import annotations

import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
import psycopg
from matplotlib.figure import Figure

from service.stats.bands import BandProfile
from service.stats.descriptive import category_sort_key

OSM_ATTRIBUTION = "© OpenStreetMap contributors, ODbL"
UNIT_LABEL = {0.01905: "uu", 1.0: "m"}
METRIC_LABEL = {
    "cd": "CD (path length / straight-line distance)",
    "ccd": "CCD (radians)",
    "mcdd": "MCDD (radians per unit of normalized distance)",
    "nrd_r": "NRD mean resultant length R",
    "hrl": "HRL (100 × mean normalized heading run length)",
}
_COLORS = {
    "H1": "tab:blue",
    "H2": "tab:orange",
    "H3": "tab:green",
    "H4": "tab:purple",
    "BOT": "black",
    "IIA": "tab:red",
}


def unit_label(unit_m: float) -> str:
    for k, v in UNIT_LABEL.items():
        if abs(unit_m - k) < 1e-9:
            return v
    return f"units of {unit_m:g} m"


def is_osm(terrain: dict[str, Any]) -> bool:
    """A terrain imported from OpenStreetMap (its source says so, or it is georeferenced)."""
    src = (terrain.get("source") or "").lower()
    return int(terrain.get("srid") or 0) != 0 or "osm" in src or "openstreetmap" in src


def _color(cat: str) -> str:
    return _COLORS.get(cat, "tab:gray")


def _save(fig: Figure, path: Path, terrain: dict[str, Any]) -> Path:
    if is_osm(terrain):
        fig.text(0.99, 0.005, OSM_ATTRIBUTION, ha="right", va="bottom", fontsize=7, color="dimgray")
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def route_figures(conn: psycopg.Connection, terrain: dict[str, Any], out_dir: Path) -> list[Path]:
    """One figure per route configuration: a panel per category, BOT runs drawn in each."""
    # The planned path where there is one (a followed route walks exactly it), else the
    # observed track; simplified to a fraction of the terrain's size, which a figure cannot
    # tell apart, so a report over millions of observations stays quick.
    rows = conn.execute(
        "WITH ext AS (SELECT greatest(ST_XMax(e) - ST_XMin(e), ST_YMax(e) - ST_YMin(e)) AS size"
        "   FROM (SELECT ST_Extent(geom) AS e FROM iia.navpoint WHERE terrain_id = %(t)s) x),"
        " tracks AS ("
        "  SELECT r.route_config_id AS cfg, coalesce(rc.name, 'no route configuration') AS name,"
        "   r.category, r.id,"
        "   ST_Simplify(ST_Force2D(coalesce(r.geom, (SELECT ST_MakeLine(o.geom ORDER BY o.seq)"
        "     FROM iia.observation o WHERE o.run_id = r.id))),"
        "     coalesce((SELECT size FROM ext), 0) / 4000.0) AS g"
        "  FROM iia.run r LEFT JOIN iia.route_config rc ON rc.id = r.route_config_id"
        "  WHERE r.terrain_id = %(t)s"
        "   AND EXISTS (SELECT 1 FROM iia.observation o WHERE o.run_id = r.id))"
        " SELECT cfg, name, category, id,"
        "  ARRAY(SELECT ST_X(d.geom) FROM ST_DumpPoints(g) d ORDER BY d.path),"
        "  ARRAY(SELECT ST_Y(d.geom) FROM ST_DumpPoints(g) d ORDER BY d.path)"
        " FROM tracks WHERE g IS NOT NULL ORDER BY cfg NULLS LAST, id",
        {"t": terrain["id"]},
    ).fetchall()
    configs: dict[tuple[int | None, str], dict[str, list[tuple[int, Any, Any]]]] = {}
    for cfg, name, cat, rid, xs, ys in rows:
        configs.setdefault((cfg, name), {}).setdefault(cat, []).append((rid, xs, ys))
    unit = unit_label(float(terrain["unit_m"]))
    paths = []
    used: set[str] = set()
    for (cfg, name), by_cat in configs.items():
        cats = sorted((c for c in by_cat if c != "BOT"), key=category_sort_key) or ["BOT"]
        ncol = min(len(cats), 3)
        nrow = -(-len(cats) // ncol)
        fig, axes = plt.subplots(nrow, ncol, figsize=(5.6 * ncol, 5.0 * nrow), squeeze=False)
        for ax, cat in zip(axes.flat, cats, strict=False):
            runs = by_cat[cat]
            # One legend entry per category, not per run: a category may have hundreds.
            for k, (rid, xs, ys) in enumerate(runs):
                label = f"{cat} run {rid}" if len(runs) == 1 else f"{cat}: {len(runs)} runs"
                alpha = 0.8 if len(runs) < 10 else 0.35
                ax.plot(
                    xs, ys, lw=1.0, color=_color(cat), alpha=alpha, label=label if k == 0 else None
                )
            if cat != "BOT":
                for k, (_rid, xs, ys) in enumerate(by_cat.get("BOT", [])):
                    ax.plot(
                        xs, ys, lw=1.4, ls="--", color="black", label="BOT (A*)" if k == 0 else None
                    )
            first = by_cat[cat][0]
            ax.plot(first[1][0], first[2][0], "o", color="green", label="start")
            ax.plot(first[1][-1], first[2][-1], "s", color="red", label="destination")
            ax.set_title(f"{terrain['name']} – {name} – category {cat}", fontsize=9)
            ax.set_xlabel(f"x ({unit})")
            ax.set_ylabel(f"y ({unit})")
            ax.set_aspect("equal", adjustable="datalim")
            ax.ticklabel_format(useOffset=False, style="plain")
            ax.tick_params(axis="x", labelrotation=30, labelsize=7)
            ax.tick_params(axis="y", labelsize=7)
            ax.grid(True, lw=0.3)
            ax.legend(fontsize=6, loc="best")
        for ax in list(axes.flat)[len(cats) :]:
            ax.set_visible(False)
        fig.tight_layout()
        # Named after the configuration (stable across reloads of the terrain), made safe
        # for a file name; the id keeps two names that clean up alike apart.
        clean = re.sub(r"[^A-Za-z0-9._-]+", "_", name).strip("._")[:80] or "config"
        slug = f"route_{clean}" if cfg is not None else "route_none"
        if slug in used:
            slug = f"{slug}_{cfg}"
        used.add(slug)
        paths.append(_save(fig, out_dir / f"{slug}.png", terrain))
    return paths


#: Runs per category whose samples the heading histograms pool.
HISTOGRAM_RUNS = 10


def heading_histograms(
    conn: psycopg.Connection, terrain: dict[str, Any], out_dir: Path
) -> list[Path]:
    """Histograms of the normalized heading (heading − H_SL, moving samples) per category."""
    runs = conn.execute(
        "SELECT run_id, category, h_sl_deg FROM iia.terrain_run_metrics(ARRAY[%s])"
        " WHERE h_sl_deg IS NOT NULL ORDER BY run_id",
        (terrain["id"],),
    ).fetchall()
    # At most HISTOGRAM_RUNS runs per category (the first by id): the pooled shape is stable
    # long before that, and the per-sample headings are a window computation per run.
    chosen: dict[str, list[tuple[int, float]]] = {}
    for run_id, cat, h_sl in runs:
        if len(chosen.setdefault(cat, [])) < HISTOGRAM_RUNS:
            chosen[cat].append((run_id, h_sl))
    ids = [rid for v in chosen.values() for rid, _ in v]
    cats = [c for c, v in chosen.items() for _ in v]
    hsl = [h for v in chosen.values() for _, h in v]
    # run_id = ANY(constant array) reaches the observation partitions through the per-run
    # windows of iia.observation_step; a join with the runs would not.
    counted = conn.execute(
        "SELECT r.category, width_bucket(degrees(iia.wrap_rad(s.heading_rad - radians(r.h_sl))),"
        " -180, 180, 36) AS bin, count(*)"
        " FROM iia.observation_step s"
        " JOIN unnest(%s::bigint[], %s::text[], %s::float8[]) AS r (run_id, category, h_sl)"
        " ON r.run_id = s.run_id"
        " WHERE s.run_id = ANY(%s::bigint[]) AND s.moving GROUP BY 1, 2",
        (ids, cats, hsl, ids),
    ).fetchall()
    hist: dict[str, np.ndarray] = {}
    for cat, b, n in counted:
        h = hist.setdefault(cat, np.zeros(36))
        h[min(max(int(b), 1), 36) - 1] += n  # 180° itself falls in the last bin
    rows = [(cat, h) for cat, h in hist.items()]
    if not rows:
        return []
    rows = sorted(rows, key=lambda r: category_sort_key(r[0]))
    ncol = min(len(rows), 3)
    nrow = -(-len(rows) // ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.6 * ncol, 3.6 * nrow), squeeze=False)
    bins = np.linspace(-180, 180, 37)
    for ax, (cat, counts) in zip(axes.flat, rows, strict=False):
        n_runs = len(chosen[cat])
        label = f"{cat}: {int(counts.sum())} samples of {n_runs} runs"
        ax.hist(bins[:-1], bins=bins, weights=counts, color=_color(cat), alpha=0.85, label=label)
        ax.set_xlim(-180, 180)
        ax.set_xticks(range(-180, 181, 90))
        ax.set_xlabel("normalized heading (degrees from straight-line heading)")
        ax.set_ylabel("observations")
        ax.set_title(f"Normalized route direction – {cat}", fontsize=9)
        ax.legend(fontsize=7)
    for ax in list(axes.flat)[len(rows) :]:
        ax.set_visible(False)
    fig.tight_layout()
    return [_save(fig, out_dir / "heading_histograms.png", terrain)]


def interval_charts(
    stat_rows: Sequence[dict[str, Any]],
    profiles: Sequence[BandProfile],
    terrain: dict[str, Any],
    out_dir: Path,
    metrics: Sequence[str],
) -> list[Path]:
    """Per metric: the interval and estimate of every category, with the human bands."""
    paths = []
    styles = {"reference": ("tab:green", 0.12), "published": ("tab:orange", 0.0)}
    for metric in metrics:
        rows = [
            r
            for r in stat_rows
            if r["metric"] == metric and r["interval"] and "lower" in r["interval"]
        ]
        if not rows:
            continue
        fig, ax = plt.subplots(figsize=(max(5.0, 0.75 * len(rows) + 2.5), 4.2))
        xs = np.arange(len(rows))
        for x, r in zip(xs, rows, strict=True):
            iv = r["interval"]
            ax.vlines(x, iv["lower"], iv["upper"], color=_color(r["category"]), lw=2.5)
            ax.plot(x, iv["estimate"], "o", color=_color(r["category"]))
            for y in (iv["lower"], iv["upper"]):
                ax.annotate(
                    f"{y:.3g}",
                    (x, y),
                    xytext=(6, 0),
                    textcoords="offset points",
                    fontsize=6,
                    va="center",
                )
        ax.plot(
            [],
            [],
            "o-",
            color="gray",
            label=f"{rows[0]['interval']['method']} interval and estimate",
        )
        for prof in profiles:
            band = prof.bands.get(metric)
            if band is None:
                continue
            color, alpha = styles.get(prof.name, ("tab:gray", 0.0))
            if alpha:
                ax.axhspan(
                    band.lower,
                    band.upper,
                    color=color,
                    alpha=alpha,
                    label=f"{prof.name} human band",
                )
            else:
                ax.axhline(band.lower, color=color, ls=":", label=f"{prof.name} human band")
                ax.axhline(band.upper, color=color, ls=":")
        ax.set_xticks(xs, [r["category"] for r in rows])
        ax.set_xlabel("category")
        ax.set_ylabel(METRIC_LABEL.get(metric, metric))
        ax.set_title(
            f"Confidence intervals of {metric.upper()} by category – {terrain['name']}", fontsize=9
        )
        ax.grid(True, axis="y", lw=0.3)
        ax.legend(fontsize=7, loc="best")
        fig.tight_layout()
        paths.append(_save(fig, out_dir / f"intervals_{metric}.png", terrain))
    return paths
