"""The report's tables (dissertation Tables 5.5–5.33 in kind), written as Markdown and CSV."""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import psycopg
from psycopg.rows import dict_row

from service.stats.assess import classification_table
from service.stats.bands import BAND_METRICS, HUMAN_CATEGORIES, BandProfile
from service.stats.descriptive import pooled, values_by_category
from service.stats.groups import Group
from service.stats.hypothesis_tests import mann_whitney

NRD_COLUMNS = (
    "nrd_mean",
    "nrd_angular_deviation",
    "nrd_circular_variance",
    "nrd_r",
    "nrd_skew",
    "nrd_kurtosis",
)


@dataclass
class Table:
    """A named table; `columns` fixes the order of the row keys."""

    name: str
    title: str
    columns: list[str]
    rows: list[dict[str, Any]]
    note: str = ""
    extra: dict[str, Any] = field(default_factory=dict)


def _cell(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return "" if math.isnan(v) else f"{v:.4g}"
    if isinstance(v, list | tuple):
        return "+".join(str(x) for x in v)
    return str(v)


def markdown(table: Table) -> str:
    """The table as a GitHub-flavoured Markdown section."""
    lines = [f"## {table.title}", ""]
    if table.note:
        lines += [table.note, ""]
    if not table.rows:
        return "\n".join([*lines, "(no data)", ""])
    lines.append("| " + " | ".join(table.columns) + " |")
    lines.append("|" + "---|" * len(table.columns))
    for row in table.rows:
        lines.append("| " + " | ".join(_cell(row.get(c)) for c in table.columns) + " |")
    return "\n".join(lines) + "\n"


def write_table(table: Table, out_dir: Path) -> list[Path]:
    """`<name>.csv` (full precision) and `<name>.md`."""
    csv_path = out_dir / f"{table.name}.csv"
    with csv_path.open("w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(table.columns)
        for row in table.rows:
            w.writerow(
                [
                    "+".join(map(str, v))
                    if isinstance(v, list | tuple)
                    else ("" if v is None else v)
                    for v in (row.get(c) for c in table.columns)
                ]
            )
    md_path = out_dir / f"{table.name}.md"
    md_path.write_text(markdown(table), encoding="utf-8")
    return [csv_path, md_path]


def summary_table(stat_rows: Sequence[dict[str, Any]]) -> Table:
    """N, mean, median, SE of the mean, SD per category and metric (Tables 5.5, 5.8, 5.12)."""
    rows = [
        {k: r[k] for k in ("metric", "category", "members", "n", "mean", "median", "se_mean", "sd")}
        for r in stat_rows
    ]
    return Table(
        "summary",
        "Basic statistics by category",
        ["metric", "category", "members", "n", "mean", "median", "se_mean", "sd"],
        rows,
        "SD with ddof = 1; SE = SD/√N. Unions (H6–H11) pool the runs of their members.",
    )


def interval_table(stat_rows: Sequence[dict[str, Any]]) -> Table:
    """The §5.4 interval per category and metric (Tables 5.6, 5.11, 5.14, 5.15, 5.21)."""
    rows, without = [], 0
    for r in stat_rows:
        iv = r["interval"] or {}
        if iv.get("lower") is None and iv.get("upper") is None:
            without += 1  # too few runs for an interval: the summary table has the group
            continue
        rows.append(
            {
                "metric": r["metric"],
                "category": r["category"],
                "n": r["n"],
                "method": iv.get("method"),
                "approximation": (iv.get("details") or {}).get("approximation"),
                "estimate": iv.get("estimate"),
                "lower": iv.get("lower"),
                "upper": iv.get("upper"),
                "confidence": iv.get("confidence"),
            }
        )
    return Table(
        "intervals",
        "Confidence intervals by category",
        [
            "metric",
            "category",
            "n",
            "method",
            "approximation",
            "estimate",
            "lower",
            "upper",
            "confidence",
        ],
        rows,
        "CD: Wilcoxon signed-rank interval of the (pseudo)median; MCDD: exponential "
        "mean; others: one-sample t. `confidence` is the achieved confidence."
        + (
            f" {without} category–metric pairs have too few runs for an interval."
            if without
            else ""
        ),
    )


def bands_table(profiles: Sequence[BandProfile]) -> Table:
    """The bands of each profile; a metric a profile has no band for is a note, not a row."""
    rows, missing = [], []
    for prof in profiles:
        for metric in BAND_METRICS:
            b = prof.bands.get(metric)
            if b is None:
                why = prof.missing.get(metric)
                missing.append(f"{prof.name} {metric}" + (f" ({why})" if why else ""))
                continue
            rows.append(
                {
                    "profile": prof.name,
                    "metric": metric,
                    "lower": b.lower,
                    "upper": b.upper,
                    "method": b.method,
                    "source": b.source,
                }
            )
    note = (
        "A band runs from the lowest lower to the highest upper bound of the human "
        f"categories' intervals ({', '.join(HUMAN_CATEGORIES)}); `published` is "
        "Hanold (2013), §5.4."
    )
    if missing:
        note += " No band: " + "; ".join(missing) + "."
    return Table(
        "bands",
        "Human bands",
        ["profile", "metric", "lower", "upper", "method", "source"],
        rows,
        note,
    )


def classification(conn: psycopg.Connection, tid: int, profile: BandProfile) -> Table:
    """Runs assessed human / not human per category and metric (Tables 5.25–5.33); no rows
    for a profile without bands (every run would be unassessed)."""
    rows = classification_table(conn, [tid], profile) if profile.bands else []
    return Table(
        f"classification_{profile.name}",
        f"Classification of runs by the {profile.name} bands",
        ["metric", "category", "assessed_non_human", "assessed_human", "unassessed"],
        rows,
        "`combined`: human when CD, CCD, NRD R and HRL all lie in their bands.",
    )


def mann_whitney_table(
    conn: psycopg.Connection, tid: int, groups: Sequence[Group], metrics: Sequence[str]
) -> Table:
    """Two-sided Mann–Whitney U of each group against BOT and of the human pairs (Table 5.7)."""
    names = {g.name: g for g in groups}
    pairs = [(g.name, "BOT") for g in groups if g.name != "BOT"]
    humans = [c for c in HUMAN_CATEGORIES if c in names]
    pairs += [(a, b) for i, a in enumerate(humans) for b in humans[i + 1 :]]
    rows = []
    cache = values_by_category(conn, [tid], metrics)
    if "BOT" in names or len(humans) > 1:
        for metric in metrics:
            for a, b in pairs:
                if b not in names:
                    continue
                xa = pooled(cache, names[a].members, metric)
                xb = pooled(cache, names[b].members, metric)
                if not xa or not xb:
                    continue
                res = mann_whitney(xa, xb)
                rows.append(
                    {
                        "metric": metric,
                        "x": a,
                        "y": b,
                        "n_x": res["n_a"],
                        "median_x": res["median_a"],
                        "n_y": res["n_b"],
                        "median_y": res["median_b"],
                        "p_value": res["p_value"],
                        "result": "reject" if res["p_value"] < 0.05 else "accept",
                    }
                )
    return Table(
        "mann_whitney",
        "Mann–Whitney tests of medians",
        ["metric", "x", "y", "n_x", "median_x", "n_y", "median_y", "p_value", "result"],
        rows,
        "H0: equal medians; two-sided, α = 0.05.",
    )


def per_run_tables(conn: psycopg.Connection, tid: int) -> list[Table]:
    """Every run's metrics, and its NRD circular statistics (Tables 5.16–5.20)."""
    with conn.cursor(row_factory=dict_row) as cur:
        cur.execute(
            "SELECT m.*, rc.name AS route_config FROM iia_api.terrain_run_metrics(ARRAY[%s]) m"
            " LEFT JOIN iia.route_config rc ON rc.id = m.route_config_id"
            " ORDER BY m.category, m.run_id",
            (tid,),
        )
        rows = [dict(r) for r in cur.fetchall()]
    cols = [
        "run_id",
        "category",
        "subject",
        "route_config",
        "n_observations",
        "elapsed_ms",
        "path_length",
        "straight_line_distance",
        *BAND_METRICS,
        "fcd",
    ]
    nrd_cols = ["run_id", "category", *NRD_COLUMNS]
    return [
        Table(
            "runs",
            "Metrics per run",
            cols,
            rows,
            "CD, CCD (radians), MCDD, NRD R, HRL (100 × mean normalized run length), FCD (ms).",
        ),
        Table(
            "nrd_runs",
            "Normalized route direction per run",
            nrd_cols,
            rows,
            "nrd_mean in degrees; angular deviation sqrt(2(1 − R)) in radians; "
            "skew b and kurtosis k after Berens (2009).",
        ),
    ]
