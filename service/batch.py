"""Batch route planning: many route requests on one terrain, planned in lockstep and stored
as runs in chunks (one transaction a chunk: one INSERT for its runs, one COPY for their
segments, `service.batch_store`).

What a batch saves over single requests (docs/batch.md): the HTTP request and pool checkout
of each route, the terrain's frame, one COMMIT (and its metric flush) a route, the run
inserts' round trips and reading the runs back. Every route is planned exactly as
`service.routing.plan_and_store` plans it, so a route of a batch equals the single route for
the same request and seed.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any, cast

import orjson
import psycopg
from pydantic import BaseModel, ConfigDict, Field, model_validator

from service.batch_db import CachedPlannerDb
from service.batch_ends import Ends, EndsMemo
from service.batch_lockstep import Lockstep, ProxyConn, WalkerDb
from service.batch_store import store_runs
from service.db import translate_errors
from service.errors import DeadlineExceeded, DomainError, InvalidInput
from service.planner.queries import PlannerDb
from service.routing import MAX_SEED, RouteRequest, plan_request
from service.runs import NewRun
from service.terrains import terrain_id

#: Routes planned before their runs are stored and committed together.
CHUNK = 64


class BatchRequest(BaseModel):
    """Route requests (each the body of a single route request) and a seed base: a route
    without its own seed gets `seed_base + its index`, or a drawn seed without a base."""

    model_config = ConfigDict(extra="forbid")

    routes: list[RouteRequest] = Field(min_length=1)
    seed_base: int | None = Field(default=None, ge=0, le=MAX_SEED)

    @model_validator(mode="after")
    def _seeds_fit(self) -> BatchRequest:
        if self.seed_base is not None and self.seed_base + len(self.routes) - 1 > MAX_SEED:
            raise ValueError(f"seed_base + the number of routes exceeds {MAX_SEED}")
        return self

    def seed(self, index: int) -> int | None:
        own = self.routes[index].seed
        if own is not None or self.seed_base is None:
            return own
        return self.seed_base + index


@dataclass
class _Planned:
    index: int
    run: NewRun
    algorithm: str
    planning_ms: float
    queries: int
    wall_ms: float


def _plan(
    conn: psycopg.Connection,
    db: PlannerDb,
    req: RouteRequest,
    ends: Ends,
    seed: int | None,
    index: int,
    deadline: float | None,
) -> _Planned:
    """One route between resolved ends, planned as `plan_and_store` plans it (same reads,
    same parameters); DeadlineExceeded past `deadline` (a `time.monotonic()` instant)."""
    t0 = time.perf_counter()
    db.query_ms, db.queries = 0.0, 0
    with translate_errors():
        plan, params, seed = plan_request(
            conn, db, req, (ends.start, ends.dest, ends.a, ends.b), seed, ends.snaps, deadline
        )
    run = NewRun(
        terrain_id=db.frame.id,
        srid=db.frame.srid,
        category="IIA" if req.algorithm == "iia" else "BOT",
        source=req.algorithm,
        route_config_id=ends.config_id,
        params=params,
        seed=seed,
        plan=plan,
    )
    wall = (time.perf_counter() - t0) * 1000.0
    return _Planned(index, run, req.algorithm, db.query_ms, db.queries, wall)


def _error_line(index: int, exc: DomainError) -> dict[str, Any]:
    return {"index": index, "status": exc.status, **exc.body()}


def _late(index: int, exc: DeadlineExceeded, deadline_s: float | None) -> dict[str, Any]:
    segments = exc.details.get("segments")
    late = DeadlineExceeded(
        f"planning stopped at the route deadline of {deadline_s:g} s"
        + (f" after {segments} segments" if segments is not None else "")
        + " (IIA_ROUTE_DEADLINE_S)",
        deadline_s=deadline_s,
    )
    return _error_line(index, late)


def _plan_group(
    conn: psycopg.Connection,
    db: CachedPlannerDb,
    batch: BatchRequest,
    indexes: range,
    memo: EndsMemo,
    deadline_s: float | None,
    second: psycopg.Connection | None = None,
) -> list[_Planned | dict[str, Any]]:
    """Plan the routes `indexes` of the batch: in lockstep (`service.batch_lockstep`, in two
    half-groups with a `second` connection) on a cached terrain, else one after the other. A
    lockstep group's routes share its wall time, so each gets the deadline of a single route
    times the group's size."""
    out: dict[int, _Planned | dict[str, Any]] = {}
    ready: dict[int, Ends] = {}
    memo.prefetch([batch.routes[i] for i in indexes])
    for i in indexes:
        try:
            ready[i] = memo(batch.routes[i])
        except DomainError as exc:
            out[i] = _error_line(i, exc)
    todo = sorted(ready)
    if db.cached and len(todo) > 1:
        t0 = time.perf_counter()
        driver = Lockstep(conn, db, second)
        span = None if deadline_s is None else deadline_s * len(todo)
        deadline = None if span is None else time.monotonic() + span

        def job(i: int) -> Callable[[WalkerDb, ProxyConn], _Planned]:
            return lambda walker, proxy: _plan(
                cast(psycopg.Connection, proxy), walker, batch.routes[i], ready[i],
                batch.seed(i), i, deadline,
            )  # fmt: skip

        try:
            results = driver.run([job(i) for i in todo])
        finally:
            if second is not None:
                second.rollback()  # end its read transaction: no snapshot held while storing
        share = (time.perf_counter() - t0) * 1000.0 / len(todo)
        for i, r in zip(todo, results, strict=True):
            if isinstance(r, _Planned):
                r.wall_ms = share  # the route's share of the group's time
            out[i] = _outcome(i, r, deadline_s)
    else:
        for i in todo:
            deadline = None if deadline_s is None else time.monotonic() + deadline_s
            try:
                out[i] = _plan(conn, db, batch.routes[i], ready[i], batch.seed(i), i, deadline)
            except Exception as exc:
                conn.rollback()  # a database error aborted the transaction: plans are in memory
                out[i] = _outcome(i, exc, deadline_s)
    return [out[i] for i in indexes]


def _outcome(
    index: int, result: _Planned | BaseException, deadline_s: float | None
) -> _Planned | dict[str, Any]:
    if isinstance(result, DeadlineExceeded):
        return _late(index, result, deadline_s)
    if isinstance(result, DomainError):
        return _error_line(index, result)
    if isinstance(result, BaseException):
        raise result
    return result


def plan_batch(
    conn: psycopg.Connection,
    terrain_name: str,
    batch: BatchRequest,
    deadline_s: float | None = None,
    second: psycopg.Connection | None = None,
) -> Iterator[dict[str, Any]]:
    """Plan every route of the batch and store them as runs; yields, in request order, each
    route as `plan_and_store` returns it (with its `index`) or its error body (with `index`
    and `status`). A route's error stores nothing of it and does not stop the others; a route
    that plans longer than its deadline (`deadline_s`, see `_plan_group`) is a
    `deadline_exceeded` error (503). `second`: a connection to the same database for the
    second half-group's reads (`service.batch_lockstep`); it only reads."""
    for chunk in plan_chunks(conn, terrain_name, batch, deadline_s, second):
        yield from chunk


def plan_chunks(
    conn: psycopg.Connection,
    terrain_name: str,
    batch: BatchRequest,
    deadline_s: float | None = None,
    second: psycopg.Connection | None = None,
) -> Iterator[list[dict[str, Any]]]:
    """`plan_batch`'s answers a chunk (CHUNK routes, committed together) at a time."""
    with translate_errors():
        tid = terrain_id(conn, terrain_name)
        db = CachedPlannerDb(conn, tid)
        conn.commit()
    memo = EndsMemo(conn, db)
    for first in range(0, len(batch.routes), CHUNK):
        indexes = range(first, min(first + CHUNK, len(batch.routes)))
        results = _plan_group(conn, db, batch, indexes, memo, deadline_s, second)
        planned = [r for r in results if isinstance(r, _Planned)]
        with translate_errors():
            stored = iter(store_runs(conn, [p.run for p in planned]))
            conn.commit()
        chunk = []
        for r in results:
            if isinstance(r, dict):
                chunk.append(r)
                continue
            out = next(stored)
            out["algorithm"] = r.algorithm
            out["timings"] = {
                "total_ms": round(r.wall_ms, 3),
                "planning_ms": round(r.planning_ms, 3),
                "planning_queries": r.queries,
            }
            chunk.append({"index": r.index, **out})
        yield chunk


def ndjson_line(out: dict[str, Any]) -> bytes:
    """A batch answer's line: compact JSON and a newline (orjson, a tenth of `json.dumps`'s
    time; numpy numbers as numbers, anything else unknown as its text, NaN as null)."""
    options = orjson.OPT_SERIALIZE_NUMPY | orjson.OPT_APPEND_NEWLINE
    return orjson.dumps(out, default=str, option=options)


def check_size(batch: BatchRequest, limit: int) -> None:
    """422 when the batch holds more routes than the configured limit."""
    if len(batch.routes) > limit:
        raise InvalidInput(
            f"a batch holds at most {limit} routes (IIA_BATCH_MAX_ROUTES), not {len(batch.routes)}",
            field="routes",
        )
