"""Parameter profiles: named, stored sets of IIA* parameters (table `iia.param_profile`),
with how their routes are walked (locomotion) and recorded (sensor).

A profile is global or belongs to one terrain. A route request names one (`"profile":
"altona-h1"`) instead of listing parameters; parameters listed alongside override the
profile's, field by field (`merge_params`). Following a run planned with a profile (or a
follow naming one) walks with the profile's locomotion and sensor (`profile_walk`). The
stored values are validated when a profile is used, so a profile edited by hand into
nonsense answers 422, never a plan.
"""

from __future__ import annotations

from typing import Any

import psycopg
from psycopg.rows import dict_row
from psycopg.types.json import Jsonb
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from service.errors import InvalidInput, NotFound
from service.jsonsafe import JsonProblem, bounded
from service.locomotion import LocomotionParams
from service.planner.params import IIAParams
from service.sensor import SensorParams
from service.terrains import terrain_id

NAME_PATTERN = r"^[^/]{1,200}$"
#: Bounds of a profile's free-form `fit` (docs/reliability.md): nesting and size as JSON.
FIT_MAX_DEPTH = 16
FIT_MAX_BYTES = 256 * 1024


class ProfileBody(BaseModel):
    """What PUT /profiles/{name} and `iia profile save` store."""

    model_config = ConfigDict(extra="forbid")

    params: IIAParams = Field(description="IIA* parameters (terrain units); unset = its default.")
    terrain: str | None = Field(
        default=None,
        min_length=1,
        max_length=200,
        description="The terrain the profile belongs to (usable only there); none: global.",
    )
    description: str | None = Field(default=None, max_length=2000)
    fit: dict[str, Any] | None = Field(
        default=None,
        description=f"Fit statistics (written by `iia calibrate` and `iia fit locomotion`);"
        f" free-form JSON of at most {FIT_MAX_DEPTH} levels and {FIT_MAX_BYTES} bytes.",
    )
    locomotion: LocomotionParams | None = Field(
        default=None,
        description="How its routes are walked (physical units); none: the terrain's walker.",
    )
    sensor: SensorParams | None = Field(
        default=None, description="How its walks are recorded; none: no sensor model."
    )

    @field_validator("fit")
    @classmethod
    def _bounded_fit(cls, value: dict[str, Any] | None) -> dict[str, Any] | None:
        if value is None:
            return None
        try:
            return bounded(value, max_depth=FIT_MAX_DEPTH, max_bytes=FIT_MAX_BYTES)  # type: ignore[no-any-return]
        except JsonProblem as exc:
            raise ValueError(str(exc)) from None


_SELECT = """
SELECT p.name, t.name AS terrain, p.params, p.description, p.fit, p.locomotion, p.sensor,
       p.created_at, p.updated_at
FROM iia.param_profile p LEFT JOIN iia.terrain t ON t.id = p.terrain_id
"""


def _out(row: dict[str, Any]) -> dict[str, Any]:
    """A stored profile as served. A stored `params` or `fit` that could not be served (one
    written before the bounds, or by hand) is replaced by null and `unreadable` says why, so
    one bad profile never breaks the listing of the others."""
    row = dict(row)
    for k in ("created_at", "updated_at"):
        row[k] = row[k].isoformat()
    for k in ("params", "fit"):
        if row[k] is None:
            continue
        try:
            bounded(row[k], max_depth=FIT_MAX_DEPTH, max_bytes=FIT_MAX_BYTES, root=k)
        except JsonProblem as exc:
            row[k] = None
            row.setdefault("unreadable", {})[k] = f"{exc}; save the profile again"
    return row


def check_name(name: str) -> str:
    if not 1 <= len(name) <= 200 or "/" in name or "\x00" in name:
        raise InvalidInput("a profile name is 1-200 characters without '/'", field="name")
    return name


def save_profile(conn: psycopg.Connection, name: str, body: ProfileBody) -> dict[str, Any]:
    """Create or replace profile `name` (the caller commits); the stored profile."""
    check_name(name)
    tid = terrain_id(conn, body.terrain) if body.terrain is not None else None
    conn.execute(
        "INSERT INTO iia.param_profile (name, terrain_id, params, description, fit, locomotion,"
        " sensor) VALUES (%(name)s, %(tid)s, %(params)s, %(desc)s, %(fit)s, %(loco)s, %(sensor)s)"
        " ON CONFLICT (name) DO UPDATE SET terrain_id = EXCLUDED.terrain_id,"
        " params = EXCLUDED.params, description = EXCLUDED.description, fit = EXCLUDED.fit,"
        " locomotion = EXCLUDED.locomotion, sensor = EXCLUDED.sensor, updated_at = now()",
        {
            "name": name,
            "tid": tid,
            "params": Jsonb(body.params.model_dump(exclude_unset=True)),
            "desc": body.description,
            "fit": Jsonb(body.fit) if body.fit is not None else None,
            "loco": _jsonb(body.locomotion),
            "sensor": _jsonb(body.sensor),
        },
    )
    return get_param_profile(conn, name)


def _jsonb(model: BaseModel | None) -> Jsonb | None:
    return Jsonb(model.model_dump(exclude_unset=True)) if model is not None else None


def save_walk(
    conn: psycopg.Connection,
    name: str,
    terrain: str | None,
    locomotion: LocomotionParams,
    sensor: SensorParams | None,
    fit: dict[str, Any],
) -> dict[str, Any]:
    """Store a walk (locomotion, sensor, fit statistics under fit->'locomotion') in profile
    `name`, creating it (default IIA* parameters) if missing and keeping its IIA* parameters,
    description and other fit statistics otherwise (the caller commits)."""
    check_name(name)
    tid = terrain_id(conn, terrain) if terrain is not None else None
    conn.execute(
        "INSERT INTO iia.param_profile (name, terrain_id, params, fit, locomotion, sensor)"
        " VALUES (%(name)s, %(tid)s, '{}', jsonb_build_object('locomotion', %(fit)s::jsonb),"
        " %(loco)s, %(sensor)s)"
        " ON CONFLICT (name) DO UPDATE SET locomotion = EXCLUDED.locomotion,"
        " sensor = EXCLUDED.sensor, updated_at = now(),"
        " fit = coalesce(iia.param_profile.fit, '{}') || EXCLUDED.fit",
        {
            "name": name,
            "tid": tid,
            "fit": Jsonb(fit),
            "loco": Jsonb(locomotion.model_dump()),  # every field: immune to new defaults
            "sensor": None if sensor is None else Jsonb(sensor.model_dump()),
        },
    )
    return get_param_profile(conn, name)


def get_param_profile(conn: psycopg.Connection, name: str) -> dict[str, Any]:
    """One stored profile: name, terrain (None: global), params, description, fit,
    locomotion, sensor, times."""
    with conn.cursor(row_factory=dict_row) as cur:
        row = cur.execute(_SELECT + " WHERE p.name = %s", (name,)).fetchone()
    if row is None:
        raise NotFound(f"no parameter profile named {name!r}", field="profile")
    return _out(row)


def list_profiles(conn: psycopg.Connection, terrain: str | None = None) -> list[dict[str, Any]]:
    """Every profile by name, or those usable on `terrain` (its own and the global ones)."""
    tid = terrain_id(conn, terrain) if terrain is not None else None
    with conn.cursor(row_factory=dict_row) as cur:
        rows = cur.execute(
            _SELECT + " WHERE %(tid)s::int IS NULL OR p.terrain_id IS NULL"
            " OR p.terrain_id = %(tid)s ORDER BY p.name",
            {"tid": tid},
        ).fetchall()
    return [_out(r) for r in rows]


def delete_profile(conn: psycopg.Connection, name: str) -> None:
    """Delete profile `name` (the caller commits); NotFound when there is none."""
    row = conn.execute(
        "DELETE FROM iia.param_profile WHERE name = %s RETURNING id", (name,)
    ).fetchone()
    if row is None:
        raise NotFound(f"no parameter profile named {name!r}", field="profile")


def _validation_message(exc: ValidationError) -> str:
    e = exc.errors()[0]
    where = ".".join(str(p) for p in e["loc"]) or "params"
    return f"{where}: {e['msg']}"


def merge_params(profile: dict[str, Any], explicit: IIAParams) -> IIAParams:
    """The profile's parameters with the fields set explicitly in `explicit` on top."""
    stored = profile["params"]
    try:
        base = IIAParams.model_validate(stored)
    except ValidationError as exc:
        raise InvalidInput(
            f"parameter profile {profile['name']!r} holds invalid parameters:"
            f" {_validation_message(exc)}",
            field="profile",
        ) from exc
    merged = {
        **base.model_dump(exclude_unset=True),
        **explicit.model_dump(include=explicit.model_fields_set),
    }
    try:
        return IIAParams.model_validate(merged)
    except ValidationError as exc:
        raise InvalidInput(
            f"the parameters with profile {profile['name']!r}: {_validation_message(exc)}",
            field="params",
        ) from exc


def usable_profile(conn: psycopg.Connection, name: str, tid: int) -> dict[str, Any]:
    """Profile `name` if terrain `tid` may use it (404 unknown, 422 of another terrain)."""
    profile = get_param_profile(conn, name)
    if profile["terrain"] is not None and terrain_id(conn, profile["terrain"]) != tid:
        raise InvalidInput(
            f"parameter profile {name!r} belongs to terrain {profile['terrain']!r}",
            field="profile",
        )
    return profile


def profile_params(conn: psycopg.Connection, name: str, tid: int, explicit: IIAParams) -> IIAParams:
    """The parameters of a request naming profile `name` on terrain `tid` (404 unknown,
    422 invalid or of another terrain)."""
    return merge_params(usable_profile(conn, name, tid), explicit)


def profile_walk(profile: dict[str, Any]) -> tuple[LocomotionParams | None, SensorParams | None]:
    """A profile's stored locomotion and sensor, validated (422 when edited into nonsense)."""
    out: list[Any] = []
    for key, model in (("locomotion", LocomotionParams), ("sensor", SensorParams)):
        stored = profile.get(key)
        try:
            out.append(None if stored is None else model.model_validate(stored))
        except ValidationError as exc:
            raise InvalidInput(
                f"parameter profile {profile['name']!r} holds an invalid {key}:"
                f" {_validation_message(exc)}",
                field="profile",
            ) from exc
    return out[0], out[1]
