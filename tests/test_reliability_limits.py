"""Request body limits (413 with the error body, streamed bodies cut off) and bounded models."""

from __future__ import annotations

import json

import httpx
import psycopg
import pytest
from fastapi.testclient import TestClient

from service.app import create_app
from service.settings import Settings
from tests.support.fuzz import seed_database
from tests.support.reliability import chunked_upload, new_run, serve_in_thread, status_and_body

LIMIT = 64 * 1024
TERRAIN = "limits-grid"


@pytest.fixture(scope="module")
def small_limit(database_url: str) -> Settings:
    seed_database(database_url, TERRAIN)
    return Settings(database_url=database_url, max_body_bytes=LIMIT)  # type: ignore[arg-type]


def _observations(conn: psycopg.Connection, run_id: int) -> int:
    row = conn.execute("SELECT count(*) FROM iia.observation WHERE run_id = %s", (run_id,))
    return int(row.fetchone()[0])  # type: ignore[index]


def _csv(rows: int) -> bytes:
    lines = ["timestamp_ms,x,y,z,vx,vy"] + [f"{i * 250},{i},0,0,4,0" for i in range(rows)]
    return ("\n".join(lines) + "\n").encode()


def test_declared_length_over_the_limit_is_413_before_reading(
    small_limit: Settings, database_url: str
) -> None:
    with TestClient(create_app(small_limit)) as client:
        run_id = new_run(client, TERRAIN)
        body = _csv(20_000)
        assert len(body) > LIMIT
        resp = client.post(
            f"/runs/{run_id}/observations", content=body, headers={"Content-Type": "text/csv"}
        )
        assert resp.status_code == 413
        err = resp.json()["error"]
        assert err["code"] == "payload_too_large" and str(LIMIT) in err["message"]
        big_json = {"config": "c1", "seed": 1, "params": {}, "pad": "x" * LIMIT}
        resp = client.post(f"/terrains/{TERRAIN}/routes", json=big_json)
        assert resp.status_code == 413 and resp.json()["error"]["code"] == "payload_too_large"
        small = _csv(100)
        resp = client.post(
            f"/runs/{run_id}/observations", content=small, headers={"Content-Type": "text/csv"}
        )
        assert resp.status_code == 201, resp.text
    with psycopg.connect(database_url) as conn:
        assert _observations(conn, run_id) == 100


def test_streamed_upload_is_cut_off_while_streaming(
    small_limit: Settings, database_url: str
) -> None:
    app = create_app(small_limit)
    with serve_in_thread(app) as base:
        with httpx.Client(base_url=base) as client:
            run_id = new_run(client, TERRAIN)
        port = int(base.rsplit(":", 1)[1])
        header = b"timestamp_ms,x,y,z,vx,vy\n"
        chunk = header + b"".join(b"%d,1,2,0,4,0\n" % i for i in range(800))  # ~10 KiB
        planned = 200 * 1024 * 1024
        sent, raw = chunked_upload(port, f"/runs/{run_id}/observations", chunk, planned)
        status, body = status_and_body(raw)
        assert status == 413
        assert json.loads(body)["error"]["code"] == "payload_too_large"
        # the server answered long before the 200 MiB were sent: it did not read to the end
        assert sent < 16 * 1024 * 1024, sent
        with httpx.Client(base_url=base) as client:  # the service still serves
            assert client.get("/health").status_code == 200
    with psycopg.connect(database_url) as conn:
        assert _observations(conn, run_id) == 0


@pytest.mark.parametrize(
    ("path", "body"),
    [
        ("/terrains/{t}/routes", {"config": "c1", "params": {"max_segments": 10**6}}),
        ("/terrains/{t}/routes", {"config": "c1", "params": {"td": 1e308}}),
        ("/terrains/{t}/routes", {"config": "c1", "seed": 2**64}),
        ("/terrains/{t}/routes", {"start": {"x": 1e300, "y": 0}, "destination": "g1_1"}),
        ("/terrains/{t}/routes", {"config": "c" * 201}),
        ("/terrains/{t}/runs", {"category": "H1", "notes": "n" * 10_001}),
        ("/terrains/{t}/runs", {"category": "x" * 51}),
        ("/runs/1/follow", {"seed": -1}),
        ("/runs/1/follow", {"speed": 1e300}),
        ("/runs/1/follow", {"dt_ms": 0}),
    ],
)
def test_out_of_range_bodies_are_422(small_limit: Settings, path: str, body: object) -> None:
    with TestClient(create_app(small_limit)) as client:
        resp = client.post(path.format(t=TERRAIN), json=body)
    assert resp.status_code == 422, resp.text
    assert resp.json()["error"]["field"]


@pytest.mark.parametrize(
    "url",
    [
        "/runs?limit=100000",
        "/runs?offset=-1",
        "/runs/0",
        f"/runs/{2**63}",
        "/runs/1/metrics?v_min=inf",
        "/runs/1/metrics?ccd_jitter_deg=181",
        "/stats?" + "&".join(f"terrain=t{i}" for i in range(51)),
        "/stats?terrain=a&confidence=1.5",
    ],
)
def test_out_of_range_queries_are_422(small_limit: Settings, url: str) -> None:
    with TestClient(create_app(small_limit)) as client:
        resp = client.get(url)
    assert resp.status_code == 422, resp.text
    assert resp.json()["error"]["code"] == "invalid_input"


def test_unknown_paths_and_methods_have_the_error_body(small_limit: Settings) -> None:
    with TestClient(create_app(small_limit)) as client:
        resp = client.get("/no/such/thing")
        assert resp.status_code == 404 and resp.json()["error"]["code"] == "not_found"
        resp = client.delete("/terrains")
        assert resp.status_code == 405 and resp.json()["error"]["code"] == "method_not_allowed"
        resp = client.post(
            "/runs/1/follow", content=b"{not json", headers={"Content-Type": "application/json"}
        )
        assert resp.status_code in (400, 422) and resp.json()["error"]["message"]
