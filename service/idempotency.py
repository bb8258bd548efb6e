"""Idempotency keys of route requests: a retry with the same key finds the stored run.

A client that sends `Idempotency-Key: K` with `POST /terrains/{name}/routes` and times out
(or loses the connection) sends the same request with the same key again; the service
answers the run the first request stored (200, header `Idempotent-Replayed: true`) instead
of planning a second one. The key is stored with the run in the run's transaction
(`iia.route_request_key`), so it exists exactly when the run does. Two requests with the
same key at the same time: the second waits for the first's commit and then answers its
run. The same key with another body or terrain is a 422.
"""

from __future__ import annotations

import hashlib
import json
from typing import Any

import psycopg
from pydantic import BaseModel

from service.errors import InvalidInput

#: An idempotency key: 1-200 visible ASCII characters (a UUID is the usual choice).
KEY_PATTERN = r"^[\x21-\x7e]{1,200}$"


def request_sha(terrain: str, request: BaseModel) -> str:
    """The hash that identifies a request: its terrain and its body as parsed."""
    doc = {"terrain": terrain, "request": request.model_dump(mode="json")}
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()


def stored_run(conn: psycopg.Connection, key: str, sha: str) -> int | None:
    """The run stored under `key`, or None; InvalidInput when the key was used for another
    request."""
    row = conn.execute(
        "SELECT run_id, request_sha256 FROM iia.route_request_key WHERE key = %s", (key,)
    ).fetchone()
    if row is None:
        return None
    if row[1] != sha:
        raise InvalidInput(
            f"Idempotency-Key {key!r} was used for another request (run {row[0]});"
            " use a new key for a new request",
            field="Idempotency-Key",
            run_id=int(row[0]),
        )
    return int(row[0])


def remember(conn: psycopg.Connection, key: str, sha: str, run_id: int) -> None:
    """Store `key` for `run_id` in the caller's transaction (UniqueViolation when another
    request stored the key first)."""
    conn.execute(
        "INSERT INTO iia.route_request_key (key, request_sha256, run_id) VALUES (%s, %s, %s)",
        (key, sha, run_id),
    )


def replay(out: dict[str, Any]) -> dict[str, Any]:
    """Mark a stored run's answer as a replay."""
    out["idempotent_replay"] = True
    return out
