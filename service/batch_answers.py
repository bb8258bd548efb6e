"""A planning step of lockstep walkers answered on one connection: every walker's segment A*
in one set statement, every walker's sight lines in one more, any other read one after the
other (`service.batch_lockstep` drives the walkers; this module only answers them).

Each answer is what the walker's `PlannerDb` would have read alone: the set statements run
the same `pgr_aStar` call and the same `ST_Intersects` test per input row, and a path's
positions, step lengths and true step costs come from the terrain cache, the values
`PlannerDb.astar` reads for it. A set statement that fails is re-run one request at a time,
so a database error lands on the walker that caused it.
"""

from __future__ import annotations

import copy
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import psycopg

from service.batch_db import CachedPlannerDb
from service.planner.noise import RouteNoise
from service.planner.queries import XYZ, Box, PathRows

# The A* of many walkers; the same call as service.planner.queries._ASTAR, per input row.
ASTAR_MANY = """
SELECT u.k, a.node, a.edge, a.agg_cost
FROM unnest(%(q)s::text[], %(s)s::bigint[], %(t)s::bigint[]) WITH ORDINALITY AS u(q, s, t, k)
CROSS JOIN LATERAL pgr_aStar(u.q, u.s, u.t, directed => true, heuristic => 4,
                             factor => 1.0, epsilon => 1.0) a
ORDER BY u.k, a.path_seq
"""
# The sight lines of many walkers; service.planner.queries._VISIBLE per (walker k, point).
VISIBLE_MANY = """
SELECT c.k, c.id
FROM unnest(%(k)s::int[], %(ids)s::bigint[], %(xs)s::float8[], %(ys)s::float8[],
            %(cxs)s::float8[], %(cys)s::float8[]) AS c(k, id, x, y, cx, cy)
WHERE NOT EXISTS (
    SELECT 1 FROM iia.obstacle o
    WHERE o.terrain_id = %(tid)s
      AND ST_Intersects(o.geom, ST_SetSRID(ST_MakeLine(ST_MakePoint(c.cx, c.cy),
                                                       ST_MakePoint(c.x, c.y)), %(srid)s))
)
"""

Search = tuple[int, int, Box | None, RouteNoise | None]  # source, target, box, noise
Sight = tuple[XYZ, Sequence[tuple[int, XYZ]]]  # from, the points to see


@dataclass
class Request:
    """A walker's read: a segment A* (`astar`), sight lines (`visible`) or any `call(conn)`;
    the driver sets its `result` or `error`."""

    astar: Search | None = None
    visible: Sight | None = None
    call: Callable[[psycopg.Connection], Any] | None = None
    result: Any = None
    error: BaseException | None = None


class Rows:
    """A statement's answer, fetched by the driver: what the planner reads of a cursor."""

    def __init__(self, cur: psycopg.Cursor[Any]) -> None:
        self.rows = cur.fetchall() if cur.description is not None else []
        self.rowcount = cur.rowcount

    def fetchone(self) -> Any:
        return self.rows[0] if self.rows else None

    def fetchall(self) -> list[Any]:
        return self.rows


@dataclass
class Counts:
    """What a group's walkers asked, and the statements that answered them."""

    statements: int = 0  # round trips made for the walkers
    searches: int = 0  # segment A* asked by the walkers
    sent: int = 0  # of them, the distinct ones the statements ran
    search_statements: int = 0  # statements that answered them
    sights: int = 0  # sight-line tests asked by the walkers
    sight_statements: int = 0  # statements that answered them


class StepAnswers:
    """Answers planning steps on `conn` (one step at a time: a connection runs one
    statement at a time), with the terrain cache's arrays."""

    def __init__(self, conn: psycopg.Connection, cache: CachedPlannerDb) -> None:
        self.conn = conn
        self.cache = copy.copy(cache)  # the shared arrays; its own reads on `conn`
        self.cache.conn = self.cache.writer = conn
        self.counts = Counts()

    def answer(self, batch: list[Request]) -> None:
        """Set the result (or error) of every request of a planning step."""
        self._together([r for r in batch if r.astar is not None], self._astar_many, self._astar_one)
        self._together(
            [r for r in batch if r.visible is not None], self._visible_many, self._visible_one
        )
        for r in batch:
            if r.call is not None:
                self._one(r, r.call)

    def _together(
        self,
        reqs: list[Request],
        many: Callable[[list[Request]], None],
        one: Callable[[Request], Callable[[psycopg.Connection], Any]],
    ) -> None:
        """`reqs` answered by one statement (`many`); if it fails, each alone (`one`)."""
        if not reqs:
            return
        try:
            many(reqs)
        except psycopg.Error:
            self.conn.rollback()  # read-only: nothing lost; each alone, to blame one
            for r in reqs:
                self._one(r, one(r))

    def _one(self, r: Request, call: Callable[[psycopg.Connection], Any]) -> None:
        try:
            self.counts.statements += 1
            r.result = call(self.conn)
        except psycopg.Error as exc:
            self.conn.rollback()
            r.error = exc

    def _astar_many(self, searches: list[Request]) -> None:
        """Every walker's search in one statement; the same search asked by several walkers
        (the same edges query, source and target) runs once."""
        self.counts.statements += 1
        self.counts.search_statements += 1
        self.counts.searches += len(searches)
        jobs = [r.astar for r in searches if r.astar is not None]
        asked = [(self.cache.edges_sql(box, noise), s, t) for s, t, box, noise in jobs]
        distinct = list(dict.fromkeys(asked))
        self.counts.sent += len(distinct)
        params = {
            "q": [q for q, _, _ in distinct],
            "s": [s for _, s, _ in distinct],
            "t": [t for _, _, t in distinct],
        }
        paths: dict[int, tuple[list[int], list[int], list[float]]] = {}
        for k, node, edge, cost in self.conn.execute(ASTAR_MANY, params).fetchall():
            nodes, edges, costs = paths.setdefault(int(k) - 1, ([], [], []))
            nodes.append(int(node))
            edges.append(int(edge))
            costs.append(float(cost))
        where = {a: i for i, a in enumerate(distinct)}
        for r, a, (_, _, _, noise) in zip(searches, asked, jobs, strict=True):
            found = paths.get(where[a])
            noisy = noise is not None and noise.active
            r.result = None if found is None else self.cache.path_rows(*found, noisy=noisy)

    def _astar_one(self, r: Request) -> Callable[[psycopg.Connection], PathRows | None]:
        """The single-walker A* of `r`, on this connection."""
        assert r.astar is not None
        source, target, box, noise = r.astar
        return lambda _conn: self.cache.db_astar(source, target, box, noise)

    def _visible_many(self, sights: list[Request]) -> None:
        self.counts.statements += 1
        self.counts.sight_statements += 1
        self.counts.sights += len(sights)
        jobs = [r.visible for r in sights if r.visible is not None]
        rows = [(k, p, xyz) for k, (xyz, points) in enumerate(jobs) for p in points]
        frame = self.cache.frame
        params = {
            "tid": frame.id,
            "srid": frame.obstacle_srid,
            "k": [k for k, _, _ in rows],
            "ids": [p[0] for _, p, _ in rows],
            "xs": [p[1][0] for _, p, _ in rows],
            "ys": [p[1][1] for _, p, _ in rows],
            "cxs": [xyz[0] for _, _, xyz in rows],
            "cys": [xyz[1] for _, _, xyz in rows],
        }
        seen: list[set[int]] = [set() for _ in jobs]
        for k, i in self.conn.execute(VISIBLE_MANY, params).fetchall():
            seen[int(k)].add(int(i))
        for r, found in zip(sights, seen, strict=True):
            r.result = found

    def _visible_one(self, r: Request) -> Callable[[psycopg.Connection], set[int]]:
        """The single-walker sight lines of `r`, on this connection."""
        assert r.visible is not None
        xyz, points = r.visible
        return lambda _conn: self.cache.visible(xyz, points)
