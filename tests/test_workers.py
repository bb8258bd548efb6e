"""`iia serve --workers 4` under concurrent clients: seeded routes are the same whichever
worker answers, and run ids, profiles and uploads stay correct (no duplicates, no lost
writes), since the workers share nothing but the database."""

from __future__ import annotations

import time
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import httpx
import psycopg
import pytest
from fastapi.testclient import TestClient

from service.app import create_app
from service.settings import Settings
from tests.support.graphs import ensure_grid
from tests.support.service import live_service

WORKERS = 4
CLIENTS = 8
SEEDS = list(range(1, 9))
SAMPLE = (Path(__file__).parent / "fixtures" / "dissertation" / "sample_trace.csv").read_bytes()


def _workers(database_url: str) -> int:
    """Worker processes with a pool open (each pool's application_name carries its pid)."""
    with psycopg.connect(database_url) as conn:
        row = conn.execute(
            "SELECT count(DISTINCT application_name) FROM pg_stat_activity"
            " WHERE datname = current_database() AND application_name LIKE 'iia-service/%'"
        ).fetchone()
    return int(row[0]) if row else 0


@pytest.fixture(scope="module")
def served(database_url: str) -> Iterator[str]:
    ensure_grid(database_url, "workers_grid", 20, 16)
    with live_service(database_url, ready="/ready", workers=WORKERS) as base:
        for _ in range(600):  # /ready answers from the first worker up; wait for all
            if _workers(database_url) == WORKERS:
                break
            time.sleep(0.1)
        yield base


def _trace(i: int) -> bytes:
    """The sample trace moved by i metres in x: the same shape, other samples (an upload of
    samples the terrain stores already is refused as a duplicate)."""
    lines = SAMPLE.decode().splitlines()
    out = [lines[0]]
    for line in lines[1:]:
        t, x, rest = line.split(",", 2)
        out.append(f"{t},{float(x) + i:.2f},{rest}")
    return ("\n".join(out) + "\n").encode()


def _route(client: httpx.Client, seed: int) -> dict[str, Any]:
    body = {"start": "g0_0", "destination": "g19_15", "seed": seed}
    res = client.post("/terrains/workers_grid/routes", json=body)
    assert res.status_code == 201, res.text
    out: dict[str, Any] = res.json()
    return out


def _parallel(fn: Any, items: list[Any]) -> list[Any]:
    with ThreadPoolExecutor(CLIENTS) as ex:
        return list(ex.map(fn, items))


def test_four_workers_run(served: str, database_url: str) -> None:
    assert _workers(database_url) == WORKERS


def test_seeded_routes_identical_across_workers(
    served: str, database_url: str, settings: Settings
) -> None:
    with TestClient(create_app(settings)) as single:  # one in-process app: the reference
        want = {
            s: single.post(
                "/terrains/workers_grid/routes",
                json={"start": "g0_0", "destination": "g19_15", "seed": s},
            ).json()["navpoints"]
            for s in SEEDS
        }
    assert len({tuple(v) for v in want.values()}) > 1  # the seeds do matter on this grid
    with httpx.Client(base_url=served, timeout=120) as client:
        got = _parallel(lambda s: (s, _route(client, s)), SEEDS * 4)
    for seed, run in got:
        assert run["navpoints"] == want[seed], seed
        assert run["seed"] == seed
    ids = [run["run_id"] for _, run in got]
    assert len(set(ids)) == len(ids) == 4 * len(SEEDS)
    with psycopg.connect(database_url) as conn:
        stored = conn.execute("SELECT id, seed FROM iia.run WHERE id = ANY(%s)", (ids,)).fetchall()
    assert sorted(stored) == sorted((run["run_id"], seed) for seed, run in got)


def test_profiles_under_concurrency(served: str, database_url: str) -> None:
    """Distinct names: every write lands. One name written by all: one row, one of the
    written values, never a mix or a 500."""
    with httpx.Client(base_url=served, timeout=60) as client:

        def put(i: int) -> tuple[int, int]:
            body = {"params": {"fov_deg": 30.0 + i}}
            a = client.put(f"/profiles/workers-p{i}", json=body).status_code
            b = client.put("/profiles/workers-shared", json=body).status_code
            return a, b

        codes = _parallel(put, list(range(16)))
        assert all(a in (200, 201) and b in (200, 201) for a, b in codes), codes
        for i in range(16):
            res = client.get(f"/profiles/workers-p{i}")
            assert res.json()["params"]["fov_deg"] == 30.0 + i
    with psycopg.connect(database_url) as conn:
        rows = conn.execute(
            "SELECT params->>'fov_deg' FROM iia.param_profile WHERE name = 'workers-shared'"
        ).fetchall()
    assert len(rows) == 1 and float(rows[0][0]) in {30.0 + i for i in range(16)}


def test_uploads_under_concurrency(served: str, database_url: str) -> None:
    with httpx.Client(base_url=served, timeout=60) as client:

        def upload(i: int) -> tuple[int, int]:
            res = client.post("/terrains/workers_grid/runs", json={"category": "H1"})
            assert res.status_code == 201, res.text
            rid = int(res.json()["run_id"])
            up = client.post(
                f"/runs/{rid}/observations", content=_trace(i), headers={"Content-Type": "text/csv"}
            )
            assert up.status_code == 201, up.text
            return rid, int(up.json()["observations"])

        done = _parallel(upload, list(range(16)))
    ids = [rid for rid, _ in done]
    assert len(set(ids)) == 16 and all(n == 8 for _, n in done)
    with psycopg.connect(database_url) as conn:
        counts = conn.execute(
            "SELECT run_id, count(*) FROM iia.observation WHERE run_id = ANY(%s) GROUP BY run_id",
            (ids,),
        ).fetchall()
    assert sorted(counts) == sorted((rid, 8) for rid in ids)


def test_same_samples_stored_once(served: str, database_url: str) -> None:
    """Sixteen concurrent uploads of one trace into sixteen runs: exactly one stores it, the
    others are refused as duplicates (409), none fails otherwise."""
    trace = _trace(1000)
    with httpx.Client(base_url=served, timeout=60) as client:

        def upload(_: int) -> tuple[int, int]:
            res = client.post("/terrains/workers_grid/runs", json={"category": "H1"})
            rid = int(res.json()["run_id"])
            up = client.post(
                f"/runs/{rid}/observations", content=trace, headers={"Content-Type": "text/csv"}
            )
            return rid, up.status_code

        done = _parallel(upload, list(range(16)))
    assert sorted(code for _, code in done) == [201] + [409] * 15
    with psycopg.connect(database_url) as conn:
        row = conn.execute(
            "SELECT count(DISTINCT run_id) FROM iia.observation WHERE run_id = ANY(%s)",
            ([rid for rid, _ in done],),
        ).fetchone()
    assert row == (1,)
