"""GET /runs, GET and DELETE /runs/{id}: stored runs (planned routes and loaded traces)."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Query

import service.models  # noqa: F401  (GET /runs reads through it: loaded at start, not by a request)
from service.api.deps import Conn, ReadConn, RunId, WriteAccess
from service.runs import delete_runs, get_run, list_runs
from service.terrains import terrain_id

router = APIRouter(tags=["runs"])


@router.get("/runs")
def get_runs(
    conn: ReadConn,
    terrain: str | None = Query(None, min_length=1, max_length=200, description="Terrain name."),
    category: str | None = Query(None, min_length=1, max_length=50, description="e.g. IIA, BOT."),
    config: str | None = Query(
        None, min_length=1, max_length=200, description="Route configuration name."
    ),
    limit: int = Query(100, ge=1, le=1000),
    offset: int = Query(0, ge=0, le=10_000_000),
) -> list[dict[str, Any]]:
    """Run summaries, newest first (with the route configuration's name and whether the run
    has observations); 404 for an unknown terrain."""
    tid = terrain_id(conn, terrain) if terrain is not None else None
    return list_runs(
        conn, terrain_id=tid, category=category, limit=limit, offset=offset, config=config
    )


@router.get("/runs/{run_id}")
def get_one_run(conn: ReadConn, run_id: RunId) -> dict[str, Any]:
    """One stored run: parameters, seed, navpoint sequence, GeoJSON path, segments."""
    return get_run(conn, run_id)


@router.delete(
    "/runs/{run_id}",
    dependencies=[WriteAccess],
    responses={404: {"description": "no such run"}},
)
def delete_one_run(conn: Conn, run_id: RunId) -> dict[str, Any]:
    """Delete a run with its observations, IIA* segments and stored metrics, in one
    transaction; answers what was deleted (counts). 404 for an unknown run."""
    return {"run_id": run_id, "deleted": delete_runs(conn, [run_id])}
