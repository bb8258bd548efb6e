"""The batch planner's terrain cache: a `PlannerDb` that answers the candidate and position
queries from the terrain's navpoints held in memory, the same rows as the SQL.

A batch plans many routes on one terrain, so it reads the terrain's navpoints once (one
query, ordered by id) and answers `candidates` and `position` without a round trip; the
segment A* (`pgr_aStar` on the visible box) and the sight lines stay in the database.

A segment A* whose target cannot be reached inside the box returns no path: after the
first such answer for a (source, box), the other targets of that box are checked in memory
against the navpoints reachable from the source over a superset of the box's reachspecs
(every reachspec whose box comes within a margin of it, each in its pgRouting directions);
a target outside that set has no path in the box for certain, and skips its query. Targets
inside the set still go to `pgr_aStar`, so the paths are the database's.

The batch's routes share what they ask (`Memo`): a candidate query, a segment A* (source,
target, box and, with route noise, the run's perceived costs) and a (source, box)'s
reachable set are functions of their arguments and the terrain alone, so each is computed
once a batch and its answer handed to every walker that asks it again (routes from common
ends walk the same streets: on Altona 64 routes between one pair of ends ask 651 segment
searches, 110 of them distinct). The memo is bounded (`MEMO_ENTRIES` of each kind; full, it
starts afresh).

The candidate answers equal `service.planner.queries._CANDIDATES` row for row:
* the box filter is PostGIS's `&&`, which compares float4 boxes rounded outward (a point's
  box is [down(x), up(x)]; the envelope's [down(x0), up(x1)]), reproduced with numpy;
* dx, dy, dz and the distance are the same IEEE double operations in the same order;
* the turn uses the C library's atan2/sin/cos through `math` (what PostgreSQL's float8
  functions call) and PostgreSQL's radians()/degrees() (× and ÷ RADIANS_PER_DEGREE).
`tests/test_batch.py` checks the equality against the SQL on every candidate query of a batch.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import psycopg
from psycopg import sql
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import breadth_first_order

from service.planner.noise import RouteNoise
from service.planner.queries import XYZ, Box, Candidate, CandidatePool, PathRows, PlannerDb

#: PostgreSQL's float.c constant: radians(x) = x * it, degrees(x) = x / it.
RADIANS_PER_DEGREE = 0.0174532925199432957692
#: Terrains with more navpoints are not cached (the SQL answers as for single routes).
MAX_CACHED_NAVPOINTS = 2_000_000
# A candidate query's arguments: current navpoint, its position, box, window, heading, turns.
CandidateQuery = tuple[int, XYZ, Box, tuple[float, float], float, tuple[float, float]]
_BOX_EDGES = sql.SQL("SELECT * FROM iia_api.box_edges({}, {}, {}, {}, {}, {}) ORDER BY id")
#: Answers of each kind the batch memo holds at most (then it is emptied and starts again);
#: candidate pools count one a candidate.
MEMO_ENTRIES = 8192
MEMO_CANDIDATES = 1_000_000
#: numpy's trigonometry and the C library's agree to ~1e-13 degrees here; a turn this close
#: to a turn limit is decided with the C library's functions, as the SQL decides it.
TURN_MARGIN_DEG = 1e-9


class _Bounded(dict[Any, Any]):
    """A dict that empties itself before its entries' weight (1 each unless told) would
    pass `limit`."""

    def __init__(self, limit: int = MEMO_ENTRIES) -> None:
        super().__init__()
        self.limit, self.weight = limit, 0

    def put(self, key: Any, value: Any, weight: int = 1) -> None:
        if self.weight + weight > self.limit:
            self.clear()
            self.weight = 0
        self[key] = value
        self.weight += weight


class Memo:
    """The answers a batch's walkers share: candidate pools, segment A* answers (None: no
    path), reachable sets (row indexes) of (source, box) and edge query texts."""

    def __init__(self) -> None:
        self.candidates = _Bounded(MEMO_CANDIDATES)
        self.paths = _Bounded()
        self.reach = _Bounded()
        self.edges = _Bounded()  # the edge query text of a (box, route noise)
        self.hits = 0  # segment A* answered from the memo


def _down(v: np.ndarray) -> np.ndarray:
    f = v.astype(np.float32)
    return np.where(f.astype(np.float64) <= v, f, np.nextafter(f, np.float32(-np.inf)))


def _up(v: np.ndarray) -> np.ndarray:
    f = v.astype(np.float32)
    return np.where(f.astype(np.float64) >= v, f, np.nextafter(f, np.float32(np.inf)))


def _turn(dx: float, dy: float, heading_rad: float) -> float:
    """The turn (degrees, 0-180) from the heading to the bearing (dx, dy), as the SQL's
    abs(degrees(atan2(sin(b), cos(b)))) with the C library's functions."""
    bearing = math.atan2(dy, dx) - heading_rad
    return abs(math.atan2(math.sin(bearing), math.cos(bearing)) / RADIANS_PER_DEGREE)


def _scalar_down(v: float) -> np.float32:
    return _down(np.array([v]))[0]  # type: ignore[no-any-return]


def _scalar_up(v: float) -> np.float32:
    return _up(np.array([v]))[0]  # type: ignore[no-any-return]


class CachedPlannerDb(PlannerDb):
    """`PlannerDb` with the terrain's navpoints in memory for candidates and positions."""

    def __init__(self, conn: psycopg.Connection, terrain_id: int) -> None:
        super().__init__(conn, terrain_id)
        row = conn.execute(
            "SELECT count(*) FROM iia.navpoint WHERE terrain_id = %s", (terrain_id,)
        ).fetchone()
        self.cached = row is not None and int(row[0]) <= MAX_CACHED_NAVPOINTS
        self.pools_in_memory = self.cached  # candidate pools from `candidates` below
        if not self.cached:
            return
        with conn.cursor(binary=True) as cur:
            cur.execute(
                "SELECT coalesce(array_agg(id ORDER BY id), '{}'),"
                " coalesce(array_agg(ST_X(geom) ORDER BY id), '{}'),"
                " coalesce(array_agg(ST_Y(geom) ORDER BY id), '{}'),"
                " coalesce(array_agg(coalesce(ST_Z(geom), 'NaN') ORDER BY id), '{}')"
                " FROM iia.navpoint WHERE terrain_id = %s",
                (terrain_id,),
            )
            ids, xs, ys, zs = cur.fetchone() or ([], [], [], [])
        self.ids = np.asarray(ids, dtype=np.int64)
        self.x = np.asarray(xs, dtype=np.float64)
        self.y = np.asarray(ys, dtype=np.float64)
        self.z = np.asarray(zs, dtype=np.float64)
        self.x_lo, self.x_hi = _down(self.x), _up(self.x)
        self.y_lo, self.y_hi = _down(self.y), _up(self.y)
        self.row = {int(i): k for k, i in enumerate(self.ids)}
        with conn.cursor(binary=True) as cur:
            cur.execute(
                "SELECT coalesce(array_agg(id ORDER BY id), '{}'),"
                " coalesce(array_agg(length ORDER BY id), '{}'),"
                " coalesce(array_agg(cost_factor ORDER BY id), '{}'),"
                " coalesce(array_agg(source ORDER BY id), '{}'),"
                " coalesce(array_agg(target ORDER BY id), '{}'),"
                " coalesce(array_agg(two_way ORDER BY id), '{}'),"
                " coalesce(array_agg(ST_XMin(geom) ORDER BY id), '{}'),"
                " coalesce(array_agg(ST_YMin(geom) ORDER BY id), '{}'),"
                " coalesce(array_agg(ST_XMax(geom) ORDER BY id), '{}'),"
                " coalesce(array_agg(ST_YMax(geom) ORDER BY id), '{}')"
                " FROM iia.reachspec WHERE terrain_id = %s",
                (terrain_id,),
            )
            e_ids, lengths, factors, src, dst, two, *bounds = cur.fetchone() or ([],) * 10
        src_ids, dst_ids = np.asarray(src, dtype=np.int64), np.asarray(dst, dtype=np.int64)
        self.e_src = np.searchsorted(self.ids, src_ids).clip(0, max(len(self.ids) - 1, 0))
        self.e_dst = np.searchsorted(self.ids, dst_ids).clip(0, max(len(self.ids) - 1, 0))
        # reachspecs between the terrain's own navpoints only (else no skipping at all)
        self.edges_known = bool(
            len(self.ids) and (self.ids[self.e_src] == src_ids).all()
            and (self.ids[self.e_dst] == dst_ids).all()
        )  # fmt: skip
        self.e_ids = np.asarray(e_ids, dtype=np.int64)  # ascending
        self.e_length = np.asarray(lengths, dtype=np.float64)
        self.e_cost = self.e_length * np.asarray(factors, dtype=np.float64)  # the SQL's product
        self.e_two = np.asarray(two, dtype=bool)
        self.e_box = [np.asarray(b, dtype=np.float64) for b in bounds]
        self.memo = Memo()  # shared with the walkers' views (service.batch_lockstep.WalkerDb)
        self.skipped = 0

    def position(self, navpoint_id: int) -> XYZ:
        k = self.row.get(navpoint_id) if self.cached else None
        if k is None or math.isnan(self.z[k]):
            return super().position(navpoint_id)  # its NotFound, or the SQL's answer
        return (float(self.x[k]), float(self.y[k]), float(self.z[k]))

    def candidates(self, *query: Any) -> list[Candidate]:
        """All of `candidate_pool`'s candidates, the SQL's rows."""
        if not self.cached:
            return super().candidates(*query)
        pool = self.candidate_pool(*query)
        return pool.details(pool.ids)

    def candidate_pool(
        self,
        cur: int,
        xyz: XYZ,
        box: Box,
        window: tuple[float, float],
        heading: float,
        turns: tuple[float, float],
    ) -> CandidatePool:
        """The candidates' ids from the navpoint arrays; a drawn candidate's row is made
        when it is drawn (`CandidatePool.details`)."""
        if not self.cached:
            return super().candidate_pool(cur, xyz, box, window, heading, turns)
        query = (cur, xyz, box, window, heading, turns)
        pool: CandidatePool | None = self.memo.candidates.get(query)
        if pool is None:
            pool = self._in_memory(query)
            self.memo.candidates.put(query, pool, weight=1 + len(pool))
        return pool

    def _in_memory(self, query: CandidateQuery) -> CandidatePool:
        """The pool of `query`: the box, window and turn tests on the navpoint arrays. The
        turn is computed with numpy for all and with the C library (what the SQL uses) for
        a turn within TURN_MARGIN_DEG of a limit and for each drawn candidate."""
        cur, xyz, box, window, heading, turns = query
        in_box = (
            (self.x_lo <= _scalar_up(box[2]))
            & (self.x_hi >= _scalar_down(box[0]))
            & (self.y_lo <= _scalar_up(box[3]))
            & (self.y_hi >= _scalar_down(box[1]))
            & (self.ids != cur)
        )
        k = np.flatnonzero(in_box)
        dx, dy, dz = self.x[k] - xyz[0], self.y[k] - xyz[1], self.z[k] - xyz[2]
        dist = np.sqrt(dx * dx + dy * dy + dz * dz)
        near = np.flatnonzero((dist > window[0]) & (dist < window[1]))  # NaN (no z): never
        k, dx, dy, dist = k[near], dx[near], dy[near], dist[near]
        h = heading * RADIANS_PER_DEGREE
        bearing = np.arctan2(dy, dx) - h
        approx = np.abs(np.arctan2(np.sin(bearing), np.cos(bearing)) / RADIANS_PER_DEGREE)
        lo, hi, m = turns[0], turns[1], TURN_MARGIN_DEG
        keep = (approx >= lo + m) & (approx <= hi - m)
        for j in np.flatnonzero(~keep & (approx >= lo - m) & (approx <= hi + m)):
            keep[j] = lo <= _turn(float(dx[j]), float(dy[j]), h) <= hi
        sel = np.flatnonzero(keep)
        rows, dx, dy, dist = k[sel], dx[sel], dy[sel], dist[sel]
        ids = self.ids[rows]  # ascending, as the SQL's ORDER BY id

        def fetch(drawn: list[int]) -> list[Candidate]:
            out = []
            for i in drawn:
                j = int(np.searchsorted(ids, i))
                if j < len(ids) and ids[j] == i:
                    r = int(rows[j])
                    xyz_j = (float(self.x[r]), float(self.y[r]), float(self.z[r]))
                    turn = _turn(float(dx[j]), float(dy[j]), h)
                    out.append(Candidate(i, xyz_j, float(dist[j]), turn))
            return out

        return CandidatePool(ids.tolist(), fetch)

    def _reachable(self, source: int, box: Box) -> frozenset[int]:
        """The rows of the navpoints reachable from `source` over the reachspecs whose box
        comes within a margin of `box` (a superset of pgr_aStar's edges for the box)."""
        margin = 1e-6 + 2.0**-20 * max(abs(v) for v in box)
        x0, y0, x1, y1 = box[0] - margin, box[1] - margin, box[2] + margin, box[3] + margin
        exmin, eymin, exmax, eymax = self.e_box
        sel = (exmax >= x0) & (exmin <= x1) & (eymax >= y0) & (eymin <= y1)
        a, b, two = self.e_src[sel], self.e_dst[sel], self.e_two[sel]
        rows = np.concatenate([a, b[two]])
        cols = np.concatenate([b, a[two]])
        n = len(self.ids)
        graph = csr_matrix((np.ones(len(rows), dtype=np.int8), (rows, cols)), shape=(n, n))
        found = breadth_first_order(
            graph, self.row[source], directed=True, return_predecessors=False
        )
        return frozenset(found.tolist())

    def edges_sql(self, box: Box | None, noise: RouteNoise | None = None) -> str:
        """`PlannerDb.edges_sql`'s rows, a box's through `iia_api.box_edges` (its plan kept
        for the session, not planned at every pgr_aStar call); memoised."""
        if not self.cached:
            return super().edges_sql(box, noise)
        key = (box, noise if noise is not None and noise.active else None)
        text: str | None = self.memo.edges.get(key)
        if text is None:
            if box is None:
                text = super().edges_sql(box, noise)
            else:
                query: sql.Composable = _BOX_EDGES.format(
                    *(sql.Literal(v) for v in (self.frame.id, *map(float, box), self.frame.srid))
                )
                if noise is not None:
                    query = noise.wrap(query)
                text = query.as_string(self.conn)
            self.memo.edges.put(key, text)
        return text

    def db_astar(
        self, source: int, target: int, box: Box | None, noise: RouteNoise | None = None
    ) -> PathRows | None:
        """The segment A* in the database (`PlannerDb.astar`)."""
        return super().astar(source, target, box, noise)

    def path_rows(
        self, nodes: list[int], edges: list[int], agg_cost: list[float], noisy: bool = False
    ) -> PathRows:
        """A pgr_aStar answer's PathRows from the cached positions and lengths: what
        `PlannerDb.astar` reads for it (ST_X/Y/Z of each node, each edge's length and, for
        perceived costs, each edge's true cost `length * cost_factor`)."""
        k = [self.row[n] for n in nodes]
        e = np.searchsorted(self.e_ids, edges[:-1])
        return PathRows(
            nodes=nodes,
            xyz=[(float(self.x[i]), float(self.y[i]), float(self.z[i])) for i in k],
            step_lengths=[float(v) for v in self.e_length[e]],
            agg_cost=agg_cost,
            step_costs=[float(v) for v in self.e_cost[e]] if noisy else None,
        )

    def astar(
        self, source: int, target: int, box: Box | None, noise: RouteNoise | None = None
    ) -> PathRows | None:
        """`PlannerDb.astar`'s answer: from the memo when asked before, "no path" when the
        target is outside the (source, box)'s reachable set, else the database's."""
        if not self.cached:
            return self.db_astar(source, target, box, noise)
        memo = self.memo
        key = (source, target, box, noise if noise is not None and noise.active else None)
        if key in memo.paths:
            memo.hits += 1
            rows: PathRows | None = memo.paths[key]
            return rows
        # reachability does not depend on the costs, so route noise keeps the skip valid
        reach = memo.reach.get((source, box))
        if reach is not None and target in self.row and self.row[target] not in reach:
            self.skipped += 1
            return None
        rows = self.db_astar(source, target, box, noise)
        memo.paths.put(key, rows)
        if rows is None and self.edges_known and box is not None and source in self.row:
            if (source, box) not in memo.reach:  # another walker may have asked meanwhile
                memo.reach.put((source, box), self._reachable(source, box))
        return rows
