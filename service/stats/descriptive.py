"""Per-category statistics: category groups and unions, SQL statistics, §5.4 intervals.

N, mean, median, SD and SE come from SQL (`iia.category_stats_union`, sql/40_stats.sql);
intervals are computed here from the per-run values of `iia.terrain_metric_values`. Every
reader takes `measurement`, a measurement profile (docs/measurement.md): `raw`, the default,
reads the stored `iia.run_metric`; another reads that profile's stored measurements, which
the caller makes current first (`service.measure.store.ensure_measured`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import psycopg
from psycopg.rows import dict_row

from service.errors import InvalidInput
from service.stats.intervals import Approximation, method_for, metric_interval
from service.terrains import terrain_id

#: The metrics of iia.run_metric_value, in report order.
METRICS: tuple[str, ...] = (
    "cd",
    "ccd",
    "mcdd",
    "nrd_r",
    "nrd_mean",
    "nrd_circular_variance",
    "nrd_angular_deviation",
    "nrd_skew",
    "nrd_kurtosis",
    "hrl",
    "fcd",
    "path_length",
    "straight_line_distance",
    "elapsed_ms",
    "moving_ms",
    "idle_ms",
    "n_observations",
)
#: The realism metrics (docs/metrics.md) that get an interval in the reports.
REALISM_METRICS: tuple[str, ...] = (
    "cd",
    "ccd",
    "mcdd",
    "nrd_r",
    "nrd_skew",
    "nrd_kurtosis",
    "hrl",
    "fcd",
)
#: The dissertation's unions of human categories (Table 5.5).
NAMED_UNIONS: dict[str, tuple[str, ...]] = {
    "H6": ("H1", "H2"),
    "H7": ("H2", "H3"),
    "H8": ("H1", "H2", "H3"),
    "H9": ("H3", "H4"),
    "H10": ("H2", "H3", "H4"),
    "H11": ("H1", "H2", "H3", "H4"),
}
_CATEGORY_ORDER = ("H1", "H2", "H3", "H4", "BOT", "IIA")


@dataclass(frozen=True)
class Group:
    """A category or a union of categories, e.g. Group("H6", ("H1", "H2"))."""

    name: str
    members: tuple[str, ...]


def parse_groups(spec: str | Sequence[str] | None) -> list[Group] | None:
    """`H1,H2,H1+H3,H6` → groups; a `+` joins categories, H6–H11 are the named unions."""
    if spec is None:
        return None
    items = spec.split(",") if isinstance(spec, str) else [s for x in spec for s in x.split(",")]
    groups: list[Group] = []
    for raw in items:
        item = raw.strip()
        if not item:
            continue
        members = tuple(m.strip() for m in item.split("+"))
        if any(not m or len(m) > 50 for m in members):
            raise InvalidInput(
                f"bad category {item!r}: names are 1–50 characters", field="categories"
            )
        if len(members) == 1 and members[0] in NAMED_UNIONS:
            groups.append(Group(members[0], NAMED_UNIONS[members[0]]))
        else:
            groups.append(Group(item, tuple(dict.fromkeys(members))))
    if not groups:
        raise InvalidInput("no categories given", field="categories")
    return groups


def category_sort_key(category: str) -> tuple[int, str]:
    if category in _CATEGORY_ORDER:
        return (_CATEGORY_ORDER.index(category), "")
    if category in NAMED_UNIONS:
        return (len(_CATEGORY_ORDER) + int(category[1:]), "")
    return (100, category)


def check_metric(metric: str) -> str:
    if metric not in METRICS:
        raise InvalidInput(
            f"unknown metric {metric!r}; known: {', '.join(METRICS)}", field="metric"
        )
    return metric


def terrain_ids(conn: psycopg.Connection, names: Sequence[str]) -> list[int]:
    """Ids of a terrain set given by names; NotFound names the first unknown one."""
    if not names:
        raise InvalidInput("name at least one terrain", field="terrain")
    return list(dict.fromkeys(terrain_id(conn, n) for n in names))


def stored_categories(conn: psycopg.Connection, tids: Sequence[int]) -> list[str]:
    rows = conn.execute(
        "SELECT DISTINCT category FROM iia.run WHERE terrain_id = ANY(%s::int[])", (list(tids),)
    ).fetchall()
    return sorted((r[0] for r in rows), key=category_sort_key)


def default_groups(conn: psycopg.Connection, tids: Sequence[int], unions: bool) -> list[Group]:
    """Every stored category, plus (with `unions`) the H6–H11 whose members are all stored."""
    cats = stored_categories(conn, tids)
    groups = [Group(c, (c,)) for c in cats]
    if unions:
        groups += [Group(k, v) for k, v in NAMED_UNIONS.items() if set(v) <= set(cats)]
    return groups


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
            "SELECT * FROM iia.category_stats_union(%s::int[], %s::text[], %s::text[], %s)",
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
        "SELECT value FROM iia.terrain_metric_values(%s::int[], %s)"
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
        "SELECT category, metric, value FROM iia.terrain_metric_values(%s::int[], %s)"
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
    wanted = [check_metric(m) for m in metrics] if metrics else list(REALISM_METRICS)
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
                    else {"method": method_for(metric), "reason": "too few values"}
                )
            rows.append(row)
    return rows


def compare_groups(
    conn: psycopg.Connection,
    tids: Sequence[int],
    metric: str,
    a: str,
    b: str,
    measurement: str = "raw",
) -> dict[str, Any]:
    """Mann–Whitney U, Welch t and normality tests of `metric` between groups `a` and `b`
    (a category or a union such as H1+H2 or H6): behind GET /stats/compare and the CLI."""
    from service.stats.hypothesis_tests import mann_whitney, normality, welch_t

    check_metric(metric)
    ga, gb = (parse_groups(x) or [] for x in (a, b))
    xa = group_values(conn, tids, ga[0].members, metric, measurement)
    xb = group_values(conn, tids, gb[0].members, metric, measurement)
    return {
        "metric": metric,
        "a": ga[0].name,
        "b": gb[0].name,
        "mann_whitney": mann_whitney(xa, xb),
        "welch_t": welch_t(xa, xb),
        "normality_a": normality(xa),
        "normality_b": normality(xb),
    }
