"""Measurement profiles: the built-ins and the stored ones (table `iia.measurement_profile`).

`raw` (no preprocessing, the dissertation's thresholds: the stored `iia.run_metric_store`, the
default everywhere) and `gps` (for 1 s GPS walks: stops removed, RTS-smoothed, resampled
every 5 m, heading runs with a 10° jitter) are built in and cannot be saved over; users
save others (`iia measurement save`, `PUT /measurements/{name}`). Saving or deleting a
profile deletes the measurements it had stored (they were computed with its old steps).
"""

from __future__ import annotations

from typing import Any

import psycopg
from psycopg.types.json import Jsonb
from pydantic import ValidationError

from service.errors import Conflict, InvalidInput, NotFound
from service.measure.spec import (
    MeasurementSpec,
    MetricThresholds,
    ResampleSpec,
    SmoothSpec,
    StopsSpec,
)

RAW = "raw"
BUILTIN: dict[str, MeasurementSpec] = {
    RAW: MeasurementSpec(
        description="No preprocessing: the dissertation's metrics of the samples as recorded"
        " (the stored iia.run_metric_store)."
    ),
    "gps": MeasurementSpec(
        description="For 1 s GPS walks: stops of 15 s within 8 m removed, positions"
        " RTS-smoothed (4 m position noise, 0.05 m/s² acceleration noise), resampled every"
        " 5 m along the path; heading runs with a 10° jitter.",
        stops=StopsSpec(dist_threshold_m=8.0, time_threshold_s=15.0),
        smooth=SmoothSpec(method="rts", position_noise_m=4.0, accel_noise_mps2=0.05),
        resample=ResampleSpec(by="distance", step=5.0),
        metrics=MetricThresholds(hrl_jitter_deg=10.0),
    ),
}


def check_name(name: str) -> str:
    if not 1 <= len(name) <= 200 or "/" in name or "\x00" in name:
        raise InvalidInput(
            "a measurement profile name is 1-200 characters without '/'", field="measurement"
        )
    return name


def _parse(name: str, spec: Any) -> MeasurementSpec:
    try:
        return MeasurementSpec.model_validate(spec)
    except ValidationError as exc:
        e = exc.errors()[0]
        where = ".".join(str(p) for p in e["loc"]) or "spec"
        raise InvalidInput(
            f"measurement profile {name!r} holds an invalid spec: {where}: {e['msg']}",
            field="measurement",
        ) from exc


def get_measurement(conn: psycopg.Connection, name: str) -> MeasurementSpec:
    """The steps of profile `name` (a built-in or a stored one); NotFound otherwise."""
    if name in BUILTIN:
        return BUILTIN[name]
    check_name(name)
    row = conn.execute(
        "SELECT spec FROM iia.measurement_profile WHERE name = %s", (name,)
    ).fetchone()
    if row is None:
        raise NotFound(
            f"no measurement profile named {name!r} (built in: {', '.join(BUILTIN)})",
            field="measurement",
        )
    return _parse(name, row[0])


def _out(name: str, spec: MeasurementSpec, builtin: bool) -> dict[str, Any]:
    return {"name": name, "builtin": builtin, "digest": spec.digest(), "spec": spec.model_dump()}


def show_measurement(conn: psycopg.Connection, name: str) -> dict[str, Any]:
    """A profile as the API and the CLI show it: name, builtin, digest, spec."""
    return _out(name, get_measurement(conn, name), name in BUILTIN)


def list_measurements(conn: psycopg.Connection) -> list[dict[str, Any]]:
    """The built-ins, then the stored profiles by name."""
    rows = conn.execute("SELECT name, spec FROM iia.measurement_profile ORDER BY name").fetchall()
    return [_out(n, s, True) for n, s in BUILTIN.items()] + [
        _out(str(n), _parse(str(n), s), False) for n, s in rows
    ]


def save_measurement(conn: psycopg.Connection, name: str, spec: MeasurementSpec) -> dict[str, Any]:
    """Create or replace stored profile `name` (the caller commits); its old measurements
    are deleted. A built-in name is a Conflict."""
    check_name(name)
    if name in BUILTIN:
        raise Conflict(f"{name!r} is a built-in measurement profile", field="measurement")
    conn.execute(
        "INSERT INTO iia.measurement_profile (name, spec) VALUES (%s, %s)"
        " ON CONFLICT (name) DO UPDATE SET spec = EXCLUDED.spec, updated_at = now()",
        (name, Jsonb(spec.model_dump())),
    )
    conn.execute("DELETE FROM iia.measured_run WHERE measurement = %s", (name,))
    return _out(name, spec, False)


def delete_measurement(conn: psycopg.Connection, name: str) -> None:
    """Delete stored profile `name` and its measurements (the caller commits)."""
    if name in BUILTIN:
        raise Conflict(f"{name!r} is a built-in measurement profile", field="measurement")
    row = conn.execute(
        "DELETE FROM iia.measurement_profile WHERE name = %s RETURNING name", (name,)
    ).fetchone()
    if row is None:
        raise NotFound(f"no measurement profile named {name!r}", field="measurement")
    conn.execute("DELETE FROM iia.measured_run WHERE measurement = %s", (name,))
