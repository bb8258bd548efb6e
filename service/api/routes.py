"""POST /terrains/{name}/routes: plan an IIA* or A* route and store it as a run."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Path

from service.api.deps import Conn, ReadConn, WriteAccess
from service.routing import RouteRequest, plan_and_store

router = APIRouter(tags=["routes"])


@router.post("/terrains/{name}/routes", status_code=201, dependencies=[WriteAccess])
def post_route(
    conn: Conn,
    read: ReadConn,
    request: RouteRequest,
    name: str = Path(min_length=1, max_length=200, description="The terrain's unique name."),
) -> dict[str, Any]:
    """Plan a route (`iia`: IIA*, category IIA; `astar`: the shortest path, category BOT) between
    two navpoints (ext ids), coordinates (snapped to the nearest navpoint; the snap distance is
    reported) or a route configuration, and store it as a run.

    Answers the run id, the navpoint sequence, the path as GeoJSON (terrain coordinates, and
    WGS 84 when the terrain is georeferenced), length, straight-line distance, the segments
    (target, visible box, candidates, path, walked part, fallback) and timings in ms.
    404: unknown terrain or navpoint; 422: invalid parameters or `not_connected`; 503: the
    database is unavailable or too slow.
    """
    return plan_and_store(conn, name, request, read=read)
