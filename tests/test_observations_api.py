"""HTTP: create a run, stream its observations (CSV / NDJSON), follow, metrics."""

from __future__ import annotations

import json

import psycopg
import pytest
from fastapi.testclient import TestClient

from tests.conftest import DISSERTATION
from tests.support.terrains import insert_terrain

SAMPLE = (DISSERTATION / "sample_trace.csv").read_bytes()


@pytest.fixture
def terrain(database_url: str) -> str:
    with psycopg.connect(database_url) as c:
        return insert_terrain(c, prefix="api")[1]


def new_run(client: TestClient, terrain: str) -> int:
    res = client.post(f"/terrains/{terrain}/runs", json={"category": "H3", "subject": "p1"})
    assert res.status_code == 201, res.text
    return int(res.json()["run_id"])


def test_post_csv_then_metrics_then_409(client: TestClient, terrain: str) -> None:
    rid = new_run(client, terrain)
    res = client.post(
        f"/runs/{rid}/observations", content=SAMPLE, headers={"Content-Type": "text/csv"}
    )
    assert res.status_code == 201, res.text
    assert res.json()["observations"] == 8
    m = client.get(f"/runs/{rid}/metrics").json()
    assert m["n_observations"] == 8 and m["category"] == "H3" and m["cd"] > 0.99
    again = client.post(
        f"/runs/{rid}/observations", content=SAMPLE, headers={"Content-Type": "text/csv"}
    )
    assert again.status_code == 409
    other = new_run(client, terrain)
    dup = client.post(
        f"/runs/{other}/observations", content=SAMPLE, headers={"Content-Type": "text/csv"}
    )
    assert dup.status_code == 409 and str(rid) in dup.json()["error"]["message"]


def test_bad_body_is_422_and_stores_nothing(client: TestClient, terrain: str) -> None:
    rid = new_run(client, terrain)
    body = b"timestamp_ms,x,y,z,vx,vy\n0,0,0,0,1,0\n250,1,0,0,1,0\n200,2,0,0,1,0\n"
    res = client.post(
        f"/runs/{rid}/observations", content=body, headers={"Content-Type": "text/csv"}
    )
    assert res.status_code == 422
    err = res.json()["error"]
    assert err["line"] == 4 and "backwards" in err["message"]
    assert client.get(f"/runs/{rid}/metrics").status_code == 404
    nd = b"".join(
        json.dumps({"timestamp_ms": 250 * i, "x": i, "y": 0, "z": 0, "vx": 4, "vy": 0}).encode()
        + b"\n"
        for i in range(5)
    )
    res = client.post(
        f"/runs/{rid}/observations", content=nd, headers={"Content-Type": "application/x-ndjson"}
    )
    assert res.status_code == 201 and res.json()["observations"] == 5
    assert client.get(f"/runs/{rid}/metrics").json()["cd"] == pytest.approx(1.0)


def test_unknown_run_terrain_and_type(client: TestClient, terrain: str) -> None:
    res = client.post(
        "/runs/999999999/observations", content=SAMPLE, headers={"Content-Type": "text/csv"}
    )
    assert res.status_code == 404
    assert client.post("/terrains/nope/runs", json={"category": "H1"}).status_code == 404
    rid = new_run(client, terrain)
    res = client.post(
        f"/runs/{rid}/observations", content=SAMPLE, headers={"Content-Type": "application/json"}
    )
    assert res.status_code == 422
    assert client.post(f"/runs/{rid}/follow", json={}).status_code == 422  # nothing planned
    spec = client.get("/openapi.json").json()
    assert (
        "text/csv" in spec["paths"]["/runs/{run_id}/observations"]["post"]["requestBody"]["content"]
    )
