"""FastAPI dependencies: a pooled connection with error translation (the primary's, or for
reads a replica's), the API-key check."""

from __future__ import annotations

import secrets
from collections.abc import Iterator
from typing import Annotated

import psycopg
from fastapi import Depends, Header, Path, Request, Response

from service.db import translate_errors
from service.errors import Unauthorized
from service.replicas import PRIMARY_ONLY, ReadRouter
from service.settings import Settings


def get_settings(request: Request) -> Settings:
    settings: Settings = request.app.state.settings
    return settings


def get_conn(request: Request) -> Iterator[psycopg.Connection]:
    """A connection from the pool for one request; database errors become 503/4xx."""
    pool = request.app.state.pool
    with translate_errors(pool), pool.connection() as conn:
        yield conn


def get_read_conn(
    request: Request,
    response: Response,
    primary: Annotated[psycopg.Connection, Depends(get_conn)],
) -> Iterator[psycopg.Connection]:
    """A connection for a read-only request: a replica that has replayed every write committed
    before the request (service/replicas.py), else the primary's connection of `Conn`. The
    header X-Read-Server names the server (`primary`, `replica0`, ...)."""
    router: ReadRouter = request.app.state.read_router
    only = bool(getattr(request.state, PRIMARY_ONLY, False))
    with router.read(primary, primary_only=only) as (server, conn):
        response.headers["X-Read-Server"] = server
        yield conn


def require_api_key(
    settings: Annotated[Settings, Depends(get_settings)],
    x_api_key: Annotated[str | None, Header()] = None,
) -> None:
    """Write endpoints need X-API-Key when IIA_API_KEY is set.

    The key is compared as bytes (the header's raw bytes, which Starlette decodes as
    latin-1, against the configured key in UTF-8), in constant time: any header, ASCII or
    not, is either the key or a 401.
    """
    if settings.api_key is None:
        return
    expected = settings.api_key.get_secret_value().encode("utf-8")
    given = x_api_key.encode("latin-1", "replace") if x_api_key is not None else None
    if given is None or not secrets.compare_digest(given, expected):
        raise Unauthorized("a valid X-API-Key header is required for this endpoint")


Conn = Annotated[psycopg.Connection, Depends(get_conn)]
#: Reads of terrain, runs, metrics and statistics: a replica's connection when one is fit.
ReadConn = Annotated[psycopg.Connection, Depends(get_read_conn)]
WriteAccess = Depends(require_api_key)

#: Path parameters: a run's id and a terrain's name, with the bounds every endpoint applies.
RunId = Annotated[int, Path(ge=1, le=2**63 - 1, description="The run's id.")]
TerrainName = Annotated[
    str, Path(min_length=1, max_length=200, description="The terrain's unique name.")
]
