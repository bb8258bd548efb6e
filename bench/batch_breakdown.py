"""Where a batch route's time goes: `plan_batch` run in this process on one connection (the
phases one after another, so each can be timed), with timers around its parts.

Phases (ms a route): the planning step's set statements in the database (execute and fetch
of the segment A* and sight-line statements), the Python around them (composing the edge
queries, the paths from the cache), the walkers' own Python (the planner, candidate pools,
reachable sets, hand-overs: the lockstep's time less the two before), storing the chunks
(INSERT, COPY, external ids and building the answers) and their COMMIT (with the metric
flush), the NDJSON encoding, and the rest (ends, chunking, the terrain cache).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

import psycopg

import service.batch as batch_mod
from service.batch import BatchRequest, ndjson_line, plan_batch
from service.batch_answers import ASTAR_MANY, VISIBLE_MANY, StepAnswers
from service.batch_db import CachedPlannerDb
from service.batch_lockstep import Lockstep
from service.routing import RouteRequest


@contextmanager
def _timed(owner: Any, name: str, into: dict[str, float], key: str) -> Iterator[None]:
    """`owner.name` (a function or method) adds its wall time to `into[key]` meanwhile."""
    original: Callable[..., Any] = getattr(owner, name)

    def timed(*args: Any, **kwargs: Any) -> Any:
        t0 = time.perf_counter()
        try:
            return original(*args, **kwargs)
        finally:
            into[key] = into.get(key, 0.0) + time.perf_counter() - t0

    setattr(owner, name, timed)
    try:
        yield
    finally:
        setattr(owner, name, original)


@contextmanager
def _statements(into: dict[str, float]) -> Iterator[None]:
    """The set statements' execute + fetch (segment A* and sight lines)."""
    execute = psycopg.Connection.execute
    keys = {id(ASTAR_MANY): "db_astar", id(VISIBLE_MANY): "db_sight"}

    def timed(self: psycopg.Connection, query: Any, *args: Any, **kwargs: Any) -> Any:
        if id(query) not in keys:
            return execute(self, query, *args, **kwargs)
        t0 = time.perf_counter()
        rows = execute(self, query, *args, **kwargs).fetchall()
        into[keys[id(query)]] = into.get(keys[id(query)], 0.0) + time.perf_counter() - t0
        return _Fetched(rows)

    psycopg.Connection.execute = timed  # type: ignore[assignment,method-assign]
    try:
        yield
    finally:
        psycopg.Connection.execute = execute  # type: ignore[method-assign]


class _Fetched:
    """A cursor's rows, fetched inside the timer."""

    def __init__(self, rows: list[Any]) -> None:
        self.rows = rows

    def fetchall(self) -> list[Any]:
        return self.rows

    def fetchone(self) -> Any:
        return self.rows[0] if self.rows else None

    def __iter__(self) -> Iterator[Any]:
        return iter(self.rows)


def breakdown(
    url: str, terrain: str, bodies: list[dict[str, Any]], rounds: int = 3
) -> dict[str, float]:
    """ms a route of each phase of a batch of `bodies` (and `wall`, the whole), planned
    in-process on one connection after a warm-up batch: the round of least wall time of
    `rounds` (the seeds shifted by 1000 a round); `halves`: the least wall time of the same
    batches planned in two half-groups on two connections (no timers)."""
    best: dict[str, float] = {"wall": float("inf")}
    halves = float("inf")
    with psycopg.connect(url) as conn, psycopg.connect(url) as second:
        warm = BatchRequest(routes=[RouteRequest.model_validate(b) for b in bodies[:8]])
        list(plan_batch(conn, terrain, warm))
        for k in range(rounds):
            shifted = [{**b, "seed": int(b.get("seed") or 0) + 1000 * k} for b in bodies]
            found = _round(conn, terrain, shifted)
            best = found if found["wall"] < best["wall"] else best
            req = BatchRequest(routes=[RouteRequest.model_validate(b) for b in shifted])
            t0 = time.perf_counter()
            for out in plan_batch(conn, terrain, req, second=second):
                ndjson_line(out)
            halves = min(halves, (time.perf_counter() - t0) * 1000.0 / len(bodies))
    return best | {"halves": halves}


def _round(
    conn: psycopg.Connection, terrain: str, bodies: list[dict[str, Any]]
) -> dict[str, float]:
    req = BatchRequest(routes=[RouteRequest.model_validate(b) for b in bodies])
    t: dict[str, float] = {}
    drivers: list[Lockstep] = []
    caches: list[CachedPlannerDb] = []
    with (
        seen(Lockstep, drivers),
        seen(CachedPlannerDb, caches),
        _timed(Lockstep, "run", t, "lockstep"),
        _timed(StepAnswers, "answer", t, "answer"),
        _timed(batch_mod, "store_runs", t, "store"),
        _timed(psycopg.Connection, "commit", t, "commit"),
        _statements(t),
    ):
        t0 = time.perf_counter()
        encode = 0.0
        for out in plan_batch(conn, terrain, req):
            t1 = time.perf_counter()
            ndjson_line(out)
            encode += time.perf_counter() - t1
        wall = time.perf_counter() - t0
    db = t.get("db_astar", 0.0) + t.get("db_sight", 0.0)
    answer = t.get("answer", 0.0)
    parts = {
        "db_astar": t.get("db_astar", 0.0),
        "db_sight": t.get("db_sight", 0.0),
        "answer_py": answer - db,
        "walkers": t.get("lockstep", 0.0) - answer,
        "store": t.get("store", 0.0),
        "commit": t.get("commit", 0.0),
        "encode": encode,
    }
    parts["rest"] = wall - sum(parts.values())
    parts["wall"] = wall
    n = len(bodies)
    out = {k: v * 1000.0 / n for k, v in parts.items()}
    # searches a route: answered from the memo, asked of the driver, run by pgr_aStar
    out["memo_hits"] = sum(c.memo.hits for c in caches) / n
    out["asked"] = sum(d.counts.searches for d in drivers) / n
    out["sent"] = sum(d.counts.sent for d in drivers) / n
    return out


@contextmanager
def seen(cls: type, into: list[Any]) -> Iterator[None]:
    """Every `cls` made meanwhile, appended to `into`."""
    init = cls.__init__  # type: ignore[misc]

    def seen(self: Any, *args: Any, **kwargs: Any) -> None:
        init(self, *args, **kwargs)
        into.append(self)

    cls.__init__ = seen  # type: ignore[misc]
    try:
        yield
    finally:
        cls.__init__ = init  # type: ignore[misc]
