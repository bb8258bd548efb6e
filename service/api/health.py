"""Liveness and readiness."""

from __future__ import annotations

from fastapi import APIRouter, Request

from service.db import translate_errors
from service.errors import Unavailable
from service.replicas import ReadRouter

router = APIRouter(tags=["health"])


@router.get("/health")
def health() -> dict[str, str]:
    """The process is up (does not touch the database)."""
    return {"status": "ok"}


@router.get("/ready")
def ready(request: Request) -> dict[str, object]:
    """The database answers and the schema is migrated; 503 otherwise. `replicas` lists each
    read replica's state (in rotation, lagging, down) and replay distance: a replica that is
    down does not make the service unready, since the primary answers its reads."""
    router: ReadRouter = request.app.state.read_router
    with translate_errors(), router.primary.connection() as conn:
        row = conn.execute(
            "SELECT coalesce(max(version), 0) FROM iia_meta.schema_migration"
        ).fetchone()
        lsn = (
            conn.execute("SELECT pg_current_wal_lsn()::text").fetchone()
            if router.replicas
            else None
        )
    if not row or row[0] == 0:
        raise Unavailable("the database is not migrated; run `iia migrate`")
    replicas = router.status(str(lsn[0])) if lsn else []
    return {"status": "ready", "schema_version": int(row[0]), "replicas": replicas}
