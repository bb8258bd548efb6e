"""Read replicas: which server answers a read, and what happens when a replica lags or dies.

`ReadRouter` holds one pool per hot standby of IIA_READ_DATABASE_URLS beside the primary's.
A read request (`service.api.deps.ReadConn`) asks the primary for its WAL insert position
(`pg_current_wal_insert_lsn()`, a function call, no table read) and is served by the next
replica in rotation that has replayed that far (`pg_last_wal_replay_lsn()`), waiting up to
IIA_REPLICA_WAIT_MS; otherwise by the primary. Every write any client saw committed before
the read started lies below that position, so a `GET /runs/{id}` right after the `POST`
that made the run finds it, whichever worker and replica answer (docs/scaling.md).

A replica that cannot be reached, or whose connection breaks during a request, leaves the
rotation; a background thread of each worker probes it every IIA_REPLICA_RETRY_S and puts it
back, with a fresh pool, once it answers. A lagging replica sits out the same interval.
A request whose replica connection broke is run again on the primary by `RetryOnPrimary`
(an ASGI middleware) as long as nothing was sent yet: the client sees no error.
"""

from __future__ import annotations

import itertools
import logging
import threading
import time
from collections.abc import Awaitable, Callable, Iterator, MutableMapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import psycopg
from psycopg import errors as pgerr
from psycopg_pool import ConnectionPool, PoolTimeout

from service.db import make_pool
from service.settings import Settings

log = logging.getLogger("iia.replicas")

#: How long a request waits for a replica's pool before it takes the replica out of rotation.
GETCONN_TIMEOUT_S = 1.0
#: Poll interval while waiting for a replica to replay the primary's position.
POLL_S = 0.005
#: Largest request body kept to run a request again on the primary.
RETRY_BODY_BYTES = 1 << 20
#: The request-scope flag that sends every read of a request to the primary.
PRIMARY_ONLY = "iia_primary_only"


class ReplicaLost(Exception):
    """A replica failed under a request (connection broken, recovery conflict): run it again
    on the primary. Not a DomainError, so it reaches `RetryOnPrimary` untranslated."""


@dataclass
class Replica:
    """One hot standby: its pool and whether it is in rotation."""

    url: str
    name: str
    pool: ConnectionPool
    down: bool = False  # unreachable: the prober puts it back
    skip_until: float = 0.0  # lagging: back in rotation after this time
    lock: threading.Lock = field(default_factory=threading.Lock)


class ReadRouter:
    """The primary's pool and the replicas' pools of one worker process."""

    def __init__(self, settings: Settings) -> None:
        self.settings = settings
        self.primary = make_pool(settings)
        self.replicas = [
            Replica(
                u.get_secret_value(), f"replica{i}", self._replica_pool(u.get_secret_value(), i)
            )
            for i, u in enumerate(settings.read_database_urls)
        ]
        self.wait_s = settings.replica_wait_ms / 1000.0
        self.retry_s = settings.replica_retry_s
        self._turn = itertools.count()
        self._stop = threading.Event()
        self._prober: threading.Thread | None = None

    def _replica_pool(self, url: str, i: int) -> ConnectionPool:
        return make_pool(self.settings, url=url, name=f"iia-replica{i}")

    def open(self) -> None:
        self.primary.open(wait=False)
        for r in self.replicas:
            r.pool.open(wait=False)
        if self.replicas:
            self._prober = threading.Thread(target=self._probe_loop, name="iia-replica-probe",
                                            daemon=True)  # fmt: skip
            self._prober.start()

    def close(self) -> None:
        self._stop.set()
        if self._prober is not None:
            self._prober.join(timeout=5)
        for r in self.replicas:
            r.pool.close()
        self.primary.close()

    # -- rotation ------------------------------------------------------------------------------
    def in_rotation(self) -> list[Replica]:
        """The replicas a read may use now, starting with the next one in turn."""
        now = time.monotonic()
        live = [r for r in self.replicas if not r.down and r.skip_until <= now]
        if not live:
            return []
        k = next(self._turn) % len(live)
        return live[k:] + live[:k]

    def mark_down(self, r: Replica, why: object) -> None:
        if not r.down:
            log.warning("replica %s out of rotation: %s", r.name, why)
        r.down = True

    def _probe_loop(self) -> None:
        while not self._stop.wait(self.retry_s):
            for r in self.replicas:
                if r.down:
                    self._probe(r)

    def _probe(self, r: Replica) -> None:
        try:
            with psycopg.connect(r.url, connect_timeout=2) as conn:
                conn.execute("SELECT pg_is_in_recovery()")
        except psycopg.Error:
            return
        fresh = self._replica_pool(r.url, self.replicas.index(r))
        try:
            fresh.open(wait=True, timeout=5)
        except PoolTimeout:
            fresh.close()
            return
        old, r.pool = r.pool, fresh
        r.down, r.skip_until = False, 0.0
        old.close(timeout=0)
        log.warning("replica %s back in rotation", r.name)

    def status(self, primary_lsn: str) -> list[dict[str, object]]:
        """Each replica's state for `/ready`: `in rotation`, `lagging` (sitting out after it
        did not catch up in time) or `down` (the prober puts it back), and how many bytes of
        the primary's WAL (`primary_lsn`) it has yet to replay. A replica in rotation is asked
        (one bounded query); one that does not answer leaves the rotation here."""
        out: list[dict[str, object]] = []
        for r in self.replicas:
            lag: int | None = None
            if not r.down:
                try:
                    with r.pool.connection(timeout=GETCONN_TIMEOUT_S) as conn:
                        row = conn.execute(
                            "SELECT pg_wal_lsn_diff(%s::pg_lsn, pg_last_wal_replay_lsn())::bigint",
                            (primary_lsn,),
                        ).fetchone()
                    lag = max(0, int(row[0])) if row and row[0] is not None else None
                except (PoolTimeout, psycopg.Error) as exc:
                    self.mark_down(r, exc)
            state = (
                "down"
                if r.down
                else "lagging"
                if r.skip_until > time.monotonic()
                else "in rotation"
            )
            out.append({"name": r.name, "state": state, "in_rotation": state == "in rotation",
                        "replay_behind_bytes": lag})  # fmt: skip
        return out

    # -- one read --------------------------------------------------------------------------------
    def _caught_up(self, conn: psycopg.Connection, lsn: str) -> bool:
        deadline = time.monotonic() + self.wait_s
        while True:
            row = conn.execute("SELECT pg_last_wal_replay_lsn() >= %s::pg_lsn", (lsn,)).fetchone()
            conn.commit()  # the read's snapshot is taken after the replay, not before
            if row is not None and row[0]:
                return True
            if time.monotonic() >= deadline:
                return False
            time.sleep(POLL_S)

    def _replica_conn(
        self, primary: psycopg.Connection
    ) -> tuple[Replica, psycopg.Connection] | None:
        candidates = self.in_rotation()
        if not candidates:
            return None
        row = primary.execute("SELECT pg_current_wal_insert_lsn()::text").fetchone()
        primary.commit()
        assert row is not None
        for r in candidates:
            pool = r.pool
            try:
                conn = pool.getconn(timeout=GETCONN_TIMEOUT_S)
            except (PoolTimeout, psycopg.Error) as exc:
                self.mark_down(r, exc)
                continue
            try:
                if self._caught_up(conn, str(row[0])):
                    return r, conn
                r.skip_until = time.monotonic() + self.retry_s  # lagging: sit out a while
            except psycopg.Error as exc:
                self.mark_down(r, exc)
            pool.putconn(conn)
        return None

    @contextmanager
    def read(
        self, primary: psycopg.Connection, primary_only: bool = False
    ) -> Iterator[tuple[str, psycopg.Connection]]:
        """A connection for a read request and the server's name: a caught-up replica's
        (`replica0`, ...), else `primary` itself."""
        chosen = None if primary_only else self._replica_conn(primary)
        if chosen is None:
            yield "primary", primary
            return
        r, conn = chosen
        pool = r.pool
        try:
            yield r.name, conn
        except (psycopg.OperationalError, pgerr.SerializationFailure, pgerr.AdminShutdown) as exc:
            # broken connection, or a query cancelled by a conflict with WAL replay
            if conn.broken or conn.closed:
                self.mark_down(r, exc)
            raise ReplicaLost(r.name) from exc
        except BaseException:
            if conn.broken:
                self.mark_down(r, "connection broken")
                raise ReplicaLost(r.name) from None
            raise
        finally:
            pool.putconn(conn)


Scope = MutableMapping[str, Any]
Message = MutableMapping[str, Any]
Receive = Callable[[], Awaitable[Message]]
Send = Callable[[Message], Awaitable[None]]
ASGIApp = Callable[[Scope, Receive, Send], Awaitable[None]]


class RetryOnPrimary:
    """Run a request again with every read on the primary when a replica failed under it
    before any byte of the response was sent; a 503 when it cannot (a body over 1 MiB)."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        kept: list[Message] = []
        size = 0
        started = False

        async def recording() -> Message:
            nonlocal size
            msg = await receive()
            size += len(msg.get("body", b""))
            if size <= RETRY_BODY_BYTES:
                kept.append(msg)
            return msg

        async def watching(msg: Message) -> None:
            nonlocal started
            started = True
            await send(msg)

        try:
            await self.app(scope, recording, watching)
            return
        except ReplicaLost:
            if started:
                raise
        if size > RETRY_BODY_BYTES:
            await _unavailable(send)
            return
        replay = iter(list(kept))

        async def replaying() -> Message:
            return next(replay, None) or await receive()

        scope.setdefault("state", {})[PRIMARY_ONLY] = True
        try:
            await self.app(scope, replaying, send)
        except ReplicaLost:  # cannot happen with every read on the primary; never a 500
            await _unavailable(send)


async def _unavailable(send: Send) -> None:
    body = b'{"error":{"code":"unavailable","message":"a read replica failed; retry shortly"}}'
    await send({"type": "http.response.start", "status": 503,
                "headers": [(b"content-type", b"application/json"), (b"retry-after", b"1")]})  # fmt: skip
    await send({"type": "http.response.body", "body": body})
