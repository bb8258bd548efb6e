"""The start–destination pairs of `iia reproduce ut2004` (docs/algorithm.md §8).

The dissertation's subjects were briefed "You will start on the perimeter of the terrain"
(Hanold 2013, Appendix D.1) and walked to a building inside it; the IIA\\* routes of
chapter 6 were planned for the same terrains and routes. The `perimeter` rule draws the
start among the navpoints near the outer boundary of the component's navpoints (a band
along its convex hull's boundary); `uniform` draws it among all of them. Either way the
destination is drawn uniformly among the navpoints whose horizontal distance from the
start lies in the window.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely

from service.errors import NotConnected

#: The default window of start–destination distances (uu). The dissertation prints no
#: distances; its route plots span about ±9,500 uu (McKenna) and ±8,000 uu (Urban Village).
DEFAULT_WINDOW_UU = (5000.0, 15000.0)
#: Starts tried per requested pair before the window counts as empty.
DRAWS_PER_PAIR = 20
#: The start rules: the dissertation's (Appendix D.1) and any navpoint.
START_RULES = ("perimeter", "uniform")
#: The perimeter band's width, as a fraction of the component's bounding-box diagonal.
PERIMETER_BAND = 0.05
#: At least this many navpoints (the nearest to the hull's boundary) are perimeter starts,
#: when the band holds fewer (a map with a few far-out navpoints).
PERIMETER_MIN_STARTS = 20


@dataclass(frozen=True)
class Starts:
    """The navpoints a start is drawn from (indices into the component's arrays)."""

    rule: str
    index: np.ndarray
    #: perimeter: the band's width (uu) and the farthest chosen start from the hull's boundary
    band_uu: float | None = None
    farthest_uu: float | None = None

    def describe(self) -> dict[str, object]:
        return {
            "rule": self.rule,
            "navpoints": len(self.index),
            "band_uu": self.band_uu,
            "farthest_from_hull_uu": self.farthest_uu,
        }


def clip_window(xy: np.ndarray, lo: float | None, hi: float) -> tuple[float, float]:
    """The window clipped to the map: its upper end to the diagonal of the component's
    bounding box; the default lower end (lo None) to at most half the clipped upper end."""
    diag = float(np.linalg.norm(np.ptp(xy, axis=0))) if len(xy) else 0.0
    hi_eff = min(hi, diag)
    if lo is None:
        return min(DEFAULT_WINDOW_UU[0], hi_eff / 2.0), hi_eff
    return lo, hi_eff


def hull_distance(xy: np.ndarray) -> np.ndarray:
    """Each point's distance (uu) to the boundary of the points' convex hull; 0 for every
    point when the hull is a segment or a point (the points are all on it)."""
    pts = shapely.points(xy)
    hull = shapely.MultiPoint(xy.tolist()).convex_hull
    if not isinstance(hull, shapely.Polygon):
        return np.zeros(len(xy))
    return np.asarray(shapely.distance(pts, hull.exterior), dtype=float)


def start_candidates(xy: np.ndarray, rule: str) -> Starts:
    """The navpoints the rule draws starts from: all (uniform), or those within
    PERIMETER_BAND × the bounding-box diagonal of the convex hull's boundary, at least the
    PERIMETER_MIN_STARTS nearest to it (perimeter)."""
    if rule == "uniform" or len(xy) == 0:
        return Starts(rule, np.arange(len(xy), dtype=np.int64))
    dist = hull_distance(xy)
    band = PERIMETER_BAND * float(np.linalg.norm(np.ptp(xy, axis=0)))
    index = np.flatnonzero(dist <= band)
    if len(index) < min(PERIMETER_MIN_STARTS, len(xy)):
        # the k nearest, ties by index (a stable sort), kept in index order
        index = np.sort(np.argsort(dist, kind="stable")[:PERIMETER_MIN_STARTS])
    return Starts(rule, index.astype(np.int64), band, float(dist[index].max()))


def draw_pairs(
    ids: np.ndarray,
    xy: np.ndarray,
    n: int,
    seed: int,
    lo: float,
    hi: float,
    starts: Starts | None = None,
) -> list[tuple[int, int, float]]:
    """Up to `n` distinct (start, destination, distance) pairs whose horizontal distance
    lies in [lo, hi]: a start drawn uniformly among `starts` (default: every navpoint), then
    a uniform destination in the window. The same seed draws the same pairs."""
    rng = np.random.default_rng(seed)
    pool = np.arange(len(ids), dtype=np.int64) if starts is None else starts.index
    out: list[tuple[int, int, float]] = []
    seen: set[tuple[int, int]] = set()
    for _ in range(DRAWS_PER_PAIR * n):
        if len(out) == n or len(ids) < 2 or len(pool) == 0:
            break
        s = int(pool[int(rng.integers(len(pool)))])
        d = np.linalg.norm(xy - xy[s], axis=1)
        cand = np.flatnonzero((d >= lo) & (d <= hi))
        cand = cand[cand != s]  # a window from 0 holds the start itself
        cand = np.array([c for c in cand if (s, int(c)) not in seen], dtype=np.int64)
        if len(cand) == 0:
            continue
        c = int(rng.choice(cand))
        seen.add((s, c))
        out.append((int(ids[s]), int(ids[c]), float(d[c])))
    return out


def choose_pairs(
    terrain: str,
    ids: np.ndarray,
    xy: np.ndarray,
    window: tuple[float, float],
    n: int,
    seed: int,
    rule: str,
) -> tuple[list[tuple[int, int, float]], Starts]:
    """The experiment's pairs by `rule` in the clipped window, and the starts drawn from; an
    error that says why when the window holds none (the map too small, no pair at all, or
    none whose start lies on the perimeter)."""
    lo, hi = window
    starts = start_candidates(xy, rule)
    if lo > hi:
        raise NotConnected(
            f"terrain {terrain!r} has no connected pair {lo:,.0f} uu or more apart: its largest"
            f" component ({len(ids)} navpoints) spans {hi:,.0f} uu",
            field="min_distance",
        )
    drawn = draw_pairs(ids, xy, n, seed, lo, hi, starts)
    if drawn:
        return drawn, starts
    if rule == "perimeter" and draw_pairs(ids, xy, 1, seed, lo, hi):
        raise NotConnected(
            f"terrain {terrain!r} has no connected pair {lo:,.0f}-{hi:,.0f} uu apart whose start"
            f" lies on the perimeter ({len(starts.index)} of the largest component's"
            f" {len(ids)} navpoints, up to {starts.farthest_uu:,.0f} uu from its convex hull's"
            " boundary), though other starts have one: change the window or use --starts"
            " uniform",
            field="min_distance",
        )
    raise NotConnected(
        f"terrain {terrain!r} has no connected pair {lo:,.0f}-{hi:,.0f} uu apart in its"
        f" largest component ({len(ids)} navpoints)",
        field="min_distance",
    )
