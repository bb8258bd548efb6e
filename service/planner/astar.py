"""A*: the true shortest path with pgr_aStar, bounded by a box only when that is provably safe.

The edge query is first limited to the box around start and destination grown by `margin`.
Any path that leaves that box costs at least `2·margin + min(|dx|, |dy|)` (edge cost =
length × cost factor ≥ the Euclidean length of the edge, the same assumption that makes the
Euclidean heuristic admissible), so a box path no costlier than that bound is the shortest
path of the whole graph. Otherwise — or when the box holds no path — A* runs on the whole graph.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from service.planner.noise import RouteNoise
from service.planner.queries import XYZ, Box, PathRows, PlannerDb


@dataclass(frozen=True)
class ShortestPath:
    """A shortest path and how it was found (box: the certified box; None: whole graph)."""

    rows: PathRows
    box: Box | None


def exit_bound(a: XYZ, b: XYZ, margin: float) -> float:
    """Least cost of any a → b path that leaves the box around a, b grown by `margin`."""
    return 2.0 * margin + min(abs(a[0] - b[0]), abs(a[1] - b[1]))


def bounding_box(a: XYZ, b: XYZ, margin: float) -> Box:
    return (
        min(a[0], b[0]) - margin,
        min(a[1], b[1]) - margin,
        max(a[0], b[0]) + margin,
        max(a[1], b[1]) + margin,
    )


def mean_multiplier(sigma: float) -> float:
    """E[exp(sigma·|Z|)] for a standard normal Z: 2·exp(sigma²/2)·Φ(sigma)."""
    return 2.0 * math.exp(sigma * sigma / 2.0) * 0.5 * (1.0 + math.erf(sigma / math.sqrt(2.0)))


def shortest_path(
    db: PlannerDb,
    source: int,
    target: int,
    a: XYZ,
    b: XYZ,
    min_margin: float,
    noise: RouteNoise | None = None,
) -> ShortestPath | None:
    """The shortest source → target path, by perceived costs with `noise` (None: there is
    none)."""
    if source == target:
        return ShortestPath(PathRows([source], [a], [], [0.0]), None)
    straight = ((a[0] - b[0]) ** 2 + (a[1] - b[1]) ** 2) ** 0.5
    if noise is not None and noise.active:
        straight *= mean_multiplier(noise.sigma)
    margin = max(straight, min_margin)
    box = bounding_box(a, b, margin)
    rows = db.astar(source, target, box, noise)
    if rows is not None and rows.cost <= exit_bound(a, b, margin):
        return ShortestPath(rows, box)
    rows = db.astar(source, target, None, noise)
    return None if rows is None else ShortestPath(rows, None)
