"""Read replicas (service/replicas.py) on a real streaming hot standby of a throwaway primary
(tests/support/replica_cluster.py, never the shared cluster): reads go to the replica, writes to the
primary, a run is found right after its POST although replay is paused, and a replica
stopped under load costs no error and comes back into rotation."""

from __future__ import annotations

import time
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor

import httpx
import psycopg
import pytest
from psycopg import sql

from service.migrate import migrate
from tests.support.graphs import ensure_grid
from tests.support.replica_cluster import ReplicaPair, replica_pair
from tests.support.service import live_service

DB = "iia_replicas"
ROUTE = {"start": "g0_0", "destination": "g11_9", "seed": 7}


@pytest.fixture(scope="module")
def pair() -> Iterator[ReplicaPair]:
    with replica_pair() as p:
        with psycopg.connect(p.primary.url(), autocommit=True) as conn:
            conn.execute(sql.SQL("CREATE DATABASE {}").format(sql.Identifier(DB)))
        migrate(p.primary.url(DB))
        ensure_grid(p.primary.url(DB), "repl_grid", 12, 10)
        p.wait_replayed(DB)
        yield p


@pytest.fixture(scope="module")
def base(pair: ReplicaPair) -> Iterator[str]:
    env = {"IIA_READ_DATABASE_URLS": pair.replica.url(DB), "IIA_REPLICA_RETRY_S": "0.5"}
    with live_service(pair.primary.url(DB), ready="/ready", **env) as url:
        yield url


def _replay(pair: ReplicaPair, action: str) -> None:
    with psycopg.connect(pair.replica.url(DB), autocommit=True) as conn:
        conn.execute(sql.SQL("SELECT {}()").format(sql.Identifier(action)))


def test_reads_on_replica_writes_on_primary(pair: ReplicaPair, base: str) -> None:
    with httpx.Client(base_url=base, timeout=60) as client:
        res = client.get("/terrains/repl_grid")
        assert res.status_code == 200 and res.headers["X-Read-Server"] == "replica0"
        posted = client.post("/terrains/repl_grid/routes", json=ROUTE)
        assert posted.status_code == 201, posted.text
        assert posted.headers["X-Read-Server"] == "replica0"  # planning read the replica
        rid = posted.json()["run_id"]
        got = client.get(f"/runs/{rid}")
        assert got.status_code == 200 and got.json()["navpoints"] == posted.json()["navpoints"]
    with psycopg.connect(pair.primary.url(DB)) as conn:  # the run was written to the primary
        row = conn.execute(
            "SELECT pg_is_in_recovery(), seed FROM iia.run WHERE id = %s", (rid,)
        ).fetchone()
    assert row == (False, 7)
    with psycopg.connect(pair.replica.url(DB)) as conn:  # the replica is a standby
        row = conn.execute("SELECT pg_is_in_recovery()").fetchone()
    assert row == (True,)


def test_read_your_writes_with_replay_paused(pair: ReplicaPair, base: str) -> None:
    _replay(pair, "pg_wal_replay_pause")
    try:
        with httpx.Client(base_url=base, timeout=60) as client:
            posted = client.post("/terrains/repl_grid/routes", json=ROUTE)
            assert posted.status_code == 201, posted.text
            rid = posted.json()["run_id"]
            got = client.get(f"/runs/{rid}")
            assert got.status_code == 200, got.text
            assert got.json()["run_id"] == rid
            assert got.headers["X-Read-Server"] == "primary"  # the replica had not replayed it
        with psycopg.connect(pair.replica.url(DB)) as conn:
            row = conn.execute("SELECT count(*) FROM iia.run WHERE id = %s", (rid,)).fetchone()
        assert row == (0,)  # the replica really lags: the run is not there yet
    finally:
        _replay(pair, "pg_wal_replay_resume")
    pair.wait_replayed(DB)


def test_replica_stopped_under_load(pair: ReplicaPair, base: str) -> None:
    """Clients plan and read while the replica stops and starts again: every answer is a
    success, and once it is back the replica answers reads again."""
    stop_at, start_at = 8, 24
    with httpx.Client(base_url=base, timeout=60) as client:

        def one(i: int) -> tuple[int, str]:
            if i % 2:
                res = client.post("/terrains/repl_grid/routes", json=ROUTE)
            else:
                res = client.get("/terrains/repl_grid")
            return res.status_code, res.headers.get("X-Read-Server", "")

        results: list[tuple[int, str]] = []
        with ThreadPoolExecutor(4) as ex:
            for i in range(40):
                if i == stop_at:
                    pair.replica.stop()
                if i == start_at:
                    pair.replica.start()
                results.extend(ex.map(one, range(i * 4, i * 4 + 4)))
        assert [code for code, _ in results if code not in (200, 201)] == []
        assert "primary" in {server for _, server in results[stop_at * 4 : start_at * 4]}
        for _ in range(100):  # back in rotation within a few probe intervals
            if client.get("/terrains/repl_grid").headers["X-Read-Server"] == "replica0":
                break
            time.sleep(0.1)
        else:
            pytest.fail("the replica did not come back into rotation")


def test_ready_reports_replicas_and_stays_ready_without_them(pair: ReplicaPair, base: str) -> None:
    with httpx.Client(base_url=base, timeout=60) as client:

        def replica_state() -> tuple[int, dict[str, object]]:
            res = client.get("/ready")
            [state] = res.json()["replicas"]
            return res.status_code, state

        code, state = replica_state()
        assert code == 200 and state["name"] == "replica0" and state["state"] == "in rotation"
        assert state["in_rotation"] is True and isinstance(state["replay_behind_bytes"], int)
        pair.replica.stop()
        try:
            code, state = replica_state()
            assert code == 200  # the primary makes the service ready
            assert state == {"name": "replica0", "state": "down", "in_rotation": False,
                             "replay_behind_bytes": None}  # fmt: skip
        finally:
            pair.replica.start()
        for _ in range(100):  # the prober puts it back
            if replica_state()[1]["in_rotation"]:
                break
            time.sleep(0.1)
        else:
            pytest.fail("/ready never showed the replica back in rotation")
