"""Distances and the reference heading of the planner (docs/algorithm.md §1, §3).

The turn of a candidate (bearing minus heading, wrapped) is computed in the candidate query.
"""

from __future__ import annotations

import math

Point = tuple[float, float, float]


def distance(a: Point, b: Point) -> float:
    """Euclidean distance in space (Appendix B `Triple.distanceInSpace`)."""
    return math.dist(a, b)


def _unit(a: Point, b: Point) -> tuple[float, float]:
    dx, dy = b[0] - a[0], b[1] - a[1]
    n = math.hypot(dx, dy)
    return (dx / n, dy / n) if n > 0 else (0.0, 0.0)


def reference_heading(prev: Point, cur: Point, dest: Point, goal_weight: float = 0.0) -> float:
    """The heading candidates are measured against: the last move prev → cur, pulled towards
    the destination by `goal_weight` w ∈ [0, 1] (direction of (1 − w)·u_last + w·u_dest).

    For the first segment pass prev = cur's predecessor on the straight line, i.e. call with
    `prev=cur, cur=cur`: an undefined last move means the bearing to the destination.
    """
    u_dest = _unit(cur, dest)
    u_last = _unit(prev, cur) if prev != cur else u_dest
    hx = (1.0 - goal_weight) * u_last[0] + goal_weight * u_dest[0]
    hy = (1.0 - goal_weight) * u_last[1] + goal_weight * u_dest[1]
    if math.hypot(hx, hy) < 1e-12:  # opposite directions cancel: keep the last move's
        hx, hy = u_last
    return math.degrees(math.atan2(hy, hx))
