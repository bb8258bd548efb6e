"""The route viewer: its page (`/viewer/`, static files with the vendored OpenLayers and
proj4), a terrain's frame and vector tiles, a run's track and IIA* segments."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, FastAPI, Path, Query, Response
from fastapi.responses import FileResponse, RedirectResponse
from fastapi.staticfiles import StaticFiles

from service.api.deps import ReadConn, RunId, TerrainName
from service.resources import viewer_dir
from service.terrains import terrain_id
from service.viewer.geometry import MAX_TRACK_POINTS, run_segments, run_track, terrain_view
from service.viewer.tiles import MAX_ZOOM, TileGrid, render_tile

STATIC_DIR = viewer_dir()
MVT_MEDIA_TYPE = "application/vnd.mapbox-vector-tile"

router = APIRouter(tags=["viewer"])


@router.get("/terrains/{name}/view")
def get_view(conn: ReadConn, name: TerrainName) -> dict[str, Any]:
    """What the viewer needs to draw a terrain: counts, extent, `srid` and `proj4` (when
    georeferenced), `unit_m`, the tile grid and URL template with the per-tile caps, the
    route configurations with their ends' coordinates, and the run categories."""
    return terrain_view(conn, name)


@router.get(
    "/terrains/{name}/tiles/{z}/{x}/{y}.mvt",
    response_class=Response,
    responses={200: {"content": {MVT_MEDIA_TYPE: {}}, "description": "A vector tile."}},
)
def get_tile(
    conn: ReadConn,
    name: TerrainName,
    z: int = Path(ge=0, le=MAX_ZOOM),
    x: int = Path(ge=0, le=2**MAX_ZOOM - 1),
    y: int = Path(ge=0, le=2**MAX_ZOOM - 1),
    grid: str = Query(
        max_length=200,
        description="x0,y0,size: the level-0 tile's south-west corner and side (terrain"
        " units), as GET /terrains/{name}/view gives it.",
    ),
) -> Response:
    """A Mapbox Vector Tile of the terrain's reachspecs, navpoints (when at most the cap lie
    in the tile) and obstacles, in the terrain's coordinates. Headers: X-Reachspecs,
    X-Navpoints (`omitted` when over the cap), X-Obstacles, X-Generalised (1: edges
    quantised to a coarse lattice), X-Truncated (1: a cap cut a layer)."""
    tile = render_tile(conn, terrain_id(conn, name), TileGrid.parse(grid), z, x, y)
    headers = {
        "X-Reachspecs": str(tile.reachspecs),
        "X-Navpoints": "omitted" if tile.navpoints is None else str(tile.navpoints),
        "X-Obstacles": str(tile.obstacles),
        "X-Generalised": "1" if tile.generalised else "0",
        "X-Truncated": "1" if tile.truncated else "0",
        "Cache-Control": "max-age=30",
    }
    return Response(tile.data, media_type=MVT_MEDIA_TYPE, headers=headers)


@router.get("/runs/{run_id}/track")
def get_track(
    conn: ReadConn,
    run_id: RunId,
    max_points: int = Query(MAX_TRACK_POINTS, ge=2, le=MAX_TRACK_POINTS),
) -> dict[str, Any]:
    """The run as a 2-D GeoJSON line: its samples (`kind` observed; thinned evenly to
    `max_points`, `step` says by how much) or, without samples, its planned path."""
    return run_track(conn, run_id, max_points)


@router.get("/runs/{run_id}/segments")
def get_segments(conn: ReadConn, run_id: RunId) -> dict[str, Any]:
    """The IIA* segments of a run with coordinates: the visible box of each step, the
    walker's position and heading, the chosen target, the segment's path and walked part."""
    return run_segments(conn, run_id)


def install(app: FastAPI) -> None:
    """Add the viewer's endpoints and the Turing sheets, and serve the page at `/` and /viewer/."""
    from service.api import turing_sheets

    app.include_router(router)
    app.include_router(turing_sheets.router)

    @app.get("/", include_in_schema=False)
    def index() -> FileResponse:
        return FileResponse(STATIC_DIR / "index.html")

    @app.get("/viewer", include_in_schema=False)
    def viewer_slash() -> RedirectResponse:
        return RedirectResponse("/viewer/")

    app.mount("/viewer", StaticFiles(directory=STATIC_DIR, html=True), name="viewer")
