"""Many walkers planned in lockstep on one connection: one round trip per planning step for
all of them.

Each route of a group is planned by the unchanged planner (`plan_request`, `plan_iia`) in
its own greenlet, a coroutine with its own stack: its database reads do not run there but are
handed to the driver (the greenlet that owns the connection), which runs every walker until
it waits or is done, then answers all their requests at once: every walker's segment A*
(with or without route noise) in **one** statement (`pgr_aStar` laterally over the walkers'
edge queries, the path's positions, lengths and true costs taken from the terrain cache),
every walker's sight lines in one more, any other read (profiles) one after the other. A
hand-over is a switch in one thread (no thread wakes, no lock), and each walker sees exactly
the answers it would have seen alone, so the routes equal the single requests' for the same
seeds.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import greenlet
import psycopg

from service.batch_db import CachedPlannerDb
from service.planner.noise import RouteNoise
from service.planner.queries import XYZ, Box, PathRows

# The A* of many walkers; the same call as service.planner.queries._ASTAR, per input row.
_ASTAR_MANY = """
SELECT u.k, a.node, a.edge, a.agg_cost
FROM unnest(%(q)s::text[], %(s)s::bigint[], %(t)s::bigint[]) WITH ORDINALITY AS u(q, s, t, k)
CROSS JOIN LATERAL pgr_aStar(u.q, u.s, u.t, directed => true, heuristic => 4,
                             factor => 1.0, epsilon => 1.0) a
ORDER BY u.k, a.path_seq
"""
# The sight lines of many walkers; service.planner.queries._VISIBLE per (walker k, point).
_VISIBLE_MANY = """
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
class _Request:
    """A walker's read: a segment A* (`astar`), sight lines (`visible`) or any `call(conn)`."""

    astar: Search | None = None
    visible: Sight | None = None
    call: Callable[[psycopg.Connection], Any] | None = None
    result: Any = None
    error: BaseException | None = None


class _Rows:
    """A statement's answer, fetched by the driver: what the planner reads of a cursor."""

    def __init__(self, cur: psycopg.Cursor[Any]) -> None:
        self.rows = cur.fetchall() if cur.description is not None else []
        self.rowcount = cur.rowcount

    def fetchone(self) -> Any:
        return self.rows[0] if self.rows else None

    def fetchall(self) -> list[Any]:
        return self.rows


@dataclass
class Lockstep:
    """The driver: runs `jobs` (each given its walker's planner db and connection proxy) in
    lockstep and returns each one's result or exception, in order."""

    conn: psycopg.Connection
    cache: CachedPlannerDb
    statements: int = 0  # round trips made for the walkers
    searches: int = 0  # segment A* asked by the walkers
    search_statements: int = 0  # statements that answered them
    sights: int = 0  # sight-line tests asked by the walkers
    sight_statements: int = 0  # statements that answered them
    _pending: list[tuple[_Request, greenlet.greenlet]] = field(default_factory=list)
    _driver: greenlet.greenlet | None = None

    def submit(self, req: _Request) -> Any:
        """From a walker: hand `req` to the driver and wait until it answers."""
        assert self._driver is not None, "submit outside Lockstep.run"
        self._pending.append((req, greenlet.getcurrent()))
        self._driver.switch()
        if req.error is not None:
            raise req.error
        return req.result

    def run(self, jobs: Sequence[Callable[[WalkerDb, ProxyConn], Any]]) -> list[Any]:
        results: list[Any] = [None] * len(jobs)
        proxy = ProxyConn(self)

        def walk(i: int) -> None:
            try:
                results[i] = jobs[i](WalkerDb(self.cache, self, proxy), proxy)
            except BaseException as exc:  # handed to the caller, in its place
                results[i] = exc

        self._driver = greenlet.getcurrent()
        try:
            # each walker a greenlet: it runs until it submits a read (switching back
            # here) or ends (returning here, its parent)
            ready = [greenlet.greenlet(lambda i=i: walk(i)) for i in range(len(jobs))]
            while ready:
                for g in ready:
                    g.switch()
                batch, self._pending = self._pending, []
                try:
                    self._answer([r for r, _ in batch])
                except BaseException as exc:  # not the database's: every walker of the step fails
                    for req, _ in batch:
                        req.error = req.error or exc
                ready = [g for _, g in batch]
        finally:
            self._driver = None
        return results

    def _answer(self, batch: list[_Request]) -> None:
        self._together([r for r in batch if r.astar is not None], self._astar_many, self._astar_one)
        self._together(
            [r for r in batch if r.visible is not None], self._visible_many, self._visible_one
        )
        for r in batch:
            if r.call is not None:
                self._one(r, r.call)

    def _together(
        self,
        reqs: list[_Request],
        many: Callable[[list[_Request]], None],
        one: Callable[[_Request], Callable[[psycopg.Connection], Any]],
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

    def _one(self, r: _Request, call: Callable[[psycopg.Connection], Any]) -> None:
        try:
            self.statements += 1
            r.result = call(self.conn)
        except psycopg.Error as exc:
            self.conn.rollback()
            r.error = exc

    def _astar_many(self, searches: list[_Request]) -> None:
        self.statements += 1
        self.search_statements += 1
        self.searches += len(searches)
        jobs = [r.astar for r in searches if r.astar is not None]
        params = {
            "q": [self.cache.edges_sql(box, noise) for _, _, box, noise in jobs],
            "s": [s for s, _, _, _ in jobs],
            "t": [t for _, t, _, _ in jobs],
        }
        paths: dict[int, tuple[list[int], list[int], list[float]]] = {}
        for k, node, edge, cost in self.conn.execute(_ASTAR_MANY, params).fetchall():
            nodes, edges, costs = paths.setdefault(int(k) - 1, ([], [], []))
            nodes.append(int(node))
            edges.append(int(edge))
            costs.append(float(cost))
        for i, (r, (_, _, _, noise)) in enumerate(zip(searches, jobs, strict=True)):
            found = paths.get(i)
            noisy = noise is not None and noise.active
            r.result = None if found is None else self.cache.path_rows(*found, noisy=noisy)

    def _astar_one(self, r: _Request) -> Callable[[psycopg.Connection], PathRows | None]:
        """The single-walker A* of `r`, on the cache's (the driver's) connection."""
        assert r.astar is not None
        source, target, box, noise = r.astar
        return lambda _conn: self.cache.db_astar(source, target, box, noise)

    def _visible_many(self, sights: list[_Request]) -> None:
        self.statements += 1
        self.sight_statements += 1
        self.sights += len(sights)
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
        for k, i in self.conn.execute(_VISIBLE_MANY, params).fetchall():
            seen[int(k)].add(int(i))
        for r, found in zip(sights, seen, strict=True):
            r.result = found

    def _visible_one(self, r: _Request) -> Callable[[psycopg.Connection], set[int]]:
        """The single-walker sight lines of `r`, on the cache's connection."""
        assert r.visible is not None
        xyz, points = r.visible
        return lambda _conn: self.cache.visible(xyz, points)


class ProxyConn:
    """What a walker's code holds as its connection: `execute` and `cursor().execute` go
    through the driver."""

    def __init__(self, driver: Lockstep, **cursor: Any) -> None:
        self.driver = driver
        self.kwargs = cursor

    def cursor(self, **kwargs: Any) -> ProxyConn:
        return ProxyConn(self.driver, **kwargs)

    def __enter__(self) -> ProxyConn:
        return self

    def __exit__(self, *exc: object) -> None:
        return None

    def execute(self, query: Any, params: Any = None) -> _Rows:
        kwargs = self.kwargs
        request = _Request(call=lambda c: _Rows(c.cursor(**kwargs).execute(query, params)))
        return self.driver.submit(request)  # type: ignore[no-any-return]


class WalkerDb(CachedPlannerDb):
    """One walker's view of the terrain cache: its own per-route state, the shared arrays;
    the segment A* and every other read through the driver."""

    def __init__(self, shared: CachedPlannerDb, driver: Lockstep, proxy: ProxyConn) -> None:
        self.__dict__.update(shared.__dict__)
        self.shared = shared
        self.driver = driver
        self.conn = proxy  # type: ignore[assignment]
        self.writer = proxy  # type: ignore[assignment]
        self.query_ms, self.queries = 0.0, 0
        self.unreachable = None
        self.skipped = 0

    def edges_sql(self, box: Box | None, noise: RouteNoise | None = None) -> str:
        return self.shared.edges_sql(box, noise)

    def db_astar(
        self, source: int, target: int, box: Box | None, noise: RouteNoise | None = None
    ) -> PathRows | None:
        with self._timed():
            return self.driver.submit(_Request(astar=(source, target, box, noise)))  # type: ignore[no-any-return]

    def visible(self, xyz: XYZ, points: Sequence[tuple[int, XYZ]]) -> set[int]:
        if not self.frame.has_obstacles:
            return {p[0] for p in points}
        if not points:
            return set()
        with self._timed():
            return self.driver.submit(_Request(visible=(xyz, list(points))))  # type: ignore[no-any-return]
