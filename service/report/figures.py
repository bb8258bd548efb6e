"""The report's figures (PNG, matplotlib Agg): route maps per configuration over the walkable
network (Appendix C), normalized-heading histograms (Figs. 5.21–5.22), interval charts by
category (Figs. 5.12, 5.16, 5.28, 5.35). Each figure is built by a function that returns it
(`route_figure_list`, `heading_histogram_figure`, `interval_figure`) and saved by another."""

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

from service.attribution import OSM_ATTRIBUTION, is_osm
from service.metric_catalogue import title
from service.stats.bands import BandProfile
from service.stats.groups import category_sort_key

UNIT_LABEL = {0.01905: "uu", 1.0: "m"}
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


def terrain_is_osm(terrain: dict[str, Any]) -> bool:
    """A terrain (a row of iia.terrain) whose data carries the OSM notice."""
    return is_osm(terrain.get("source"), int(terrain.get("srid") or 0))


def _color(cat: str) -> str:
    return _COLORS.get(cat, "tab:gray")


def _save(fig: Figure, path: Path, terrain: dict[str, Any]) -> Path:
    if terrain_is_osm(terrain):
        fig.text(0.99, 0.005, OSM_ATTRIBUTION, ha="right", va="bottom", fontsize=7, color="dimgray")
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


#: Reachspecs drawn behind a route map, at most (those in its frame).
NETWORK_CAP = 40_000
#: A trace that ends farther than this share of the configuration's straight line from the
#: destination gets an "end of trace" mark: it did not arrive.
SHORT_END = 0.05
CATEGORY_LABEL = {"IIA": "IIA*", "BOT": "A* (BOT)"}
_RUN_COLORS: list[Any] = [
    *plt.get_cmap("tab10")(np.arange(10)), *plt.get_cmap("Dark2")(np.arange(8)),
    *plt.get_cmap("Set1")(np.arange(9)),
]  # fmt: skip


def category_label(cat: str) -> str:
    return CATEGORY_LABEL.get(cat, cat)


def _nice(length: float) -> float:
    """1, 2 or 5 × 10^k, at most `length`."""
    if length <= 0:
        return 1.0
    k = 10 ** np.floor(np.log10(length))
    return float(max(m * k for m in (1, 2, 5) if m * k <= length))


def _scale_bar(ax: Any, width_m: float) -> None:
    from mpl_toolkits.axes_grid1.anchored_artists import AnchoredSizeBar

    size = _nice(width_m / 5)
    label = f"{size / 1000:g} km" if size >= 1000 else f"{size:g} m"
    bar = AnchoredSizeBar(ax.transData, size, label, "lower left", pad=0.4, borderpad=0.6,
                          sep=3, frameon=True, size_vertical=width_m / 250, fontproperties={"size": 7})  # fmt: skip
    bar.patch.set_alpha(0.8)
    ax.add_artist(bar)


def _frame(conn: psycopg.Connection, tid: int) -> tuple[float, float]:
    """The terrain's south-west corner (the origin of the figures' metre axes)."""
    row = conn.execute(
        "SELECT ST_XMin(e), ST_YMin(e) FROM (SELECT ST_Extent(geom) AS e FROM iia.navpoint"
        " WHERE terrain_id = %s) x",
        (tid,),
    ).fetchone()
    return (float(row[0]), float(row[1])) if row and row[0] is not None else (0.0, 0.0)


def _network(
    conn: psycopg.Connection, tid: int, box: tuple[float, float, float, float]
) -> np.ndarray:
    """Start and end points of the reachspecs in `box` (terrain units), at most NETWORK_CAP."""
    rows = conn.execute(
        "SELECT x1, y1, x2, y2 FROM iia_api.routing_edge WHERE terrain_id + 0 = %(t)s"
        " AND geom && ST_MakeEnvelope(%(x0)s, %(y0)s, %(x1)s, %(y1)s,"
        "   (SELECT ST_SRID(geom) FROM iia.navpoint WHERE terrain_id = %(t)s LIMIT 1))"
        " LIMIT %(cap)s",
        {"t": tid, "x0": box[0], "y0": box[1], "x1": box[2], "y1": box[3], "cap": NETWORK_CAP},
    ).fetchall()
    return np.array(rows, dtype=float).reshape(-1, 4)


_TRACKS = (
    "WITH ext AS (SELECT greatest(ST_XMax(e) - ST_XMin(e), ST_YMax(e) - ST_YMin(e)) AS size"
    "   FROM (SELECT ST_Extent(geom) AS e FROM iia.navpoint WHERE terrain_id = %(t)s) x),"
    " tracks AS ("
    "  SELECT r.route_config_id AS cfg, coalesce(rc.name, 'no route configuration') AS name,"
    "   r.category, r.id, r.seed,"
    "   ST_Simplify(ST_Force2D(coalesce((SELECT ST_MakeLine(o.geom ORDER BY o.seq)"
    "     FROM iia.observation o WHERE o.run_id = r.id), r.geom)),"
    "     coalesce((SELECT size FROM ext), 0) / 4000.0) AS g"
    "  FROM iia.run r LEFT JOIN iia.route_config rc ON rc.id = r.route_config_id"
    "  WHERE r.terrain_id = %(t)s"
    "   AND EXISTS (SELECT 1 FROM iia.observation o WHERE o.run_id = r.id))"
    " SELECT cfg, name, category, id, seed,"
    "  ARRAY(SELECT ST_X(d.geom) FROM ST_DumpPoints(g) d ORDER BY d.path),"
    "  ARRAY(SELECT ST_Y(d.geom) FROM ST_DumpPoints(g) d ORDER BY d.path)"
    " FROM tracks WHERE g IS NOT NULL ORDER BY cfg NULLS LAST, id"
)

_ENDS = (
    "SELECT c.id, ST_X(s.geom), ST_Y(s.geom), ST_X(d.geom), ST_Y(d.geom)"
    " FROM iia.route_config c JOIN iia.navpoint s ON s.id = c.start_id"
    " JOIN iia.navpoint d ON d.id = c.dest_id WHERE c.terrain_id = %s"
)

Track = tuple[int, int | None, np.ndarray, np.ndarray]  # run id, seed, xs, ys (terrain units)
#: label, tracks, one colour or a colour per track, line style
Group = tuple[str, list[Track], str | list[Any], dict[str, Any]]


def _draw_panel(
    ax: Any,
    network: np.ndarray,
    groups: list[Group],
    ends: tuple[float, float, float, float] | None,
    to_m: Any,
    width_m: float,
) -> None:
    """Network in light grey, then each group's tracks, the configuration's ends, the ends of
    traces that stopped short, a scale bar."""
    from matplotlib.collections import LineCollection

    if len(network):
        a = to_m(network[:, 0], network[:, 1])
        b = to_m(network[:, 2], network[:, 3])
        segs = np.stack([np.column_stack(a), np.column_stack(b)], axis=1)
        ax.add_collection(LineCollection(list(segs), colors="#c5ccd3", linewidths=0.6, zorder=1,
                                         label="walkable network"))  # fmt: skip
    short: list[tuple[float, float]] = []
    for label, tracks, colors, style in groups:
        for k, (_rid, _seed, xs, ys) in enumerate(tracks):
            color = colors[k % len(colors)] if isinstance(colors, list) else colors
            x, y = to_m(xs, ys)
            seed = f" (seed {tracks[k][1]})" if tracks[k][1] is not None else ""
            one = label if isinstance(colors, str) else f"{label} {tracks[k][0]}{seed}"
            ax.plot(
                x,
                y,
                color=color,
                zorder=3,
                label=one if (k == 0 or not isinstance(colors, str)) else None,
                **style,
            )
            if ends is not None:
                gap = float(np.hypot(xs[-1] - ends[2], ys[-1] - ends[3]))
                line = float(np.hypot(ends[2] - ends[0], ends[3] - ends[1])) or 1.0
                if gap > SHORT_END * line:
                    short.append((float(x[-1]), float(y[-1])))
    if ends is not None:
        sx, sy = to_m(np.array([ends[0]]), np.array([ends[1]]))
        dx, dy = to_m(np.array([ends[2]]), np.array([ends[3]]))
        ax.plot(sx, sy, "o", ms=8, color="#1b9e3a", mec="white", zorder=5, label="start")
        ax.plot(dx, dy, "s", ms=8, color="#c2185b", mec="white", zorder=5, label="destination")
    if short:
        xs_, ys_ = zip(*short, strict=True)
        ax.plot(xs_, ys_, "x", ms=7, mew=2, color="#444", zorder=5,
                label="end of a trace short of the destination")  # fmt: skip
    ax.set_aspect("equal", adjustable="datalim")
    ax.autoscale_view()
    ax.set_xlabel("x (m east of the terrain's south-west corner)", fontsize=8)
    ax.set_ylabel("y (m north of it)", fontsize=8)
    ax.tick_params(labelsize=7)
    ax.grid(True, lw=0.3, color="#e6e9ec", zorder=0)
    _scale_bar(ax, width_m)


def route_figure_list(
    conn: psycopg.Connection, terrain: dict[str, Any]
) -> list[tuple[str, Figure]]:
    """Per route configuration a figure: an overview with one colour per category (A* dashed),
    then a panel per category with one colour per run and a legend of runs; the terrain's
    walkable network behind, axes in metres from its south-west corner, a scale bar."""
    tid = int(terrain["id"])
    rows = conn.execute(_TRACKS, {"t": tid}).fetchall()
    ends: dict[int, tuple[float, float, float, float]] = {
        int(r[0]): (float(r[1]), float(r[2]), float(r[3]), float(r[4]))
        for r in conn.execute(_ENDS, (tid,))
    }
    configs: dict[tuple[int | None, str], dict[str, list[Track]]] = {}
    for cfg, name, cat, rid, seed, xs, ys in rows:
        configs.setdefault((cfg, name), {}).setdefault(cat, []).append(
            (rid, seed, np.array(xs, dtype=float), np.array(ys, dtype=float))
        )
    unit = float(terrain["unit_m"])
    ox, oy = _frame(conn, tid)

    def to_m(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return (np.asarray(x) - ox) * unit, (np.asarray(y) - oy) * unit

    out: list[tuple[str, Figure]] = []
    for (cfg, name), by_cat in configs.items():
        cats = sorted(by_cat, key=category_sort_key)
        allx = np.concatenate([t[2] for c in cats for t in by_cat[c]])
        ally = np.concatenate([t[3] for c in cats for t in by_cat[c]])
        cend = ends.get(cfg) if cfg is not None else None
        if cend is not None:
            allx = np.append(allx, [cend[0], cend[2]])
            ally = np.append(ally, [cend[1], cend[3]])
        pad = 0.08 * max(float(np.ptp(allx)), float(np.ptp(ally)), 1.0)
        box = (allx.min() - pad, ally.min() - pad, allx.max() + pad, ally.max() + pad)
        network = _network(conn, tid, box)
        width_m = (box[2] - box[0]) * unit
        panels = ["all", *[c for c in cats if c != "BOT"]] if len(cats) > 1 else cats
        ncol = min(len(panels), 2)
        nrow = -(-len(panels) // ncol)
        fig, axes = plt.subplots(nrow, ncol, figsize=(7.6 * ncol, 6.2 * nrow), squeeze=False)
        for ax, panel in zip(axes.flat, panels, strict=False):
            groups: list[Group]
            bot: list[Group] = [
                ("A* (BOT)", by_cat.get("BOT", []), "black", {"lw": 1.6, "ls": "--"})
            ]
            if panel == "all":
                groups = [
                    (f"{category_label(c)}: {len(by_cat[c])} run{'s' if len(by_cat[c]) > 1 else ''}",
                     by_cat[c], _color(c), {"lw": 1.0, "alpha": 0.55 if len(by_cat[c]) > 5 else 0.9})
                    for c in cats if c != "BOT"
                ] + ([(f"A* (BOT): {len(by_cat['BOT'])} run", by_cat["BOT"], "black",
                       {"lw": 1.6, "ls": "--"})] if "BOT" in by_cat else [])  # fmt: skip
                title = f"{terrain['name']} · {name}: every category ({sum(map(len, by_cat.values()))} runs)"
            else:
                runs = by_cat[panel]
                groups = [(f"{category_label(panel)} run", runs, _RUN_COLORS, {"lw": 1.2})]
                if panel != "BOT" and "BOT" in by_cat:
                    groups += bot
                title = (f"{terrain['name']} · {name}: {category_label(panel)}, {len(runs)} run"
                         f"{'s' if len(runs) > 1 else ''}, one colour each"
                         + (", A* dashed" if panel != "BOT" and "BOT" in by_cat else ""))  # fmt: skip
            _draw_panel(ax, network, groups, cend, to_m, width_m)
            ax.set_title(title, fontsize=9)
            handles, labels = ax.get_legend_handles_labels()
            ncol_leg = 1 + len(labels) // 14
            ax.legend(handles, labels, fontsize=6.5, loc="upper left", bbox_to_anchor=(1.01, 1.0),
                      ncol=ncol_leg, frameon=False, borderaxespad=0.0)  # fmt: skip
        for ax in list(axes.flat)[len(panels) :]:
            ax.set_visible(False)
        fig.tight_layout()
        # Named after the configuration (stable across reloads of the terrain), made safe
        # for a file name; the id keeps two names that clean up alike apart.
        clean = re.sub(r"[^A-Za-z0-9._-]+", "_", name).strip("._")[:80] or "config"
        slug = f"route_{clean}" if cfg is not None else "route_none"
        if slug in {s for s, _ in out}:
            slug = f"{slug}_{cfg}"
        out.append((slug, fig))
    return out


def route_figures(conn: psycopg.Connection, terrain: dict[str, Any], out_dir: Path) -> list[Path]:
    """`route_figure_list`, saved as route_<configuration>.png."""
    return [
        _save(fig, out_dir / f"{slug}.png", terrain)
        for slug, fig in route_figure_list(conn, terrain)
    ]


#: Runs per category whose samples the heading histograms pool, drawn evenly from every
#: route configuration (round robin, by id within each).
HISTOGRAM_RUNS = 48


def stratified_runs(
    runs: Sequence[tuple[int, str, int | None, float]], per_category: int = HISTOGRAM_RUNS
) -> dict[str, list[tuple[int, int | None, float]]]:
    """Per category at most `per_category` of the (run, category, configuration, H_SL) rows:
    the first of every configuration, then the second of every one, …"""
    by: dict[str, dict[int | None, list[tuple[int, int | None, float]]]] = {}
    for rid, cat, cfg, h in sorted(runs, key=lambda r: r[0]):
        by.setdefault(cat, {}).setdefault(cfg, []).append((rid, cfg, h))
    chosen: dict[str, list[tuple[int, int | None, float]]] = {}
    for cat, per_cfg in by.items():
        lists = [per_cfg[k] for k in sorted(per_cfg, key=lambda c: (c is None, c or 0))]
        picked: list[tuple[int, int | None, float]] = []
        depth = 0
        while len(picked) < per_category and any(len(x) > depth for x in lists):
            picked += [x[depth] for x in lists if len(x) > depth][: per_category - len(picked)]
            depth += 1
        chosen[cat] = picked
    return chosen


def heading_histogram_figure(conn: psycopg.Connection, terrain: dict[str, Any]) -> Figure | None:
    """Histograms of the normalized heading (heading − H_SL, moving samples) per category, as a
    share of the samples, over runs drawn from every route configuration."""
    runs = conn.execute(
        "SELECT m.run_id, m.category, r.route_config_id, m.h_sl_deg"
        " FROM iia_api.terrain_run_metrics(ARRAY[%s]) m JOIN iia.run r ON r.id = m.run_id"
        " WHERE m.h_sl_deg IS NOT NULL ORDER BY m.run_id",
        (terrain["id"],),
    ).fetchall()
    chosen = stratified_runs([(int(a), str(b), c, float(d)) for a, b, c, d in runs])
    ids = [rid for v in chosen.values() for rid, _, _ in v]
    cats = [c for c, v in chosen.items() for _ in v]
    hsl = [h for v in chosen.values() for _, _, h in v]
    # run_id = ANY(constant array) reaches the observation partitions through the per-run
    # windows of iia_api.observation_step; a join with the runs would not.
    counted = conn.execute(
        "SELECT r.category, width_bucket(degrees(iia_api.wrap_rad(s.heading_rad - radians(r.h_sl))),"
        " -180, 180, 36) AS bin, count(*)"
        " FROM iia_api.observation_step s"
        " JOIN unnest(%s::bigint[], %s::text[], %s::float8[]) AS r (run_id, category, h_sl)"
        " ON r.run_id = s.run_id"
        " WHERE s.run_id = ANY(%s::bigint[]) AND s.moving GROUP BY 1, 2",
        (ids, cats, hsl, ids),
    ).fetchall()
    hist: dict[str, np.ndarray] = {}
    for cat, b, n in counted:
        h = hist.setdefault(cat, np.zeros(36))
        h[min(max(int(b), 1), 36) - 1] += n  # 180° itself falls in the last bin
    if not hist:
        return None
    rows = sorted(hist.items(), key=lambda r: category_sort_key(r[0]))
    ncol = min(len(rows), 3)
    nrow = -(-len(rows) // ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.8 * ncol, 3.8 * nrow), squeeze=False,
                             sharey=True)  # fmt: skip
    bins = np.linspace(-180, 180, 37)
    for ax, (cat, counts) in zip(axes.flat, rows, strict=False):
        picked = chosen[cat]
        n_cfg = len({cfg for _, cfg, _ in picked})
        share = 100.0 * counts / counts.sum()
        ax.hist(bins[:-1], bins=bins, weights=share, color=_color(cat), alpha=0.85)
        ax.set_xlim(-180, 180)
        ax.set_xticks(range(-180, 181, 90))
        ax.set_xlabel("heading − straight-line heading (degrees)", fontsize=8)
        ax.set_ylabel("share of moving samples (%)", fontsize=8)
        ax.set_title(
            f"{category_label(cat)}: {int(counts.sum()):,} samples of {len(picked)} runs"
            f" on {n_cfg} configuration{'s' if n_cfg != 1 else ''}",
            fontsize=8.5,
        )
        ax.tick_params(labelsize=7)
    for ax in list(axes.flat)[len(rows) :]:
        ax.set_visible(False)
    fig.suptitle(f"Normalized heading by category – {terrain['name']}", fontsize=10)
    fig.tight_layout()
    return fig


def heading_histograms(
    conn: psycopg.Connection, terrain: dict[str, Any], out_dir: Path
) -> list[Path]:
    """`heading_histogram_figure`, saved as heading_histograms.png (none without samples)."""
    fig = heading_histogram_figure(conn, terrain)
    return [] if fig is None else [_save(fig, out_dir / "heading_histograms.png", terrain)]


_LABEL_BOX = {"boxstyle": "square,pad=0.1", "fc": "white", "ec": "none", "alpha": 0.85}


def interval_figure(
    stat_rows: Sequence[dict[str, Any]],
    profiles: Sequence[BandProfile],
    terrain: dict[str, Any],
    metric: str,
) -> Figure | None:
    """The interval and estimate of every category for one metric, with the human bands. The
    bounds are written above and below each bar, centred, with room kept for them, so no two
    labels meet; the legend sits below the axes."""
    rows = [
        r for r in stat_rows if r["metric"] == metric and r["interval"] and "lower" in r["interval"]
    ]
    if not rows:
        return None
    styles = {"reference": ("tab:green", 0.12), "published": ("tab:orange", 0.0)}
    fig, ax = plt.subplots(figsize=(max(5.5, 1.0 * len(rows) + 2.5), 4.8))
    xs = np.arange(len(rows))
    for x, r in zip(xs, rows, strict=True):
        iv = r["interval"]
        ax.vlines(x, iv["lower"], iv["upper"], color=_color(r["category"]), lw=2.5)
        ax.plot(x, iv["estimate"], "o", color=_color(r["category"]))
        ax.annotate(f"{iv['upper']:.3g}", (x, iv["upper"]), xytext=(0, 4),
                    textcoords="offset points", fontsize=6.5, ha="center", va="bottom",
                    bbox=_LABEL_BOX)  # fmt: skip
        ax.annotate(f"{iv['lower']:.3g}", (x, iv["lower"]), xytext=(0, -4),
                    textcoords="offset points", fontsize=6.5, ha="center", va="top",
                    bbox=_LABEL_BOX)  # fmt: skip
    ax.plot(
        [], [], "o-", color="gray", label=f"{rows[0]['interval']['method']} interval and estimate"
    )
    lows = [r["interval"]["lower"] for r in rows]
    highs = [r["interval"]["upper"] for r in rows]
    for prof in profiles:
        band = prof.bands.get(metric)
        if band is None:
            continue
        lows.append(band.lower)
        highs.append(band.upper)
        color, alpha = styles.get(prof.name, ("tab:gray", 0.0))
        if alpha:
            ax.axhspan(
                band.lower, band.upper, color=color, alpha=alpha, label=f"{prof.name} human band"
            )
        else:
            ax.axhline(band.lower, color=color, ls=":", label=f"{prof.name} human band")
            ax.axhline(band.upper, color=color, ls=":")
    span = (max(highs) - min(lows)) or 1.0
    ax.set_ylim(min(lows) - 0.12 * span, max(highs) + 0.12 * span)  # room for the labels
    ax.set_xlim(-0.6, len(rows) - 0.4)
    names = [r["category"] for r in rows]
    rotate = 30 if max(len(n) for n in names) > 4 or len(rows) > 8 else 0
    ax.set_xticks(xs, names, rotation=rotate, ha="right" if rotate else "center", fontsize=8)
    ax.set_xlabel("category")
    ax.set_ylabel(title(metric), fontsize=8)
    conf = rows[0].get("confidence") or rows[0]["interval"].get("confidence")
    level = f" ({100 * float(conf):g} %)" if conf else ""
    ax.set_title(f"{metric.upper()} by category{level} – {terrain['name']}", fontsize=9)
    ax.grid(True, axis="y", lw=0.3)
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.2 if rotate else -0.14),
              ncol=3, frameon=False)  # fmt: skip
    fig.tight_layout()
    return fig


def interval_charts(
    stat_rows: Sequence[dict[str, Any]],
    profiles: Sequence[BandProfile],
    terrain: dict[str, Any],
    out_dir: Path,
    metrics: Sequence[str],
) -> list[Path]:
    """`interval_figure` per metric, saved as intervals_<metric>.png."""
    paths = []
    for metric in metrics:
        fig = interval_figure(stat_rows, profiles, terrain, metric)
        if fig is not None:
            paths.append(_save(fig, out_dir / f"intervals_{metric}.png", terrain))
    return paths
