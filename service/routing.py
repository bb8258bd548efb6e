"""Plan a route and store it as a run: the one service function behind POST /routes and `iia route`."""

from __future__ import annotations

import secrets
import time
from typing import Any, Literal

import psycopg
from psycopg import errors as pgerr
from psycopg.pq import TransactionStatus
from pydantic import BaseModel, ConfigDict, Field, ValidationInfo, field_validator, model_validator

from service import idempotency
from service.errors import DeadlineExceeded, InvalidInput, NotConnected, NotFound
from service.planner.iia import Plan, plan_astar, plan_iia
from service.planner.params import IIAParams, resolve
from service.planner.queries import XYZ, PlannerDb
from service.profiles import profile_params
from service.runs import get_run, store_run
from service.snap import SnapLimit, snap
from service.terrains import terrain_id

MAX_COORD = 1e10
MAX_SEED = 2**63 - 1


class Endpoint(BaseModel):
    """A route end: a navpoint by external id, or coordinates snapped to the nearest navpoint."""

    model_config = ConfigDict(extra="forbid")

    navpoint: str | None = Field(
        default=None, min_length=1, max_length=500, description="Its ext_id."
    )
    x: float | None = Field(default=None, ge=-MAX_COORD, le=MAX_COORD, allow_inf_nan=False)
    y: float | None = Field(default=None, ge=-MAX_COORD, le=MAX_COORD, allow_inf_nan=False)

    @model_validator(mode="after")
    def _one_form(self) -> Endpoint:
        has_xy = self.x is not None and self.y is not None
        if (self.navpoint is not None) == has_xy or (self.x is None) != (self.y is None):
            raise ValueError("give either navpoint (an ext_id) or both x and y")
        return self


class RouteRequest(BaseModel):
    """A route request: the ends (navpoints, coordinates, or a route configuration), the
    algorithm, the IIA* parameters and the seed."""

    model_config = ConfigDict(extra="forbid")

    algorithm: Literal["iia", "astar"] = "iia"
    start: Endpoint | None = None
    destination: Endpoint | None = None
    config: str | None = Field(
        default=None,
        min_length=1,
        max_length=200,
        description="A route configuration's name (instead of the ends).",
    )
    profile: str | None = Field(
        default=None,
        min_length=1,
        max_length=200,
        description="A stored parameter profile (GET /profiles); params listed alongside"
        " override the profile's, field by field.",
    )
    params: IIAParams = IIAParams()
    seed: int | None = Field(
        default=None,
        ge=0,
        le=MAX_SEED,
        description="IIA*'s random seed; drawn and returned when absent.",
    )
    max_snap_distance: float | None = Field(
        default=None,
        gt=0,
        le=MAX_COORD,
        allow_inf_nan=False,
        description="Largest distance (terrain units) at which coordinates snap to a navpoint;"
        " default 10 % of the diagonal of the terrain's extent, at least 100 m. Farther is a 422"
        " that says how far the nearest navpoint is.",
    )

    @field_validator("start", "destination", mode="before")
    @classmethod
    def _plain_ext_id(cls, value: Any) -> Any:
        return {"navpoint": value} if isinstance(value, str) else value

    @field_validator("destination")
    @classmethod
    def _distinct(cls, value: Endpoint | None, info: ValidationInfo) -> Endpoint | None:
        start = info.data.get("start")
        if value is not None and start is not None and value == start:
            raise ValueError("the destination equals the start")
        return value

    @model_validator(mode="after")
    def _ends_given(self) -> RouteRequest:
        by_config = self.config is not None and self.start is None and self.destination is None
        by_ends = self.config is None and self.start is not None and self.destination is not None
        if not (by_config or by_ends):
            raise ValueError("give start and destination, or config (a route configuration)")
        if self.profile is not None and self.algorithm != "iia":
            raise ValueError("a parameter profile applies to algorithm iia only")
        return self


def _endpoint(
    conn: psycopg.Connection, tid: int, end: Endpoint, field: str, limit: SnapLimit
) -> tuple[int, dict[str, Any] | None]:
    if end.navpoint is not None:
        row = conn.execute(
            "SELECT id FROM iia.navpoint WHERE terrain_id = %s AND ext_id = %s", (tid, end.navpoint)
        ).fetchone()
        if row is None:
            raise NotFound(f"no navpoint {end.navpoint!r} on this terrain", field=field)
        return int(row[0]), None
    assert end.x is not None and end.y is not None
    found = snap(conn, limit, end.x, end.y, field=field)
    return found.navpoint_id, {
        "x": end.x,
        "y": end.y,
        "navpoint": found.ext_id,
        "distance": found.distance,
    }


def resolve_ends(
    conn: psycopg.Connection, tid: int, req: RouteRequest
) -> tuple[int, int, int | None, dict[str, Any]]:
    """start id, destination id, route configuration id, snaps of coordinate ends."""
    if req.config is not None:
        row = conn.execute(
            "SELECT id, start_id, dest_id FROM iia.route_config WHERE terrain_id = %s AND name = %s",
            (tid, req.config),
        ).fetchone()
        if row is None:
            raise NotFound(f"no route configuration {req.config!r} on this terrain", field="config")
        return int(row[1]), int(row[2]), int(row[0]), {}
    assert req.start is not None and req.destination is not None
    limit = SnapLimit(conn, tid, req.max_snap_distance)
    start, snap_s = _endpoint(conn, tid, req.start, "start", limit)
    dest, snap_d = _endpoint(conn, tid, req.destination, "destination", limit)
    if start == dest:
        raise InvalidInput("start and destination are the same navpoint", field="destination")
    row = conn.execute(
        "SELECT id FROM iia.route_config WHERE terrain_id = %s AND start_id = %s AND dest_id = %s"
        " ORDER BY id LIMIT 1",
        (tid, start, dest),
    ).fetchone()
    snaps = {k: v for k, v in (("start", snap_s), ("destination", snap_d)) if v is not None}
    return start, dest, (int(row[0]) if row else None), snaps


# The statement timeout of the run's transaction: the time left, or the session's if shorter.
_DEADLINE_TIMEOUT = """
SELECT set_config('statement_timeout',
                  (CASE WHEN s.ms = 0 THEN %(left)s ELSE least(s.ms, %(left)s) END)::int || 'ms',
                  true)
FROM (SELECT extract(epoch FROM current_setting('statement_timeout')::interval) * 1000 AS ms) s
"""


def plan_request(
    conn: psycopg.Connection,
    db: PlannerDb,
    req: RouteRequest,
    ends: tuple[int, int, XYZ, XYZ],
    seed: int | None,
    snaps: dict[str, Any],
    deadline: float | None,
) -> tuple[Plan, dict[str, Any], int | None]:
    """Plan the request between resolved ends (start, destination and their positions): the
    plan, the parameters to store with the run, and the seed (IIA*: `seed`, drawn if None;
    A*: None). The parameter profile is read on `conn`."""
    start, dest, a, b = ends
    params: dict[str, Any] = {"algorithm": req.algorithm}
    if req.algorithm != "iia":
        plan, seed = plan_astar(db, start, dest, a, b), None
    else:
        chosen = req.params
        if req.profile is not None:
            chosen = profile_params(conn, req.profile, db.frame.id, req.params)
            params["profile"] = req.profile
        resolved = resolve(chosen, db.frame.unit_m, real_world=db.frame.real_world)
        seed = seed if seed is not None else secrets.randbelow(2**31)
        plan = plan_iia(db, start, dest, a, b, resolved, seed, deadline=deadline)
        params.update(resolved.as_dict())
    if snaps:
        params["snap"] = snaps
    return plan, params, seed


def plan_and_store(
    conn: psycopg.Connection,
    terrain_name: str,
    req: RouteRequest,
    read: psycopg.Connection | None = None,
    *,
    deadline_s: float | None = None,
    idempotency_key: str | None = None,
) -> dict[str, Any]:
    """Plan the requested route, store it as a run (one transaction) and return it as stored,
    with the snap distances and timings (ms: total, planning queries). The terrain reads of
    planning go to `read` (a read replica's connection) when given; profiles and the run to
    `conn`.

    `deadline_s`: planning stops with DeadlineExceeded (503) once that many seconds have
    passed (checked before every segment; the statements of the run's transaction get the
    time that is left as their timeout). `idempotency_key`: a request that repeats an earlier
    one with the same key answers the earlier run (`idempotent_replay`), see
    service/idempotency.py.
    """
    t0 = time.perf_counter()
    deadline = None if deadline_s is None else time.monotonic() + deadline_s
    sha = idempotency.request_sha(terrain_name, req) if idempotency_key else None
    if idempotency_key is not None and sha is not None:
        done = idempotency.stored_run(conn, idempotency_key, sha)
        if done is not None:
            return _replayed(conn, done, t0)
    try:
        return _plan_and_store(conn, read or conn, terrain_name, req, t0, deadline,
                               idempotency_key, sha)  # fmt: skip
    except DeadlineExceeded as exc:
        segments = exc.details.get("segments")
        after = f" after {segments} segments" if segments is not None else ""
        raise DeadlineExceeded(
            f"planning stopped at the route deadline of {deadline_s:g} s{after}"
            " (IIA_ROUTE_DEADLINE_S); small td, rl and inc and a large max_segments make many"
            " short segments: raise them or lower max_segments",
            deadline_s=deadline_s,
            **({"segments": segments} if segments is not None else {}),
            retry_after=5,
        ) from exc
    except pgerr.UniqueViolation:
        if idempotency_key is None or sha is None:
            raise
        conn.rollback()  # another request with this key stored its run first
        done = idempotency.stored_run(conn, idempotency_key, sha)
        if done is None:
            raise
        return _replayed(conn, done, t0)


def _replayed(conn: psycopg.Connection, run_id: int, t0: float) -> dict[str, Any]:
    out = get_run(conn, run_id)
    out["algorithm"] = out["source"]
    out["timings"] = {
        "total_ms": round((time.perf_counter() - t0) * 1000.0, 3),
        "planning_ms": 0.0,
        "planning_queries": 0,
    }
    return idempotency.replay(out)


def connected_ends(
    conn: psycopg.Connection, db: PlannerDb, req: RouteRequest
) -> tuple[int, int, int | None, dict[str, Any], XYZ, XYZ]:
    """`resolve_ends` and the ends' positions; NotConnected when no path can join them."""
    start, dest, config_id, snaps = resolve_ends(conn, db.frame.id, req)
    a, b = db.position(start), db.position(dest)
    if not db.connected(start, dest):
        raise NotConnected(
            "start and destination are not connected: they lie in different components of the"
            " terrain's navigation graph",
            field="destination",
        )
    return start, dest, config_id, snaps, a, b


def _plan_and_store(
    conn: psycopg.Connection,
    read: psycopg.Connection,
    terrain_name: str,
    req: RouteRequest,
    t0: float,
    deadline: float | None,
    key: str | None,
    sha: str | None,
) -> dict[str, Any]:
    was_idle = conn.info.transaction_status == TransactionStatus.IDLE
    tid = terrain_id(read, terrain_name)
    db = PlannerDb(read, tid, writer=conn)
    start, dest, config_id, snaps, a, b = connected_ends(read, db, req)
    if was_idle:
        conn.commit()  # read-only so far (and the component cache): release its lock
    try:
        with conn.transaction():
            if deadline is not None:
                left_ms = max(1, int((deadline - time.monotonic()) * 1000))
                conn.execute(_DEADLINE_TIMEOUT, {"left": left_ms})
            plan, params, seed = plan_request(
                conn, db, req, (start, dest, a, b), req.seed, snaps, deadline
            )
            planning_ms = db.query_ms
            run_id = store_run(
                conn,
                terrain_id=tid,
                srid=db.frame.srid,
                category="IIA" if req.algorithm == "iia" else "BOT",
                source=req.algorithm,
                route_config_id=config_id,
                params=params,
                seed=seed,
                plan=plan,
            )
            if key is not None and sha is not None:
                idempotency.remember(conn, key, sha, run_id)
    except pgerr.QueryCanceled as exc:
        if deadline is None or time.monotonic() < deadline:
            raise
        raise DeadlineExceeded("the planning deadline passed") from exc
    out = get_run(conn, run_id)
    out["algorithm"] = req.algorithm
    out["timings"] = {
        "total_ms": round((time.perf_counter() - t0) * 1000.0, 3),
        "planning_ms": round(planning_ms, 3),
        "planning_queries": db.queries,
    }
    return out
