"""POST /terrains/{name}/routes: plan an IIA* or A* route and store it as a run."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Depends, Header, Response

from service.api.deps import Conn, ReadConn, TerrainName, WriteAccess, get_settings
from service.idempotency import KEY_PATTERN
from service.routing import RouteRequest, plan_and_store
from service.settings import Settings

router = APIRouter(tags=["routes"])


@router.post("/terrains/{name}/routes", status_code=201, dependencies=[WriteAccess])
def post_route(
    conn: Conn,
    read: ReadConn,
    request: RouteRequest,
    response: Response,
    settings: Annotated[Settings, Depends(get_settings)],
    name: TerrainName,
    idempotency_key: str | None = Header(
        None,
        alias="Idempotency-Key",
        pattern=KEY_PATTERN,
        description="A client's key for this request (1-200 visible ASCII characters): a retry"
        " with the same key answers the run the first request stored (200).",
    ),
) -> dict[str, Any]:
    """Plan a route (`iia`: IIA*, category IIA; `astar`: the shortest path, category BOT) between
    two navpoints (ext ids), coordinates (snapped to the nearest navpoint; the snap distance is
    reported) or a route configuration, and store it as a run.

    Answers the run id, the navpoint sequence, the path as GeoJSON (terrain coordinates, and
    WGS 84 when the terrain is georeferenced), length, straight-line distance, the segments
    (target, visible box, candidates, path, walked part, fallback) and timings in ms.
    With an `Idempotency-Key` header, a retry of the same request answers the stored run
    (200, `idempotent_replay`: true, header `Idempotent-Replayed: true`).
    404: unknown terrain or navpoint; 422: invalid parameters, `not_connected`, or a key used
    for another request; 503: the database is unavailable or too slow, or planning passed
    the route deadline (`deadline_exceeded`, IIA_ROUTE_DEADLINE_S).
    """
    out = plan_and_store(
        conn,
        name,
        request,
        read=read,
        deadline_s=settings.route_deadline_s,
        idempotency_key=idempotency_key,
    )
    if out.get("idempotent_replay"):
        response.status_code = 200
        response.headers["Idempotent-Replayed"] = "true"
    return out
