"""GET/PUT/DELETE /measurements: measurement profiles (service/measure/profiles.py)."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Path, Response, status

from service.api.deps import Conn, WriteAccess
from service.measure.profiles import (
    delete_measurement,
    list_measurements,
    save_measurement,
    show_measurement,
)
from service.measure.spec import MeasurementSpec

router = APIRouter(tags=["measurements"])

_NAME = Path(min_length=1, max_length=200, pattern=r"^[^/]{1,200}$", description="Profile name.")


@router.get("/measurements")
def get_measurements(conn: Conn) -> list[dict[str, Any]]:
    """The built-in (raw, gps) and saved measurement profiles: name, builtin, digest, spec."""
    return list_measurements(conn)


@router.get("/measurements/{name}")
def get_measurement_profile(conn: Conn, name: str = _NAME) -> dict[str, Any]:
    """One measurement profile; 404 when there is none of that name."""
    return show_measurement(conn, name)


@router.put("/measurements/{name}", dependencies=[WriteAccess])
def put_measurement(conn: Conn, body: MeasurementSpec, name: str = _NAME) -> dict[str, Any]:
    """Create or replace a measurement profile (its stored measurements are deleted; they
    are computed again when asked for). 409: a built-in name; 422: an invalid spec."""
    out = save_measurement(conn, name, body)
    conn.commit()
    return out


@router.delete(
    "/measurements/{name}", status_code=status.HTTP_204_NO_CONTENT, dependencies=[WriteAccess]
)
def delete_measurement_profile(conn: Conn, name: str = _NAME) -> Response:
    """Delete a saved measurement profile and its measurements; 404 none, 409 a built-in."""
    delete_measurement(conn, name)
    conn.commit()
    return Response(status_code=status.HTTP_204_NO_CONTENT)
