"""Plan a route and store it as a run: the one service function behind POST /routes and `iia route`."""

from __future__ import annotations

import secrets
import time
from typing import Any, Literal

import psycopg
from psycopg.pq import TransactionStatus
from pydantic import BaseModel, ConfigDict, Field, ValidationInfo, field_validator, model_validator

from service.errors import InvalidInput, NotConnected, NotFound
from service.planner.iia import plan_astar, plan_iia
from service.planner.params import IIAParams, resolve
from service.planner.queries import PlannerDb
from service.profiles import profile_params
from service.runs import get_run, store_run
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
    def _ends(self) -> RouteRequest:
        by_config = self.config is not None and self.start is None and self.destination is None
        by_ends = self.config is None and self.start is not None and self.destination is not None
        if not (by_config or by_ends):
            raise ValueError("give start and destination, or config (a route configuration)")
        if self.profile is not None and self.algorithm != "iia":
            raise ValueError("a parameter profile applies to algorithm iia only")
        return self


def _endpoint(
    conn: psycopg.Connection, tid: int, end: Endpoint, field: str
) -> tuple[int, dict[str, Any] | None]:
    if end.navpoint is not None:
        row = conn.execute(
            "SELECT id FROM iia.navpoint WHERE terrain_id = %s AND ext_id = %s", (tid, end.navpoint)
        ).fetchone()
        if row is None:
            raise NotFound(f"no navpoint {end.navpoint!r} on this terrain", field=field)
        return int(row[0]), None
    row = conn.execute(
        "SELECT * FROM iia.nearest_navpoint(%s, %s, %s)", (tid, end.x, end.y)
    ).fetchone()
    if row is None:
        raise NotFound("the terrain has no navpoints", field=field)
    return int(row[0]), {"x": end.x, "y": end.y, "navpoint": row[1], "distance": float(row[2])}


def _ends(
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
    start, snap_s = _endpoint(conn, tid, req.start, "start")
    dest, snap_d = _endpoint(conn, tid, req.destination, "destination")
    if start == dest:
        raise InvalidInput("start and destination are the same navpoint", field="destination")
    row = conn.execute(
        "SELECT id FROM iia.route_config WHERE terrain_id = %s AND start_id = %s AND dest_id = %s"
        " ORDER BY id LIMIT 1",
        (tid, start, dest),
    ).fetchone()
    snaps = {k: v for k, v in (("start", snap_s), ("destination", snap_d)) if v is not None}
    return start, dest, (int(row[0]) if row else None), snaps


def plan_and_store(
    conn: psycopg.Connection, terrain_name: str, req: RouteRequest
) -> dict[str, Any]:
    """Plan the requested route, store it as a run (one transaction) and return it as stored,
    with the snap distances and timings (ms: total, planning queries)."""
    t0 = time.perf_counter()
    was_idle = conn.info.transaction_status == TransactionStatus.IDLE
    tid = terrain_id(conn, terrain_name)
    db = PlannerDb(conn, tid)
    start, dest, config_id, snaps = _ends(conn, tid, req)
    a, b = db.position(start), db.position(dest)
    if not db.connected(start, dest):
        raise NotConnected(
            "start and destination are not connected: they lie in different components of the"
            " terrain's navigation graph",
            field="destination",
        )
    if was_idle:
        conn.commit()  # read-only so far (and the component cache): release its lock
    params: dict[str, Any] = {"algorithm": req.algorithm}
    seed: int | None = None
    with conn.transaction():
        if req.algorithm == "iia":
            chosen = req.params
            if req.profile is not None:
                chosen = profile_params(conn, req.profile, tid, req.params)
                params["profile"] = req.profile
            resolved = resolve(chosen, db.frame.unit_m, real_world=db.frame.real_world)
            seed = req.seed if req.seed is not None else secrets.randbelow(2**31)
            plan = plan_iia(db, start, dest, a, b, resolved, seed)
            params.update(resolved.as_dict())
        else:
            plan = plan_astar(db, start, dest, a, b)
        if snaps:
            params["snap"] = snaps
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
    out = get_run(conn, run_id)
    out["algorithm"] = req.algorithm
    out["timings"] = {
        "total_ms": round((time.perf_counter() - t0) * 1000.0, 3),
        "planning_ms": round(planning_ms, 3),
        "planning_queries": db.queries,
    }
    return out
