"""Faults on a SEPARATE throwaway cluster (never the shared one): the database restarted in
the middle of a bulk load, stopped during route requests, the service killed during a
streamed upload."""

from __future__ import annotations

import io
import signal
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import psycopg
import pytest
from fastapi.testclient import TestClient

from loaders.observation_batches import load_rows
from loaders.observation_formats import csv_rows
from loaders.observations import Row, RunMeta
from service.app import create_app
from service.db import connect
from service.errors import DomainError
from service.localdb import LocalCluster
from service.migrate import migrate
from service.settings import Settings
from tests.support.fuzz import seed_database
from tests.support.reliability import chunked_upload, new_run
from tests.support.service import spawn_service

ROWS = 30_000
pytestmark = pytest.mark.slow  # each test starts its own cluster and service


@pytest.fixture(scope="module")
def cluster(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[LocalCluster, str]]:
    state = tmp_path_factory.mktemp("fault-cluster")
    c = LocalCluster(Path(state))
    c.start()
    url = c.url()
    migrate(url)
    seed_database(url, "grid")
    try:
        yield c, url
    finally:
        c.stop()


def _trace(rows: int, shift: int = 0) -> bytes:
    lines = ["timestamp_ms,x,y,z,vx,vy"]
    lines += [f"{i * 250},{i + shift},{shift},0,4,0" for i in range(rows)]
    return ("\n".join(lines) + "\n").encode()


def _runs(url: str, ext_key: str) -> list[tuple[int, int]]:
    with psycopg.connect(url) as conn:
        return conn.execute(
            "SELECT r.id, (SELECT count(*) FROM iia.observation o WHERE o.run_id = r.id)"
            " FROM iia.run r WHERE r.ext_key = %s",
            (ext_key,),
        ).fetchall()


def test_restart_during_a_bulk_load_fails_cleanly_and_a_retry_stores_once(
    cluster: tuple[LocalCluster, str],
) -> None:
    c, url = cluster
    settings = Settings(database_url=url)  # type: ignore[arg-type]
    data = _trace(ROWS)

    def restarting() -> Iterator[Row]:
        for i, row in enumerate(csv_rows(io.BytesIO(data), "trace.csv", blocks=None)):
            if i == ROWS // 2:
                c.stop()
                c.start()
            yield row

    with pytest.raises((DomainError, psycopg.Error)):
        with connect(settings) as conn:
            tid = conn.execute("SELECT id FROM iia.terrain WHERE name = 'grid'").fetchone()[0]  # type: ignore[index]
            conn.rollback()
            load_rows(conn, tid, 0, "trace.csv", restarting(), RunMeta("H1"), ext_key="restart")
    assert _runs(url, "restart") == []  # nothing half-stored
    for _ in range(2):  # the retry stores the run, a second retry is a duplicate
        with connect(settings) as conn:
            rows = csv_rows(io.BytesIO(data), "trace.csv")
            load_rows(conn, tid, 0, "trace.csv", rows, RunMeta("H1"), ext_key="restart")
    runs = _runs(url, "restart")
    assert len(runs) == 1 and runs[0][1] == ROWS


def test_database_down_during_route_requests_is_503_then_recovers(
    cluster: tuple[LocalCluster, str],
) -> None:
    c, url = cluster
    s = Settings(database_url=url, pool_timeout_s=2.0, pool_min_size=2)  # type: ignore[arg-type]
    route = {"config": "c1", "seed": 5}
    with TestClient(create_app(s)) as client:
        first = client.post("/terrains/grid/routes", json=route)
        assert first.status_code == 201, first.text
        c.stop()
        try:
            for _ in range(3):
                resp = client.post("/terrains/grid/routes", json=route)
                assert resp.status_code == 503, resp.text
                assert resp.headers["retry-after"]
                assert resp.json()["error"]["code"] == "unavailable"
                assert client.get("/terrains/grid").status_code == 503
        finally:
            c.start()
        deadline = time.monotonic() + 30
        while (resp := client.get("/terrains/grid")).status_code != 200:
            assert time.monotonic() < deadline, resp.text
            time.sleep(0.5)
        again = client.post("/terrains/grid/routes", json=route)
        assert again.status_code == 201, again.text
        # same seed, same terrain, same parameters: the same route
        assert again.json()["navpoints"] == first.json()["navpoints"]


def test_killing_the_service_mid_upload_loses_nothing_acknowledged(
    cluster: tuple[LocalCluster, str],
) -> None:
    _, url = cluster
    proc, base = spawn_service(url)
    try:
        with httpx.Client(base_url=base, timeout=60) as client:
            acked = new_run(client, "grid")
            resp = client.post(
                f"/runs/{acked}/observations",
                content=_trace(5000, shift=1),
                headers={"Content-Type": "text/csv"},
            )
            assert resp.status_code == 201, resp.text
            half = new_run(client, "grid")
        port = int(base.rsplit(":", 1)[1])
        chunk = b"".join(b"%d,1,3,0,4,0\n" % (i * 250) for i in range(2000))
        killer = threading.Timer(1.0, lambda: proc.send_signal(signal.SIGKILL))
        killer.start()
        sent, raw = chunked_upload(
            port, f"/runs/{half}/observations", b"timestamp_ms,x,y,z,vx,vy\n" + chunk, 1 << 40
        )
        killer.join()
        proc.wait(timeout=10)
        assert sent > 0 and not raw.startswith(b"HTTP/1.1 201")
    finally:
        if proc.poll() is None:
            proc.kill()
    with psycopg.connect(url) as conn:
        count = "SELECT count(*) FROM iia.observation WHERE run_id = %s"
        assert conn.execute(count, (acked,)).fetchone() == (5000,)
        assert conn.execute(count, (half,)).fetchone() == (0,)
    proc, base = spawn_service(url)  # a new service: the half-uploaded run takes a full upload
    try:
        with httpx.Client(base_url=base, timeout=60) as client:
            resp = client.post(
                f"/runs/{half}/observations",
                content=_trace(3000, shift=2),
                headers={"Content-Type": "text/csv"},
            )
            assert resp.status_code == 201, resp.text
    finally:
        proc.terminate()
        proc.wait(timeout=20)
    with psycopg.connect(url) as conn:
        assert conn.execute(count, (half,)).fetchone() == (3000,)
