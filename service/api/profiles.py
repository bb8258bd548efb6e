"""GET/PUT/DELETE /profiles: named, stored sets of IIA* parameters (service/profiles.py)."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Path, Query, Response, status

from service.api.deps import Conn, WriteAccess
from service.profiles import (
    NAME_PATTERN,
    ProfileBody,
    delete_profile,
    get_param_profile,
    list_profiles,
    save_profile,
)

router = APIRouter(tags=["profiles"])

_NAME = Path(min_length=1, max_length=200, pattern=NAME_PATTERN, description="Profile name.")


@router.get("/profiles")
def get_profiles(
    conn: Conn,
    terrain: str | None = Query(
        None, min_length=1, max_length=200, description="Only those usable on this terrain."
    ),
) -> list[dict[str, Any]]:
    """Every parameter profile (name, terrain or null for global, params, description, fit);
    with `terrain`, the terrain's own and the global ones. 404: unknown terrain."""
    return list_profiles(conn, terrain)


@router.get("/profiles/{name}")
def get_one_profile(conn: Conn, name: str = _NAME) -> dict[str, Any]:
    """One parameter profile; 404 when there is none of that name."""
    return get_param_profile(conn, name)


@router.put("/profiles/{name}", dependencies=[WriteAccess])
def put_profile(conn: Conn, body: ProfileBody, name: str = _NAME) -> dict[str, Any]:
    """Create or replace a parameter profile. A route request names it with `"profile"`; params
    listed in the request override the profile's. 404: unknown terrain; 422: invalid params."""
    out = save_profile(conn, name, body)
    conn.commit()
    return out


@router.delete(
    "/profiles/{name}", status_code=status.HTTP_204_NO_CONTENT, dependencies=[WriteAccess]
)
def delete_one_profile(conn: Conn, name: str = _NAME) -> Response:
    """Delete a parameter profile; 404 when there is none. Runs planned with it keep its name
    and the resolved parameters."""
    delete_profile(conn, name)
    conn.commit()
    return Response(status_code=status.HTTP_204_NO_CONTENT)
