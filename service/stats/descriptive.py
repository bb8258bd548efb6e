"""Per-category statistics over a terrain set: N, mean, median, SD and SE from SQL
(`iia_api.category_stats`, sql/40_stats.sql), and the §5.4 interval of each metric computed
here from the per-run values of `iia_api.terrain_metric_values`. Every reader takes
`measurement`, a measurement profile (docs/measurement.md): `raw`, the default, reads the
stored `iia.run_metric_store`; another reads that profile's stored measurements, which the
caller makes current first (`service.measure.store.ensure_measured`). The group grammar is
`service.stats.groups`, the comparisons of two groups `service.stats.compare`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import psycopg
from psycopg.rows import dict_row

from service.errors import InvalidInput
from service.metric_catalogue import REPORTED, STATISTICS, interval_method
from service.stats.groups import Group
from service.stats.intervals import Approximation, metric_interval
from service.terrains import terrain_id


def check_metric(metric: str) -> str:
    if metric not in STATISTICS:
        raise InvalidInput(
            f"unknown metric {metric!r}; known: {', '.join(STATISTICS)}", field="metric"
        )
    return metric


def terrain_ids(conn: psycopg.Connection, names: Sequence[str]) -> list[int]:
    """Ids of a terrain set given by names; NotFound names the first unknown one."""
    if not names:
        raise InvalidInput("name at least one terrain", field="terrain")
    return list(dict.fromkeys(terrain_id(conn, n) for n in names))


def group_stats(
    conn: psycopg.Connection,
    tids: Sequence[int],
    group: Group,
    metrics: Sequence[str] | None,
    measurement: str = "raw",
) -> dict[str, dict[str, Any]]:
    """SQL statistics of one group, by metric."""
    with conn.cursor(row_factory=dict_row) as cur:
        cur.execute(
            "SELECT * FROM iia_api.category_stats(%s::int[], %s::text[], %s::text[], %s)",
            (list(tids), list(group.members), list(metrics) if metrics else None, measurement),
        )
        return {r["metric"]: dict(r) for r in cur.fetchall()}


def group_values(
    conn: psycopg.Connection,
    tids: Sequence[int],
    members: Sequence[str],
    metric: str,
    measurement: str = "raw",
) -> list[float]:
    """The per-run values of `metric` over the union of `members` on the terrain set."""
    rows = conn.execute(
        "SELECT value FROM iia_api.terrain_metric_values(%s::int[], %s)"
        " WHERE category = ANY(%s::text[]) AND metric = %s ORDER BY run_id",
        (list(tids), measurement, list(members), metric),
    ).fetchall()
    return [float(r[0]) for r in rows]


def pooled(
    values: Mapping[str, Mapping[str, Sequence[float]]], members: Sequence[str], metric: str
) -> list[float]:
    """The values of `metric` of the union of `members`, from a `values_by_category` result."""
    return [v for m in members for v in values.get(m, {}).get(metric, [])]


def values_by_category(
    conn: psycopg.Connection,
    tids: Sequence[int],
    metrics: Sequence[str],
    measurement: str = "raw",
) -> dict[str, dict[str, list[float]]]:
    """{category: {metric: values}} for every stored category of the terrain set."""
    out: dict[str, dict[str, list[float]]] = {}
    rows = conn.execute(
        "SELECT category, metric, value FROM iia_api.terrain_metric_values(%s::int[], %s)"
        " WHERE metric = ANY(%s::text[]) ORDER BY run_id",
        (list(tids), measurement, list(metrics)),
    ).fetchall()
    for cat, metric, value in rows:
        out.setdefault(cat, {}).setdefault(metric, []).append(float(value))
    return out


def category_statistics(
    conn: psycopg.Connection,
    tids: Sequence[int],
    groups: Sequence[Group],
    metrics: Sequence[str] | None = None,
    confidence: float = 0.95,
    approximation: Approximation = "auto",
    measurement: str = "raw",
) -> list[dict[str, Any]]:
    """One row per group and metric: N, mean, median, SE, SD and the metric's interval."""
    wanted = [check_metric(m) for m in metrics] if metrics else list(REPORTED)
    cache = values_by_category(conn, tids, wanted, measurement)
    rows: list[dict[str, Any]] = []
    for group in groups:
        stats = group_stats(conn, tids, group, wanted, measurement)
        for metric in wanted:
            s = stats.get(metric)
            row: dict[str, Any] = {
                "category": group.name,
                "members": list(group.members),
                "metric": metric,
                "n": 0,
                "mean": None,
                "median": None,
                "se_mean": None,
                "sd": None,
                "interval": None,
            }
            if s is not None:
                row.update({k: s[k] for k in ("n", "mean", "median", "se_mean", "sd")})
                values = pooled(cache, group.members, metric)
                iv = metric_interval(metric, values, confidence, approximation)
                row["interval"] = (
                    iv.as_dict()
                    if iv
                    else {"method": interval_method(metric), "reason": "too few values"}
                )
            rows.append(row)
    return rows
