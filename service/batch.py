"""Batch route planning: many route requests on one terrain, planned on one connection and
stored as runs in chunks (one transaction and two pipelined inserts a chunk).

What a batch saves over single requests (docs/batch.md): the HTTP request and pool checkout
of each route, the terrain's frame, one COMMIT (and its metric flush) a route, and the run
inserts' round trips. Every route is planned exactly as `service.routing.plan_and_store`
plans it, so a route of a batch equals the single route for the same request and seed.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import psycopg
from pydantic import BaseModel, ConfigDict, Field, model_validator

from service.batch_db import CachedPlannerDb
from service.db import translate_errors
from service.errors import DeadlineExceeded, DomainError, InvalidInput, NotConnected
from service.planner.queries import PlannerDb
from service.routing import MAX_SEED, RouteRequest, _ends, plan_request
from service.runs import NewRun, get_run, store_runs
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
    seed: int | None,
    index: int,
    deadline_s: float | None,
) -> _Planned:
    """One route, planned as `plan_and_store` plans it (same reads, same parameters), within
    its own deadline of `deadline_s` seconds (as a single request's)."""
    t0 = time.perf_counter()
    deadline = None if deadline_s is None else time.monotonic() + deadline_s
    db.query_ms, db.queries = 0.0, 0
    tid = db.frame.id
    start, dest, config_id, snaps = _ends(conn, tid, req)
    a, b = db.position(start), db.position(dest)
    if not db.connected(start, dest):
        raise NotConnected(
            "start and destination are not connected: they lie in different components of the"
            " terrain's navigation graph",
            field="destination",
        )
    plan, params, seed = plan_request(conn, db, req, (start, dest, a, b), seed, snaps, deadline)
    run = NewRun(
        terrain_id=tid,
        srid=db.frame.srid,
        category="IIA" if req.algorithm == "iia" else "BOT",
        source=req.algorithm,
        route_config_id=config_id,
        params=params,
        seed=seed,
        plan=plan,
    )
    wall = (time.perf_counter() - t0) * 1000.0
    return _Planned(index, run, req.algorithm, db.query_ms, db.queries, wall)


def _error_line(index: int, exc: DomainError) -> dict[str, Any]:
    return {"index": index, "status": exc.status, **exc.body()}


def plan_batch(
    conn: psycopg.Connection,
    terrain_name: str,
    batch: BatchRequest,
    deadline_s: float | None = None,
) -> Iterator[dict[str, Any]]:
    """Plan every route of the batch and store them as runs; yields, in request order, each
    route as `plan_and_store` returns it (with its `index`) or its error body (with `index`
    and `status`). A route's error stores nothing of it and does not stop the others; a route
    that plans longer than `deadline_s` is a `deadline_exceeded` error (503)."""
    with translate_errors():
        tid = terrain_id(conn, terrain_name)
        db = CachedPlannerDb(conn, tid)
        conn.commit()
    for first in range(0, len(batch.routes), CHUNK):
        results: list[_Planned | dict[str, Any]] = []
        for i in range(first, min(first + CHUNK, len(batch.routes))):
            try:
                with translate_errors():
                    results.append(_plan(conn, db, batch.routes[i], batch.seed(i), i, deadline_s))
            except DeadlineExceeded as exc:
                conn.rollback()
                segments = exc.details.get("segments")
                late = DeadlineExceeded(
                    f"planning stopped at the route deadline of {deadline_s:g} s"
                    + (f" after {segments} segments" if segments is not None else "")
                    + " (IIA_ROUTE_DEADLINE_S)",
                    deadline_s=deadline_s,
                )
                results.append(_error_line(i, late))
            except DomainError as exc:
                conn.rollback()  # a database error aborted the transaction: plans are in memory
                results.append(_error_line(i, exc))
        planned = [r for r in results if isinstance(r, _Planned)]
        with translate_errors():
            ids = store_runs(conn, [p.run for p in planned])
            conn.commit()
            by_index = dict(zip((p.index for p in planned), ids, strict=True))
            for r in results:
                if isinstance(r, dict):
                    yield r
                    continue
                out = get_run(conn, by_index[r.index])
                out["algorithm"] = r.algorithm
                out["timings"] = {
                    "total_ms": round(r.wall_ms, 3),
                    "planning_ms": round(r.planning_ms, 3),
                    "planning_queries": r.queries,
                }
                yield {"index": r.index, **out}
            conn.rollback()  # end the read transaction of get_run


def check_size(batch: BatchRequest, limit: int) -> None:
    """422 when the batch holds more routes than the configured limit."""
    if len(batch.routes) > limit:
        raise InvalidInput(
            f"a batch holds at most {limit} routes (IIA_BATCH_MAX_ROUTES), not {len(batch.routes)}",
            field="routes",
        )
