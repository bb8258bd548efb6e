"""Runs for observations: create a run, post its samples (CSV / NDJSON), read them back,
follow a route."""

from __future__ import annotations

import tempfile
from contextlib import AbstractContextManager
from typing import Any, Literal

import psycopg
from fastapi import APIRouter, Query, Request, status
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import StreamingResponse
from pydantic import BaseModel, Field

from loaders.observation_formats import csv_rows, ndjson_rows
from loaders.observations import load_into_run
from service.api.deps import Conn, RunId, TerrainName, WriteAccess
from service.api.streaming import DeadlineStreamingResponse
from service.db import translate_errors
from service.errors import InvalidInput
from service.export import MEDIA_TYPES, Format, export_state, observation_pages
from service.follow import FollowParams, follow_run
from service.follow_limits import check_follow_cost
from service.runs import create_empty_run

router = APIRouter(tags=["observations"])
BODY_TYPES = {"text/csv": "csv", "application/x-ndjson": "ndjson", "application/ndjson": "ndjson"}
#: Request bodies above this size are spooled to a temporary file while they arrive.
SPOOL_BYTES = 8 << 20


class NewRun(BaseModel):
    """A human or imported run whose observations are posted afterwards."""

    category: str = Field(min_length=1, max_length=50, examples=["H1"])
    subject: str | None = Field(default=None, max_length=200)
    config: str | None = Field(
        default=None, max_length=200, description="Name of a route configuration of the terrain."
    )
    source: Literal["human", "imported"] = "human"
    ext_key: str | None = Field(default=None, max_length=500)
    notes: str | None = Field(default=None, max_length=10_000)


@router.post(
    "/terrains/{name}/runs", status_code=status.HTTP_201_CREATED, dependencies=[WriteAccess]
)
def create_run(conn: Conn, body: NewRun, name: TerrainName) -> dict[str, Any]:
    """Create an empty run; then POST its samples to /runs/{id}/observations."""
    run_id = create_empty_run(conn, name, **body.model_dump())
    conn.commit()  # the boundary: the client may post the samples at once
    return {
        "run_id": run_id,
        "terrain": name,
        "category": body.category,
        "subject": body.subject,
        "config": body.config,
        "source": body.source,
    }


@router.post(
    "/runs/{run_id}/observations",
    status_code=status.HTTP_201_CREATED,
    dependencies=[WriteAccess],
    openapi_extra={
        "requestBody": {
            "required": True,
            "content": {
                "text/csv": {
                    "schema": {"type": "string"},
                    "example": "timestamp_ms,x,y,z,vx,vy\n0,0,0,0,440,0\n250,110,0,0,440,0\n",
                },
                "application/x-ndjson": {"schema": {"type": "string"}},
            },
        }
    },
    responses={
        409: {"description": "the run has observations, or another run stores them"},
        413: {"description": "body too large"},
        422: {"description": "a bad line"},
    },
)
async def post_observations(request: Request, conn: Conn, run_id: RunId) -> dict[str, Any]:
    """Store the samples of the body (CSV or NDJSON, streamed) as the run's observations.

    All or nothing: a bad line is a 422 naming the line, field and reason; nothing is stored.
    The answer has `warnings` when the samples start or end far from the run's route
    configuration's ends (they cover part of the route), with the distances.
    """
    ctype = request.headers.get("content-type", "").split(";")[0].strip().lower()
    fmt = BODY_TYPES.get(ctype)
    if fmt is None:
        raise InvalidInput(
            "Content-Type must be text/csv or application/x-ndjson", field="content-type"
        )
    spool = tempfile.SpooledTemporaryFile(max_size=SPOOL_BYTES)
    try:  # the body's size is bounded by the BodyLimit middleware (service/api/limits.py)
        async for chunk in request.stream():
            spool.write(chunk)
        spool.seek(0)
        parse = csv_rows if fmt == "csv" else ndjson_rows
        rows = parse(spool, "body")
        outcome = await run_in_threadpool(load_into_run, conn, run_id, "body", rows)
    finally:
        spool.close()
    return outcome.as_dict()


@router.get(
    "/runs/{run_id}/observations",
    response_class=StreamingResponse,
    responses={
        200: {
            "description": "The samples in time order; header X-Observations: their number.",
            "content": {
                "text/csv": {
                    "example": "timestamp_ms,x,y,z,vx,vy,vz,yaw\n0,0.0,0.0,0.0,440.0,0.0,,\n"
                },
                "application/x-ndjson": {},
            },
        },
        404: {"description": "no such run"},
    },
)
def get_observations(
    request: Request,
    run_id: RunId,
    fmt: Format = Query("csv", alias="format", description="csv or ndjson."),
) -> StreamingResponse:
    """The run's stored samples (`timestamp_ms, x, y, z, vx, vy, vz, yaw`), streamed: a
    followed route as the trajectory of a synthetic character. Loading the export again
    into the run's terrain finds it already stored.

    Read page by page, each page on a pooled connection that is given back at once, so a
    slow client holds no connection; a client that takes no data for
    IIA_EXPORT_WRITE_TIMEOUT_S seconds, or a run whose observations are replaced meanwhile,
    ends the transfer early (truncated, never complete-looking)."""
    pool = request.app.state.pool
    settings = request.app.state.settings
    with translate_errors(pool), pool.connection() as conn:
        n, version, last_seq = export_state(conn, run_id)

    def connection() -> AbstractContextManager[psycopg.Connection]:
        cm: AbstractContextManager[psycopg.Connection] = pool.connection()
        return cm

    return DeadlineStreamingResponse(
        observation_pages(connection, run_id, fmt, version, last_seq),
        media_type=MEDIA_TYPES[fmt],
        headers={
            "X-Observations": str(n),
            "Content-Disposition": f'attachment; filename="run-{run_id}.{fmt}"',
        },
        write_timeout_s=settings.export_write_timeout_s,
        what=f"export of run {run_id}",
    )


@router.post("/runs/{run_id}/follow", dependencies=[WriteAccess])
def post_follow(
    request: Request, conn: Conn, run_id: RunId, params: FollowParams | None = None
) -> dict[str, Any]:
    """Walk the run's planned route and store the samples as its observations (replacing):
    with `locomotion` and `sensor` given, else those of `profile` or of the profile the run
    was planned with, else the terrain's walker (docs/locomotion.md). 422 when it would
    record more than IIA_FOLLOW_MAX_SAMPLES observations (the message names the smallest
    dt_ms that fits)."""
    p = params or FollowParams()
    limit = request.app.state.settings.follow_max_samples
    check_follow_cost(conn, run_id, p.speed, p.dt_ms, limit)
    return follow_run(conn, run_id, p).as_dict()
