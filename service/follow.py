"""Route following: a planned route becomes the observations of its run (docs/locomotion.md).

A walker (`service.locomotion.walk`) moves along the run's polyline (`run.geom`, else the
points of `run.navpoints`) and records a sample every `dt_ms` (optionally with Gaussian
jitter of the interval, seeded); an optional sensor model (`service.sensor.sense`) turns
that into what a GPS receiver would record. The walker is, in order: the `locomotion` given,
the locomotion of the profile named by `profile`, that of the profile the run was planned
with, or the terrain's default (`service.locomotion.default_locomotion`: the human walker on
real-world terrains, the dissertation's Pogamut bot `ut2004` on maps in UT2004 units, the
constant-speed bot on other game frames). The sensor is the one given, else that profile's,
else none. `speed` (terrain units/s) overrides the walker's (mean) speed and `smooth_radius`
(terrain units) gives the constant bot corner arcs, as before. Re-following replaces the
run's observations in one transaction; the run records what it was followed with in
`params->'follow'`.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import psycopg
from psycopg.types.json import Jsonb
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from loaders.observations import Row, RunWriter
from service.db import atomic
from service.errors import InvalidInput, NotFound
from service.locomotion import (
    MAX_SAMPLES,
    LocomotionParams,
    terrain_locomotion,
    walk,
    walk_constant,
)
from service.measure.trace import Trace
from service.profiles import get_param_profile, profile_walk, usable_profile
from service.route_geometry import smooth_corners
from service.runs import no_run
from service.sensor import SensorParams, sense
from service.terrains import real_world

__all__ = [
    "MAX_SAMPLES",
    "FollowParams",
    "FollowStats",
    "follow_run",
    "sample_route",
    "smooth_corners",
    "trace_rows",
]


class FollowParams(BaseModel):
    """How to walk a planned route: the one declaration of the follow parameters, for the
    body of POST /runs/{id}/follow, `iia follow`'s options, `follow_run`'s keywords, the
    calibration's walker and what a followed run records."""

    model_config = ConfigDict(extra="forbid")

    speed: float | None = Field(
        default=None,
        gt=0,
        le=1e9,
        allow_inf_nan=False,
        description="Units/s: the walker's (mean) speed; default the walker's or the terrain's.",
    )
    dt_ms: int = Field(default=250, ge=1, le=60_000)
    jitter_ms: float = Field(default=0, ge=0, le=60_000, allow_inf_nan=False)
    smooth_radius: float = Field(
        default=0,
        ge=0,
        le=1e9,
        allow_inf_nan=False,
        description="Units: corner arc radius of the constant-speed bot.",
    )
    seed: int = Field(default=0, ge=0, le=2**63 - 1)
    locomotion: LocomotionParams | None = Field(
        default=None, description="The walker; default the profile's or the terrain's."
    )
    sensor: SensorParams | None = Field(
        default=None, description="A sensor model; default the profile's, else none."
    )
    profile: str | None = Field(
        default=None,
        min_length=1,
        max_length=200,
        description="Walk with this parameter profile's locomotion and sensor.",
    )


@dataclass
class FollowStats:
    """What a follow stored: the samples' number, length and duration, the (mean) speed
    walked, the parameters, the walker's model, whether a sensor recorded it and the
    profile whose walk it used."""

    run_id: int
    observations: int
    path_length: float
    duration_ms: int
    speed: float
    params: FollowParams
    model: str
    sensor: bool
    profile: str | None

    def as_dict(self) -> dict[str, Any]:
        out = asdict(self)
        del out["params"]
        p = self.params
        out.update(p.model_dump(include={"dt_ms", "jitter_ms", "smooth_radius", "seed"}))
        return out


@dataclass(frozen=True)
class _Run:
    terrain_id: int
    srid: int
    unit_m: float
    walk_speed: float
    profile: str | None
    points: np.ndarray


def _run(conn: psycopg.Connection, run_id: int) -> _Run:
    row = conn.execute(
        "SELECT r.terrain_id, t.walk_speed, t.srid, t.unit_m, r.params->>'profile',"
        " CASE WHEN r.geom IS NOT NULL THEN"
        "   (SELECT array_agg(ARRAY[ST_X(d.geom), ST_Y(d.geom), coalesce(ST_Z(d.geom), 0)]"
        "                     ORDER BY d.path) FROM ST_DumpPoints(r.geom) d) END,"
        " (SELECT array_agg(ARRAY[ST_X(n.geom), ST_Y(n.geom), ST_Z(n.geom)] ORDER BY u.i)"
        "    FROM unnest(r.navpoints) WITH ORDINALITY u(id, i) JOIN iia.navpoint n ON n.id = u.id)"
        " FROM iia.run r JOIN iia.terrain t ON t.id = r.terrain_id WHERE r.id = %s",
        (run_id,),
    ).fetchone()
    if row is None:
        raise no_run(run_id)
    pts = row[5] or row[6]
    if not pts or len(pts) < 2:
        raise InvalidInput(
            f"run {run_id} has no planned route (geom or navpoints) to follow", field="run_id"
        )
    return _Run(
        int(row[0]), int(row[2]), float(row[3]), float(row[1]), row[4], np.asarray(pts, float)
    )


Sample = tuple[int, float, float, float, float, float, float, float | None]


def sample_route(
    p: np.ndarray, speed: float, dt_ms: int, jitter_ms: float, seed: int
) -> list[Sample]:
    """Samples (t_ms, x, y, z, vx, vy, vz, yaw) of the bot's walk along `p` at `speed`."""
    return trace_rows(walk_constant(p, speed, dt_ms, jitter_ms, seed))


def trace_rows(tr: Trace) -> list[Sample]:
    """A trace as observation rows (t_ms, x, y, z, vx, vy, vz, yaw; yaw None without one)."""
    yaw = tr.yaw if tr.yaw is not None else [None] * len(tr)
    return [
        (
            int(t),
            float(a),
            float(b),
            float(c),
            float(d),
            float(e),
            float(f),
            g if g is None else float(g),
        )
        for t, (a, b, c), (d, e, f), g in zip(tr.t_ms, tr.xyz, tr.v, yaw, strict=True)
    ]


def resolve_walk(
    conn: psycopg.Connection,
    terrain_id: int,
    srid: int,
    unit_m: float,
    req: FollowParams,
    run_profile: str | None = None,
) -> tuple[LocomotionParams, SensorParams | None, str | None]:
    """The walker, the sensor, and the profile they came from (None: inline or default)."""
    profile: dict[str, Any] | None = None
    if req.profile is not None:
        profile = usable_profile(conn, req.profile, terrain_id)
    elif req.locomotion is None and run_profile is not None:
        try:
            profile = get_param_profile(conn, run_profile)
        except NotFound:  # deleted since the run was planned: the terrain's walker
            profile = None
    p_loco, p_sensor = profile_walk(profile) if profile is not None else (None, None)
    loco = terrain_locomotion(req.locomotion or p_loco, real_world(srid), unit_m)
    sensor = req.sensor or p_sensor
    used = None
    if profile is not None and (req.profile is not None or p_loco or p_sensor):
        used = str(profile["name"])
    if req.smooth_radius > 0 and loco.model != "constant":
        raise InvalidInput(
            f"smooth_radius applies to the constant-speed bot, and this walk's walker is"
            f" {loco.model!r} (which takes corners by its own rule); to smooth corners, name"
            ' the bot: locomotion {"model": "constant"}',
            field="smooth_radius",
        )
    return loco, sensor, used


def walk_route(
    pts: np.ndarray,
    loco: LocomotionParams,
    sensor: SensorParams | None,
    req: FollowParams,
    unit_m: float,
    walk_speed: float,
) -> tuple[Trace, float, float]:
    """The followed (and sensed) trace, the length walked and the (mean) speed (units/s):
    `req.speed`, else the walker's, else the terrain's `walk_speed`."""
    if req.speed is not None:
        speed, loco = float(req.speed), loco.model_copy(update={"speed_m_s": None})
    else:
        speed = loco.speed_m_s / unit_m if loco.speed_m_s is not None else walk_speed
    if loco.model == "constant":
        path = smooth_corners(pts, req.smooth_radius or loco.smooth_radius_m / unit_m)
        tr = walk_constant(path, speed, req.dt_ms, req.jitter_ms, req.seed, loco.yaw_rate_deg_s)
    else:
        tr = walk(
            pts,
            loco,
            unit_m=unit_m,
            dt_ms=req.dt_ms,
            jitter_ms=req.jitter_ms,
            seed=req.seed,
            walk_speed=speed,
        )
        path = tr.xyz
    length = float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())
    if sensor is not None:
        tr = sense(tr, sensor, unit_m=unit_m, seed=req.seed)
    return tr, length, speed


def follow_run(
    conn: psycopg.Connection, run_id: int, params: FollowParams | None = None, **options: Any
) -> FollowStats:
    """Follow run `run_id`'s planned route and store the samples as its observations
    (replacing earlier ones): with `params`, else with FollowParams of the keyword `options`
    (InvalidInput naming a bad one)."""
    req = params if params is not None else _params(options)
    run = _run(conn, run_id)
    loco, sense_with, used = resolve_walk(
        conn, run.terrain_id, run.srid, run.unit_m, req, run.profile
    )
    tr, length, v = walk_route(run.points, loco, sense_with, req, run.unit_m, run.walk_speed)
    samples = trace_rows(tr)
    with atomic(conn):  # the old observations are replaced all or nothing
        conn.execute("SELECT 1 FROM iia.run WHERE id = %s FOR UPDATE", (run_id,))
        conn.execute("DELETE FROM iia.observation WHERE run_id = %s", (run_id,))
        rows = (Row(k + 1, None, None, rec) for k, rec in enumerate(samples))
        first = next(rows)
        n, _ = RunWriter(conn, run.terrain_id, run.srid, f"run {run_id}").write(
            rows, first, run_id, lambda n: None
        )
        stats = FollowStats(
            run_id,
            n,
            length,
            samples[-1][0] - samples[0][0],
            v,
            req,
            loco.model,
            sense_with is not None,
            used,
        )
        record = {
            "speed": v,
            **req.model_dump(include={"dt_ms", "jitter_ms", "smooth_radius", "seed"}),
            "locomotion": loco.model_dump(),
            "sensor": sense_with.model_dump() if sense_with is not None else None,
            "profile": used,
        }
        conn.execute(
            "UPDATE iia.run SET params = params || jsonb_build_object('follow', %s::jsonb)"
            " WHERE id = %s",
            (Jsonb(record), run_id),
        )
    return stats


def _params(options: dict[str, Any]) -> FollowParams:
    try:
        return FollowParams.model_validate(options)
    except ValidationError as exc:
        e = exc.errors()[0]
        where = ".".join(str(p) for p in e["loc"]) or "params"
        raise InvalidInput(f"{where}: {e['msg']}", field=where) from exc
