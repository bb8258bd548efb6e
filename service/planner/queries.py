"""The planner's named queries — candidate box, segment A*, line of sight, components.

Every database round trip of a plan goes through `PlannerDb`, which times it: this module is
the place to look when planning is slow. pgRouting takes its edge query as SQL text; that
text is composed with `psycopg.sql` (literals for the terrain id and the box), never by
string formatting.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass

import psycopg
from psycopg import sql

from service.errors import NotFound
from service.planner.noise import RouteNoise
from service.terrains import real_world

Box = tuple[float, float, float, float]  # xmin, ymin, xmax, ymax
XYZ = tuple[float, float, float]


@dataclass(frozen=True)
class Candidate:
    """A navpoint inside the distance window and the turn limit of the current navpoint."""

    id: int
    xyz: XYZ
    distance: float
    turn_deg: float


@dataclass(frozen=True)
class PathRows:
    """A pgr_aStar answer: the nodes, their positions, the reachspec length of each step,
    the cost pgr_aStar minimised from the first node to each node (the perceived cost when
    planned with route noise) and, with route noise, each step's true cost."""

    nodes: list[int]
    xyz: list[XYZ]
    step_lengths: list[float]
    agg_cost: list[float]
    step_costs: list[float] | None = None  # true costs when agg_cost is perceived

    @property
    def cost(self) -> float:
        """The minimised (perceived) cost of the whole path."""
        return self.agg_cost[-1]

    def true_cost(self, steps: int) -> float:
        """The true cost of the first `steps` steps."""
        if self.step_costs is None:
            return self.agg_cost[steps]
        return float(sum(self.step_costs[:steps]))


@dataclass(frozen=True)
class TerrainFrame:
    """What the planner needs to know about a terrain before its first query."""

    id: int
    unit_m: float
    srid: int  # of the stored navpoint geometries (the box must carry it)
    has_obstacles: bool
    obstacle_srid: int
    real_world: bool = False  # georeferenced (service.terrains.real_world): patience by default


def square(center: XYZ, half_width: float) -> Box:
    x, y = center[0], center[1]
    return (x - half_width, y - half_width, x + half_width, y + half_width)


# Box queries: the GiST on geom drives, the terrain is a filter (`terrain_id + 0` keeps the
# planner off the terrain_id btree, which it prefers when terrains share the frame, as UT2004
# maps do: a scan of the whole terrain, 6x slower; BENCHMARKS.md, bench:box_queries).
_EDGES_BOX = sql.SQL(
    "SELECT id, source, target, cost, reverse_cost, x1, y1, x2, y2 FROM iia_api.routing_edge"
    " WHERE terrain_id + 0 = {tid} AND geom && ST_MakeEnvelope({x0}, {y0}, {x1}, {y1}, {srid})"
    " ORDER BY id"
)
_EDGES_ALL = sql.SQL(
    "SELECT id, source, target, cost, reverse_cost, x1, y1, x2, y2 FROM iia_api.routing_edge"
    " WHERE terrain_id = {tid} ORDER BY id"
)

# Segment A*: Euclidean heuristic (code 4; the default 5 is inadmissible), epsilon 1. The
# positions and lengths are looked up per path row (lateral, not flattened: OFFSET 0) so
# the planner never hashes the whole navpoint/reachspec tables for a short path.
_ASTAR = """
SELECT a.node, n.x, n.y, n.z, coalesce(r.length, 0), a.agg_cost, coalesce(r.cost, 0)
FROM pgr_aStar(%(edges)s, %(s)s::bigint, %(t)s::bigint, directed => true, heuristic => 4,
               factor => 1.0, epsilon => 1.0) a
CROSS JOIN LATERAL (SELECT ST_X(geom) AS x, ST_Y(geom) AS y, ST_Z(geom) AS z
                    FROM iia.navpoint WHERE id = a.node OFFSET 0) n
LEFT JOIN LATERAL (SELECT length, length * cost_factor AS cost
                   FROM iia.reachspec WHERE id = a.edge OFFSET 0) r ON true
ORDER BY a.path_seq
"""


# Candidate box: the primary filter is the GiST index alone (`&&`, the SDO_FILTER step); the
# distance window and the turn limit are the secondary filter. The turn is the bearing minus
# the heading wrapped by atan2(sin, cos) to (-180, 180], absolute. Ordered by id: no dependence
# on row order. The `OFFSET 0` fences keep PostgreSQL from inlining the subqueries, which
# would evaluate ST_X/ST_Y/ST_Z and the distance and turn once per use in the filter (seven
# geometry reads a row instead of one: 1.5x slower on a 6,500-navpoint box; bench:navmesh_iia).
_CANDIDATE_SELECT = sql.SQL("""
SELECT id, x, y, z, dist, turn FROM (
    SELECT id, x, y, z, sqrt(dx * dx + dy * dy + dz * dz) AS dist,
           abs(degrees(atan2(sin(atan2(dy, dx) - radians(%(heading)s)),
                             cos(atan2(dy, dx) - radians(%(heading)s))))) AS turn
    FROM (
        SELECT id, x, y, z, x - %(cx)s AS dx, y - %(cy)s AS dy, z - %(cz)s AS dz
        FROM (
            SELECT n.id, ST_X(n.geom) AS x, ST_Y(n.geom) AS y, ST_Z(n.geom) AS z
            FROM iia.navpoint n
            WHERE {where}
            OFFSET 0
        ) box
    ) d
    OFFSET 0
) q
{then}""")
_IN_BOX = sql.SQL(
    "n.terrain_id + 0 = %(tid)s"
    " AND n.geom && ST_MakeEnvelope(%(x0)s, %(y0)s, %(x1)s, %(y1)s, %(srid)s)"
    " AND n.id <> %(cur)s"
)
_IN_WINDOW = sql.SQL(
    "WHERE dist > %(inner)s AND dist < %(outer)s AND turn >= %(tmin)s AND turn <= %(tmax)s"
)
_CANDIDATES = _CANDIDATE_SELECT.format(
    where=_IN_BOX, then=sql.SQL("{} ORDER BY id").format(_IN_WINDOW)
).as_string()
# The pool of a segment as one array of ids (a row per candidate costs 4x as much to send
# and build when a late segment's box holds most of a large map; bench:iia_edges), and the
# rows of the drawn ones, computed by the same expressions.
_CANDIDATE_IDS = (
    sql.SQL("SELECT coalesce(array_agg(id ORDER BY id), '{{}}') FROM ({}) pool")
    .format(_CANDIDATE_SELECT.format(where=_IN_BOX, then=_IN_WINDOW))
    .as_string()
)
_CANDIDATE_ROWS = _CANDIDATE_SELECT.format(
    where=sql.SQL("n.terrain_id + 0 = %(tid)s AND n.id = ANY(%(ids)s::bigint[])"),
    then=sql.SQL("ORDER BY id"),
).as_string()


@dataclass(frozen=True)
class CandidatePool:
    """A segment's candidates: their ids in id order, and their rows on demand (`details`)."""

    ids: list[int]
    fetch: Callable[[list[int]], list[Candidate]]

    def __len__(self) -> int:
        return len(self.ids)

    def details(self, ids: list[int]) -> list[Candidate]:
        """The candidates `ids` (drawn from this pool), in that order."""
        by_id = {c.id: c for c in self.fetch(ids)} if ids else {}
        return [by_id[i] for i in ids if i in by_id]

    @classmethod
    def of(cls, candidates: Sequence[Candidate]) -> CandidatePool:
        """A pool of candidates already read."""
        by_id = {c.id: c for c in candidates}
        return cls([c.id for c in candidates], lambda ids: [by_id[i] for i in ids])


# Line of sight: a sight line is blocked when it intersects an obstacle (GiST on obstacle).
_VISIBLE = """
SELECT c.id
FROM unnest(%(ids)s::bigint[], %(xs)s::float8[], %(ys)s::float8[]) AS c(id, x, y)
WHERE NOT EXISTS (
    SELECT 1 FROM iia.obstacle o
    WHERE o.terrain_id = %(tid)s
      AND ST_Intersects(o.geom, ST_SetSRID(ST_MakeLine(ST_MakePoint(%(cx)s, %(cy)s),
                                                       ST_MakePoint(c.x, c.y)), %(srid)s))
)
ORDER BY c.id
"""

_FRAME = """
SELECT t.unit_m,
       (SELECT ST_SRID(n.geom) FROM iia.navpoint n WHERE n.terrain_id = t.id LIMIT 1),
       (SELECT ST_SRID(o.geom) FROM iia.obstacle o WHERE o.terrain_id = t.id LIMIT 1),
       t.srid
FROM iia.terrain t WHERE t.id = %s
"""

_COMPONENTS_LOCK = 0x11A_C0C0


class PlannerDb:
    """The planner's connection to one terrain, with a timer over every query."""

    def __init__(
        self, conn: psycopg.Connection, terrain_id: int, writer: psycopg.Connection | None = None
    ) -> None:
        self.conn = conn
        self.writer = writer or conn  # the primary's, for the component cache (conn: a replica's)
        self.query_ms = 0.0
        self.queries = 0
        #: a subclass that answers `candidates` without a round trip sets this
        self.pools_in_memory = False
        with self._timed():
            row = conn.execute(_FRAME, (terrain_id,)).fetchone()
        if row is None:
            raise NotFound(f"no terrain with id {terrain_id}", field="terrain")
        self.frame = TerrainFrame(
            id=terrain_id,
            unit_m=float(row[0]),
            srid=int(row[1] or 0),
            has_obstacles=row[2] is not None,
            obstacle_srid=int(row[2] or 0),
            real_world=real_world(int(row[3])),
        )

    @contextmanager
    def _timed(self) -> Iterator[None]:
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.query_ms += (time.perf_counter() - t0) * 1000.0
            self.queries += 1

    def edges_sql(self, box: Box | None, noise: RouteNoise | None = None) -> str:
        """The edges query pgr_aStar runs: the reachspecs that `&&` the box, or all of them,
        with the perceived costs of `noise` when given."""
        tid = sql.Literal(self.frame.id)
        query: sql.Composable
        if box is None:
            query = _EDGES_ALL.format(tid=tid)
        else:
            query = _EDGES_BOX.format(
                tid=tid,
                x0=sql.Literal(float(box[0])),
                y0=sql.Literal(float(box[1])),
                x1=sql.Literal(float(box[2])),
                y1=sql.Literal(float(box[3])),
                srid=sql.Literal(self.frame.srid),
            )
        if noise is not None:
            query = noise.wrap(query)
        return query.as_string(self.conn)

    def astar(
        self, source: int, target: int, box: Box | None, noise: RouteNoise | None = None
    ) -> PathRows | None:
        """One pgr_aStar source → target over the box's reachspecs (None: the whole graph),
        minimising the perceived costs of `noise` when given."""
        edges = self.edges_sql(box, noise)
        with self._timed():
            rows = self.conn.execute(_ASTAR, {"edges": edges, "s": source, "t": target}).fetchall()
        if not rows:
            return None
        noisy = noise is not None and noise.active
        return PathRows(
            nodes=[int(r[0]) for r in rows],
            xyz=[(float(r[1]), float(r[2]), float(r[3])) for r in rows],
            step_lengths=[float(r[4]) for r in rows[:-1]],
            agg_cost=[float(r[5]) for r in rows],
            step_costs=[float(r[6]) for r in rows[:-1]] if noisy else None,
        )

    def _candidate_params(
        self,
        cur: int,
        xyz: XYZ,
        box: Box,
        window: tuple[float, float],
        heading: float,
        turns: tuple[float, float],
    ) -> dict[str, object]:
        return {
            "tid": self.frame.id,
            "cur": cur,
            "cx": xyz[0],
            "cy": xyz[1],
            "cz": xyz[2],
            "x0": box[0],
            "y0": box[1],
            "x1": box[2],
            "y1": box[3],
            "srid": self.frame.srid,
            "inner": window[0],
            "outer": window[1],
            "heading": heading,
            "tmin": turns[0],
            "tmax": turns[1],
        }

    def candidates(
        self,
        cur: int,
        xyz: XYZ,
        box: Box,
        window: tuple[float, float],
        heading: float,
        turns: tuple[float, float],
    ) -> list[Candidate]:
        """Navpoints p in the box with window[0] < dist(cur, p) < window[1] and a turn from
        `heading` to the bearing cur → p within `turns` (degrees), ordered by id."""
        params = self._candidate_params(cur, xyz, box, window, heading, turns)
        with self._timed():
            rows = self.conn.execute(_CANDIDATES, params).fetchall()
            return [Candidate(r[0], (r[1], r[2], r[3]), r[4], r[5]) for r in rows]

    def candidate_pool(
        self,
        cur: int,
        xyz: XYZ,
        box: Box,
        window: tuple[float, float],
        heading: float,
        turns: tuple[float, float],
    ) -> CandidatePool:
        """The candidates of `candidates` as a pool: their ids now, the rows of the drawn ones
        when drawn (the same values); all of `candidates` at once where `pools_in_memory`."""
        if self.pools_in_memory:
            return CandidatePool.of(self.candidates(cur, xyz, box, window, heading, turns))
        params = self._candidate_params(cur, xyz, box, window, heading, turns)
        with self._timed():
            row = self.conn.execute(_CANDIDATE_IDS, params).fetchone()
        ids = [int(i) for i in (row[0] if row is not None else [])]

        def fetch(drawn: list[int]) -> list[Candidate]:
            with self._timed():
                rows = self.conn.execute(_CANDIDATE_ROWS, {**params, "ids": drawn}).fetchall()
            return [Candidate(r[0], (r[1], r[2], r[3]), r[4], r[5]) for r in rows]

        return CandidatePool(ids, fetch)

    def visible(self, xyz: XYZ, points: Sequence[tuple[int, XYZ]]) -> set[int]:
        """The ids among `points` whose sight line from xyz crosses no obstacle."""
        if not self.frame.has_obstacles:
            return {p[0] for p in points}
        if not points:
            return set()
        params = {
            "tid": self.frame.id,
            "cx": xyz[0],
            "cy": xyz[1],
            "srid": self.frame.obstacle_srid,
            "ids": [p[0] for p in points],
            "xs": [p[1][0] for p in points],
            "ys": [p[1][1] for p in points],
        }
        with self._timed():
            rows = self.conn.execute(_VISIBLE, params).fetchall()
        return {int(r[0]) for r in rows}

    def position(self, navpoint_id: int) -> XYZ:
        with self._timed():
            row = self.conn.execute(
                "SELECT ST_X(geom), ST_Y(geom), ST_Z(geom) FROM iia.navpoint"
                " WHERE id = %s AND terrain_id = %s",
                (navpoint_id, self.frame.id),
            ).fetchone()
        if row is None:
            raise NotFound(f"no navpoint {navpoint_id} on this terrain", field="navpoint")
        return (float(row[0]), float(row[1]), float(row[2]))

    def connected(self, a: int, b: int) -> bool:
        """Whether a and b share a component (edges undirected), from the component cache."""
        with self._timed():
            found = self._cached_components(a, b)
            if len(found) < 2:
                found = self._refresh_components(a, b)
        return len(found) == 2 and found[a] == found[b]

    def _cached_components(
        self, a: int, b: int, conn: psycopg.Connection | None = None
    ) -> dict[int, int]:
        rows = (
            (conn or self.conn)
            .execute(
                "SELECT navpoint_id, component FROM iia.navpoint_component"
                " WHERE terrain_id = %s AND navpoint_id IN (%s, %s)",
                (self.frame.id, a, b),
            )
            .fetchall()
        )
        return {int(r[0]): int(r[1]) for r in rows}

    def _refresh_components(self, a: int, b: int) -> dict[int, int]:
        """Recompute the terrain's components (serialised per terrain; once, if concurrent)."""
        tid, w = self.frame.id, self.writer
        with w.transaction():
            w.execute("SELECT pg_advisory_xact_lock(%s::int, %s::int)", (_COMPONENTS_LOCK, tid))
            found = self._cached_components(a, b, w)
            if len(found) == 2:  # another request computed them meanwhile
                return found
            w.execute("DELETE FROM iia.component_cache WHERE terrain_id = %s", (tid,))
            w.execute(
                "INSERT INTO iia.component_cache (terrain_id, components) VALUES (%s, 0)", (tid,)
            )
            w.execute(
                "INSERT INTO iia.navpoint_component (terrain_id, navpoint_id, component)"
                " SELECT %s, navpoint_id, component FROM iia_api.terrain_components(%s)",
                (tid, tid),
            )
            w.execute(
                "UPDATE iia.component_cache SET components = (SELECT count(DISTINCT component)"
                " FROM iia.navpoint_component WHERE terrain_id = %s) WHERE terrain_id = %s",
                (tid, tid),
            )
            return self._cached_components(a, b, w)
