"""D3 (issue 19): slow readers of GET /runs/{id}/observations, against a live `iia serve`
over real sockets. They held one pooled connection each, idle in transaction, until every
database endpoint answered 503; now the export holds a connection only while it reads a
page, a stalled reader is cut off after the write deadline, and a run replaced during an
export ends it instead of mixing two walks."""

from __future__ import annotations

import socket
import time
from collections.abc import Iterator
from contextlib import contextmanager

import httpx
import psycopg
import pytest

from service.export import RunChanged, export_state, observation_pages
from tests.support.fuzz import seed_database
from tests.support.service import live_service

TERRAIN = "export-grid"
SAMPLES = 300_000  # about 10 MB of CSV: more than twice what the socket buffers hold
WRITE_TIMEOUT_S = 3


def _big_run(url: str, samples: int) -> int:
    with psycopg.connect(url) as conn:
        tid = conn.execute("SELECT id FROM iia.terrain WHERE name = %s", (TERRAIN,)).fetchone()
        assert tid is not None
        run_id = conn.execute(
            "INSERT INTO iia.run (terrain_id, category, source) VALUES (%s, 'H1', 'human')"
            " RETURNING id",
            (tid[0],),
        ).fetchone()[0]  # type: ignore[index]
        conn.execute(
            "INSERT INTO iia.observation (run_id, seq, t_ms, geom, vx, vy)"
            " SELECT %s, i, i * 100, ST_MakePoint(i * 0.1, 0, 0), 1, 0"
            " FROM generate_series(0, %s - 1) i",
            (run_id, samples),
        )
    return int(run_id)


@pytest.fixture(scope="module")
def big(database_url: str) -> tuple[str, int]:
    seed_database(database_url, TERRAIN)
    return database_url, _big_run(database_url, SAMPLES)


def _idle_in_transaction(url: str) -> int:
    """Service connections left idle in a transaction for more than a second (a page is
    read and its transaction ended in milliseconds)."""
    with psycopg.connect(url) as conn:
        row = conn.execute(
            "SELECT count(*) FROM pg_stat_activity WHERE datname = current_database()"
            " AND application_name = 'iia-service' AND state LIKE 'idle in transaction%%'"
            " AND state_change < now() - interval '1 second'"
        ).fetchone()
    return int(row[0]) if row else 0


@contextmanager
def slow_readers(base: str, path: str, n: int) -> Iterator[list[socket.socket]]:
    """`n` clients that send the request and read only the first bytes of the answer."""
    port = int(base.rsplit(":", 1)[1])
    socks = []
    try:
        for _ in range(n):
            s = socket.socket()
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)  # before connecting
            s.settimeout(30)
            s.connect(("127.0.0.1", port))
            s.sendall(f"GET {path} HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n".encode())
            assert s.recv(256).startswith(b"HTTP/1.1 200")
            socks.append(s)
        yield socks
    finally:
        for s in socks:
            s.close()


def _drain(s: socket.socket) -> bytes:
    s.settimeout(20)
    data = b""
    while part := s.recv(1 << 20):
        data += part
    return data


def test_slow_readers_hold_no_connection_and_the_service_keeps_serving(
    big: tuple[str, int],
) -> None:
    url, run_id = big
    env = {"IIA_POOL_MAX_SIZE": "4", "IIA_POOL_TIMEOUT_S": "2",
           "IIA_EXPORT_WRITE_TIMEOUT_S": str(WRITE_TIMEOUT_S)}  # fmt: skip
    with live_service(url, ready="/ready", **env) as base:
        with slow_readers(base, f"/runs/{run_id}/observations", 12) as socks:
            time.sleep(2.0)
            assert _idle_in_transaction(url) == 0
            with httpx.Client(base_url=base, timeout=30) as client:
                for _ in range(6):  # more requests than the pool has connections
                    assert client.get("/terrains").status_code == 200
                assert client.get("/ready").status_code == 200
            time.sleep(WRITE_TIMEOUT_S + 2)
            # the stalled readers were cut off: what is left is a truncated transfer
            for s in socks[:3]:
                rest = _drain(s)
                assert not rest.endswith(b"0\r\n\r\n")
                assert len(rest) < 9_000_000
        with httpx.Client(base_url=base, timeout=60) as client:
            resp = client.get(f"/runs/{run_id}/observations")
            assert resp.status_code == 200
            lines = resp.text.splitlines()
            assert len(lines) == SAMPLES + 1 and lines[-1].startswith(f"{(SAMPLES - 1) * 100},")
            assert client.get("/ready").status_code == 200
        assert _idle_in_transaction(url) == 0


def test_clients_that_go_away_release_everything(big: tuple[str, int]) -> None:
    url, run_id = big
    with live_service(url, ready="/ready", IIA_POOL_MAX_SIZE="2") as base:
        for _ in range(3):
            with slow_readers(base, f"/runs/{run_id}/observations?format=ndjson", 8):
                time.sleep(0.5)
        with httpx.Client(base_url=base, timeout=30) as client:
            assert client.get("/ready").status_code == 200
            assert client.get(f"/runs/{run_id}").status_code == 200
    assert _idle_in_transaction(url) == 0


def test_an_export_stops_when_the_run_is_replaced(big: tuple[str, int]) -> None:
    url, run_id = big

    @contextmanager
    def connection() -> Iterator[psycopg.Connection]:
        with psycopg.connect(url) as conn:
            yield conn

    with psycopg.connect(url) as conn:
        n, version, last = export_state(conn, run_id)
    assert (n, last) == (SAMPLES, SAMPLES - 1)
    pages = observation_pages(connection, run_id, "csv", version, last, page=1000)
    assert next(pages).startswith("timestamp_ms,")
    assert next(pages).count("\n") == 1000
    with psycopg.connect(url) as conn:  # what a new follow does to the run row
        conn.execute("UPDATE iia.run SET params = params || '{\"x\": 1}' WHERE id = %s", (run_id,))
    with pytest.raises(RunChanged):
        next(pages)
