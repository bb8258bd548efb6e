"""Bounded request costs (issue 19): D5 following, D6 route planning, and idempotency keys
for a client that timed out. Each of the bound tests failed before its fix."""

from __future__ import annotations

import threading

import httpx
import psycopg
import pytest
from fastapi.testclient import TestClient

from service.app import create_app
from service.settings import Settings
from tests.support.fuzz import seed_database
from tests.support.reliability import serve_in_thread

TERRAIN = "costs-grid"
COSTLY = {"config": "c1", "seed": 3, "params": {"td": 1, "rl": 1, "inc": 0, "max_segments": 1000}}


@pytest.fixture(scope="module")
def grid(database_url: str) -> str:
    seed_database(database_url, TERRAIN)
    return database_url


def _client(url: str, **settings: object) -> TestClient:
    return TestClient(create_app(Settings(database_url=url, **settings)))  # type: ignore[arg-type]


def _runs(url: str) -> int:
    with psycopg.connect(url) as conn:
        return int(conn.execute("SELECT count(*) FROM iia.run").fetchone()[0])  # type: ignore[index]


# --- D6: a route request has a deadline and max_segments a sensible cap -------------------


def test_a_route_past_its_deadline_is_503_and_stores_nothing(grid: str) -> None:
    before = _runs(grid)
    with _client(grid, route_deadline_s=0.001) as client:
        resp = client.post(f"/terrains/{TERRAIN}/routes", json=COSTLY)
    assert resp.status_code == 503, resp.text
    err = resp.json()["error"]
    assert err["code"] == "deadline_exceeded" and err["deadline_s"] == 0.001
    assert "IIA_ROUTE_DEADLINE_S" in err["message"] and "segments" in err["message"]
    assert resp.headers["Retry-After"]
    assert _runs(grid) == before


def test_max_segments_is_capped(grid: str) -> None:
    with _client(grid) as client:
        body = {**COSTLY, "params": {**COSTLY["params"], "max_segments": 5000}}  # type: ignore[dict-item]
        resp = client.post(f"/terrains/{TERRAIN}/routes", json=body)
        assert resp.status_code == 422
        assert resp.json()["error"]["field"] == "params.max_segments"
        assert "1000" in resp.json()["error"]["message"]


def test_a_route_within_its_deadline_is_planned(grid: str) -> None:
    with _client(grid, route_deadline_s=30) as client:
        resp = client.post(f"/terrains/{TERRAIN}/routes", json={"config": "c1", "seed": 5})
    assert resp.status_code == 201, resp.text


# --- D5: following is bounded by a sample cap ----------------------------------------------


def test_following_every_millisecond_is_refused_with_the_cap(grid: str) -> None:
    with _client(grid, follow_max_samples=1000) as client:
        run = client.post(f"/terrains/{TERRAIN}/routes", json={"config": "c1", "seed": 2}).json()
        resp = client.post(f"/runs/{run['run_id']}/follow", json={"dt_ms": 1})
        assert resp.status_code == 422, resp.text
        err = resp.json()["error"]
        assert err["field"] == "dt_ms" and err["max_samples"] == 1000
        assert "IIA_FOLLOW_MAX_SAMPLES" in err["message"] and "1,000" in err["message"]
        duration_ms = run["length"] / 1.4 * 1000  # the grid's walking speed
        assert err["min_dt_ms"] == -(-duration_ms // 998)
        ok = client.post(f"/runs/{run['run_id']}/follow", json={"dt_ms": err["min_dt_ms"]})
        assert ok.status_code == 200, ok.text
        assert ok.json()["observations"] <= 1000
        for speed in (1e-300, 5e-324):  # a walk too long to count: a higher speed is the fix
            resp = client.post(f"/runs/{run['run_id']}/follow", json={"speed": speed})
            assert resp.status_code == 422, resp.text
            assert "use a higher speed" in resp.json()["error"]["message"]
    with psycopg.connect(grid) as conn:
        n = conn.execute("SELECT count(*) FROM iia.observation WHERE run_id = %s",
                         (run["run_id"],)).fetchone()  # fmt: skip
    assert n == (ok.json()["observations"],)


# --- idempotency keys: a retry finds the stored run -----------------------------------------


def test_a_retry_with_the_same_key_returns_the_stored_run(grid: str) -> None:
    before = _runs(grid)
    key = {"Idempotency-Key": "6f1c9e2a-retry"}
    with _client(grid) as client:
        first = client.post(f"/terrains/{TERRAIN}/routes", json={"config": "c1"}, headers=key)
        assert first.status_code == 201, first.text
        again = client.post(f"/terrains/{TERRAIN}/routes", json={"config": "c1"}, headers=key)
        assert again.status_code == 200, again.text
        assert again.headers["Idempotent-Replayed"] == "true"
        assert again.json()["run_id"] == first.json()["run_id"]
        assert again.json()["seed"] == first.json()["seed"]  # the drawn seed is the stored one
        assert again.json()["navpoints"] == first.json()["navpoints"]
        assert again.json()["idempotent_replay"] is True
        other = client.post(f"/terrains/{TERRAIN}/routes", json={"config": "c1", "seed": 9},
                            headers=key)  # fmt: skip
        assert other.status_code == 422
        assert other.json()["error"]["field"] == "Idempotency-Key"
        assert client.post(f"/terrains/{TERRAIN}/routes", json={"config": "c1"},
                           headers={"Idempotency-Key": "bad key"}).status_code == 422  # fmt: skip
    assert _runs(grid) == before + 1


def test_concurrent_requests_with_one_key_store_one_run(grid: str) -> None:
    before = _runs(grid)
    app = create_app(Settings(database_url=grid))  # type: ignore[arg-type]
    answers: list[httpx.Response | BaseException] = []

    def post(base: str) -> None:
        try:
            with httpx.Client(base_url=base, timeout=60) as c:
                answers.append(c.post(f"/terrains/{TERRAIN}/routes", json={"config": "c1"},
                                      headers={"Idempotency-Key": "same-time"}))  # fmt: skip
        except BaseException as exc:  # reported by the assertions below
            answers.append(exc)

    with serve_in_thread(app) as base:
        threads = [threading.Thread(target=post, args=(base,)) for _ in range(4)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    got = [a for a in answers if isinstance(a, httpx.Response)]
    assert len(got) == 4, answers
    assert sorted(a.status_code for a in got) == [200, 200, 200, 201], [a.text for a in got]
    assert len({a.json()["run_id"] for a in got}) == 1
    assert _runs(grid) == before + 1
