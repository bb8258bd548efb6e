"""Liveness and readiness."""

from __future__ import annotations

from fastapi import APIRouter, Request
from psycopg_pool import PoolTimeout

from service.db import pool_exhausted, translate_errors
from service.errors import SchemaOutdated, Unavailable
from service.migrate import current_version, schema_problem
from service.replicas import ReadRouter

router = APIRouter(tags=["health"])


@router.get("/health")
def health() -> dict[str, str]:
    """The process is up (does not touch the database)."""
    return {"status": "ok"}


@router.get("/ready")
def ready(request: Request) -> dict[str, object]:
    """The database answers, the schema is migrated and the pool has a connection to lend;
    503 otherwise (saying which). `replicas` lists each read replica's state (in rotation,
    lagging, down) and replay distance: a replica that is down does not make the service
    unready, since the primary answers its reads."""
    router: ReadRouter = request.app.state.read_router
    pool = router.primary
    timeout = min(2.0, request.app.state.settings.pool_timeout_s)
    try:
        with translate_errors(pool), pool.connection(timeout=timeout) as conn:
            problem = schema_problem(conn)
            version = 0 if problem else current_version(conn)
            lsn = (
                conn.execute("SELECT pg_current_wal_lsn()::text").fetchone()
                if router.replicas
                else None
            )
    except Unavailable as exc:
        if isinstance(exc.__cause__, PoolTimeout) and (why := pool_exhausted(pool)):
            raise Unavailable(f"the connection pool is exhausted: {why}", retry_after=2) from exc
        raise
    if problem:
        raise SchemaOutdated(problem)
    replicas = router.status(str(lsn[0])) if lsn else []
    return {"status": "ready", "schema_version": version, "replicas": replicas}
