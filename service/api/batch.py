"""POST /terrains/{name}/routes/batch: many route requests at once, streamed back as NDJSON."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from typing import Annotated, Any

import psycopg
from fastapi import APIRouter, Depends, Request
from fastapi.responses import StreamingResponse
from psycopg_pool import ConnectionPool, PoolTimeout

from service.api.deps import TerrainName, WriteAccess, get_settings
from service.batch import BatchRequest, check_size, ndjson_line, plan_chunks
from service.batch_lockstep import MIN_SPLIT
from service.db import translate_errors
from service.settings import Settings

router = APIRouter(tags=["routes"])

#: How long a batch waits for the pool's second connection before planning on one.
SPARE_WAIT_S = 0.1


@contextmanager
def _spare(pool: ConnectionPool, wanted: bool) -> Iterator[psycopg.Connection | None]:
    """A second connection for the lockstep's other half-group (IIA_BATCH_OVERLAP), if the
    pool has one to spare at once (else None: the batch plans on one connection, never
    waits for two)."""
    if not wanted:
        yield None
        return
    try:
        conn = pool.getconn(timeout=SPARE_WAIT_S)
    except PoolTimeout:
        yield None
        return
    try:
        yield conn
    finally:
        pool.putconn(conn)


def _lines(
    pool: ConnectionPool, name: str, batch: BatchRequest, settings: Settings
) -> Iterator[bytes]:
    halves = settings.batch_overlap and len(batch.routes) >= MIN_SPLIT
    with translate_errors(), pool.connection() as conn, _spare(pool, halves) as second:
        # a chunk's lines in one piece: the response sends each piece from a worker thread
        for chunk in plan_chunks(conn, name, batch, settings.route_deadline_s, second):
            yield b"".join(ndjson_line(out) for out in chunk)


def _first(lines: Iterator[bytes]) -> Iterator[bytes]:
    """Run the stream up to its first chunk now, so an unknown terrain is a 404, not a stream."""
    head = next(lines)

    def rest() -> Iterator[bytes]:
        yield head
        yield from lines

    return rest()


@router.post(
    "/terrains/{name}/routes/batch",
    dependencies=[WriteAccess],
    response_class=StreamingResponse,
    responses={200: {"content": {"application/x-ndjson": {}}}},
)
def post_route_batch(
    request: Request,
    batch: BatchRequest,
    settings: Annotated[Settings, Depends(get_settings)],
    name: TerrainName,
) -> Any:
    """Plan up to `IIA_BATCH_MAX_ROUTES` routes (each item the body of POST
    /terrains/{name}/routes) and store them as runs, committed in chunks of 64.

    Streams NDJSON in request order: one line a route, the single route's body with its
    `index`, or for a route that failed its error body with `index` and `status` (the others
    go on). A route without a seed gets `seed_base + index` (drawn without a base). The same
    request and seed give the same route as a single request; each route has the deadline of
    a single one (IIA_ROUTE_DEADLINE_S: its line is a 503 `deadline_exceeded`). 404: unknown
    terrain; 422: an invalid item (nothing planned) or too many routes.
    """
    check_size(batch, settings.batch_max_routes)
    lines = _first(_lines(request.app.state.pool, name, batch, settings))
    return StreamingResponse(lines, media_type="application/x-ndjson")
