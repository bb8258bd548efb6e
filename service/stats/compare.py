"""Comparisons of two groups (a category or a union such as H1+H2 or H6) on one metric:
Mann–Whitney U, Welch t and normality tests, behind GET /stats/compare and `iia stats
compare`."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import psycopg

from service.stats.descriptive import check_metric, group_values
from service.stats.groups import parse_groups
from service.stats.hypothesis_tests import mann_whitney, normality, welch_t


def compare_groups(
    conn: psycopg.Connection,
    tids: Sequence[int],
    metric: str,
    a: str,
    b: str,
    measurement: str = "raw",
) -> dict[str, Any]:
    """Mann–Whitney U, Welch t and normality tests of `metric` between groups `a` and `b`."""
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
