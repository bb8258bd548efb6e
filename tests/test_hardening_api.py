"""Hostile HTTP requests of the adversarial test (issue 19): each failed before its fix.

D1 deep free JSON in a profile, D2 non-ASCII API keys, D4 many keys, D13 a path that is not
UTF-8, D16 a dead database, D17 keep-alive after a 500, D18 unparsable JSON, and the two
messages of issue 13 (malformed JSON, a missing body)."""

from __future__ import annotations

import json
import socket
import time
from collections.abc import Iterator

import psycopg
import pytest
from fastapi.testclient import TestClient
from psycopg.types.json import Jsonb

from service.app import create_app
from service.localdb import free_port
from service.settings import Settings
from tests.support.fuzz import seed_database
from tests.support.hardening import deep, raw_request
from tests.support.reliability import serve_in_thread

TERRAIN = "harden-grid"
KEY = "s3cret-Key_12"


@pytest.fixture(scope="module")
def grid(database_url: str) -> str:
    seed_database(database_url, TERRAIN)
    return database_url


@pytest.fixture
def client(grid: str) -> Iterator[TestClient]:
    app = create_app(Settings(database_url=grid))  # type: ignore[arg-type]
    with TestClient(app, raise_server_exceptions=False) as c:
        yield c


@pytest.fixture(scope="module")
def keyed_base(grid: str) -> Iterator[str]:
    app = create_app(Settings(database_url=grid, api_key=KEY))  # type: ignore[arg-type]
    with serve_in_thread(app) as base:
        yield base


# --- D1: free-form JSON (a profile's fit) --------------------------------------------------


def test_deep_fit_is_refused_and_nothing_is_stored(client: TestClient, grid: str) -> None:
    body = '{"params": {}, "fit": ' + deep(255) + "}"
    resp = client.put(
        "/profiles/deep-fit", content=body, headers={"Content-Type": "application/json"}
    )
    assert resp.status_code == 422, resp.text
    err = resp.json()["error"]
    assert "nested deeper than" in err["message"] and err["field"].startswith("fit")
    with psycopg.connect(grid) as conn:
        assert conn.execute("SELECT count(*) FROM iia.param_profile WHERE name = 'deep-fit'"
                            ).fetchone() == (0,)  # fmt: skip
    assert client.get("/profiles").status_code == 200


def test_large_fit_is_refused(client: TestClient) -> None:
    resp = client.put("/profiles/big-fit", json={"params": {}, "fit": {"x": "y" * 300_000}})
    assert resp.status_code == 422 and "bytes as JSON" in resp.json()["error"]["message"]
    resp = client.put("/profiles/ok-fit", json={"params": {}, "fit": {"a": {"b": [1, 2.5]}}})
    assert resp.status_code == 200 and resp.json()["fit"] == {"a": {"b": [1, 2.5]}}


def test_a_stored_unservable_fit_does_not_break_the_listing(client: TestClient, grid: str) -> None:
    with psycopg.connect(grid) as conn:
        conn.execute(
            "INSERT INTO iia.param_profile (name, params, fit) VALUES ('legacy-deep', '{}', %s)"
            " ON CONFLICT (name) DO UPDATE SET fit = EXCLUDED.fit",
            (Jsonb(json.loads(deep(300))),),
        )
    resp = client.get("/profiles")
    assert resp.status_code == 200, resp.text
    [legacy] = [p for p in resp.json() if p["name"] == "legacy-deep"]
    assert legacy["fit"] is None and "nested deeper" in legacy["unreadable"]["fit"]
    assert client.get("/profiles/legacy-deep").status_code == 200


# --- D2: API keys compared as bytes --------------------------------------------------------


@pytest.mark.parametrize("value", ["s3cret-Key_12é".encode(), b"\xff\xfe", KEY.encode() + b"\x80"])
@pytest.mark.parametrize(
    ("method", "path"),
    [
        ("POST", f"/terrains/{TERRAIN}/routes"),
        ("POST", f"/terrains/{TERRAIN}/runs"),
        ("POST", "/runs/1/observations"),
        ("POST", "/runs/1/follow"),
        ("PUT", "/profiles/p"),
        ("DELETE", "/profiles/p"),
    ],
)
def test_non_ascii_api_keys_are_401(keyed_base: str, value: bytes, method: str, path: str) -> None:
    port = int(keyed_base.rsplit(":", 1)[1])
    with socket.create_connection(("127.0.0.1", port), timeout=30) as sock:
        headers = {"X-API-Key": value, "Content-Type": b"application/json"}
        status, _, body = raw_request(sock, method, path, headers, b"{}")
    assert status == 401, body
    assert json.loads(body)["error"]["code"] == "unauthorized"


def test_a_non_ascii_configured_key_matches_its_utf8_bytes(grid: str) -> None:
    key = "clé-ünïcode"
    app = create_app(Settings(database_url=grid, api_key=key))  # type: ignore[arg-type]
    with serve_in_thread(app) as base:
        port = int(base.rsplit(":", 1)[1])
        with socket.create_connection(("127.0.0.1", port), timeout=30) as sock:
            ok = {"X-API-Key": key.encode(), "Content-Type": b"application/json"}
            status, _, body = raw_request(sock, "PUT", "/profiles/utf8-key", ok, b'{"params": {}}')
            assert status == 200, body
            bad = {"X-API-Key": key.encode("latin-1"), "Content-Type": b"application/json"}
            status, _, _ = raw_request(sock, "PUT", "/profiles/utf8-key", bad, b'{"params": {}}')
            assert status == 401


# --- D4: many keys: rejected early, bounded error bodies ------------------------------------


def test_many_unknown_keys_are_rejected_early_with_a_small_body(client: TestClient) -> None:
    params = {f"k{i}": 1 for i in range(300_000)}  # about 4 MB
    body = json.dumps({"config": "c1", "params": params}).encode()
    resp = client.post(f"/terrains/{TERRAIN}/routes", content=body,
                       headers={"Content-Type": "application/json"})  # fmt: skip
    assert resp.status_code == 413 and len(resp.content) < 1000
    params = {f"k{i}": 1 for i in range(50_000)}  # under the size limit, over the key limit
    resp = client.post(f"/terrains/{TERRAIN}/routes", json={"config": "c1", "params": params})
    assert resp.status_code == 422 and len(resp.content) < 1000, resp.text[:300]
    err = resp.json()["error"]
    assert err["field"] == "params" and "50000 keys; at most 1000" in err["message"]


def test_a_422_lists_the_first_problems_and_counts_all(client: TestClient) -> None:
    params = {f"k{i}": 1 for i in range(900)}
    resp = client.post(f"/terrains/{TERRAIN}/routes", json={"config": "c1", "params": params})
    assert resp.status_code == 422
    err = resp.json()["error"]
    assert err["problem_count"] == 900 and len(err["problems"]) == 20
    assert "and 899 more problems" in err["message"]
    assert len(resp.content) < 5000


# --- D18 and issue 13: unparsable JSON, a missing body, a wrong content type ----------------


@pytest.mark.parametrize(
    ("text", "line", "column", "reason"),
    [
        ('{"config": "c1",\n  "seed": 1,,\n}', 2, 13, "Expecting property name"),
        ("{not json", 1, 2, "Expecting property name"),
        ('{"config": "c1"} trailing', 1, 18, "extra data"),
        ('{"seed": NaN}', 1, 10, "NaN is not a JSON number"),
        ('{"seed": 1e999}', 1, 10, "beyond the range of a double"),
        ('{"seed": ' + "9" * 5000 + "}", 1, 10, "longer than 100 characters"),
        ("[" * 100_000, 1, 1, "nested deeper"),
    ],
)
def test_unparsable_json_is_400_with_line_and_column(
    client: TestClient, text: str, line: int, column: int, reason: str
) -> None:
    resp = client.post(f"/terrains/{TERRAIN}/routes", content=text.encode(),
                       headers={"Content-Type": "application/json"})  # fmt: skip
    assert resp.status_code == 400, resp.text
    err = resp.json()["error"]
    assert err["code"] == "invalid_json"
    assert (err["line"], err["column"]) == (line, column), err
    assert f"line {line}, column {column}" in err["message"] and reason in err["message"]
    assert "field" not in err


def test_invalid_utf8_in_a_body_is_400(client: TestClient) -> None:
    resp = client.put("/profiles/x", content=b'{"description": "caf\xe9"}',
                      headers={"Content-Type": "application/json"})  # fmt: skip
    assert resp.status_code == 400 and "not UTF-8" in resp.json()["error"]["message"]


def test_a_lone_surrogate_is_422_not_500(client: TestClient) -> None:
    resp = client.put("/profiles/sur", content=b'{"params": {}, "description": "\\ud800"}',
                      headers={"Content-Type": "application/json"})  # fmt: skip
    assert resp.status_code == 422, resp.text
    assert resp.json()["error"]["field"] == "description"


@pytest.mark.parametrize("headers", [{}, {"Content-Type": "application/json"}])
def test_a_missing_body_says_so(client: TestClient, headers: dict[str, str]) -> None:
    resp = client.post(f"/terrains/{TERRAIN}/routes", headers=headers)
    assert resp.status_code == 422
    err = resp.json()["error"]
    assert err["field"] == "body" and "body is missing" in err["message"]
    assert "JSON object" in err["message"]


def test_a_wrong_content_type_is_415(client: TestClient) -> None:
    resp = client.post(f"/terrains/{TERRAIN}/routes", content=b'{"config": "c1"}',
                       headers={"Content-Type": "text/plain"})  # fmt: skip
    assert resp.status_code == 415
    assert "application/json" in resp.json()["error"]["message"]


def test_an_optional_body_may_be_empty(client: TestClient) -> None:
    resp = client.post("/runs/999999/follow")
    assert resp.status_code == 404, resp.text


# --- D13: a path that is not UTF-8 ---------------------------------------------------------


def test_a_path_that_is_not_utf8_is_400_and_creates_nothing(client: TestClient, grid: str) -> None:
    resp = client.put("/profiles/%FF", json={"params": {}})
    assert resp.status_code == 400, resp.text
    assert "0xff" in resp.json()["error"]["message"]
    assert client.get("/runs?category=%C3%28").status_code == 400
    with psycopg.connect(grid) as conn:
        assert conn.execute("SELECT count(*) FROM iia.param_profile WHERE name = %s",
                            ("\ufffd",)).fetchone() == (0,)  # fmt: skip
    assert client.get("/profiles/caf%C3%A9").status_code == 404  # UTF-8: a name


# --- D16: a dead database is not "at capacity" ---------------------------------------------


def test_a_dead_database_says_unavailable_not_at_capacity() -> None:
    url = f"postgresql://nobody:x@127.0.0.1:{free_port()}/nothing"
    settings = Settings(database_url=url, pool_timeout_s=1.0)  # type: ignore[arg-type]
    with TestClient(create_app(settings), raise_server_exceptions=False) as client:
        for path in ("/terrains", "/ready"):
            t0 = time.monotonic()
            resp = client.get(path)
            assert resp.status_code == 503, resp.text
            message = resp.json()["error"]["message"]
            assert "database is unavailable" in message and "capacity" not in message
            assert time.monotonic() - t0 < 10
        assert client.get("/health").status_code == 200


def test_an_exhausted_pool_makes_ready_503(grid: str) -> None:
    settings = Settings(database_url=grid, pool_min_size=1, pool_max_size=1)  # type: ignore[arg-type]
    app = create_app(settings)
    with TestClient(app) as client:
        assert client.get("/ready").status_code == 200
        with app.state.pool.connection():
            resp = client.get("/ready")
            assert resp.status_code == 503
            assert "pool is exhausted" in resp.json()["error"]["message"]
            resp = client.get("/terrains")
            assert resp.status_code == 503 and "capacity" in resp.json()["error"]["message"]
        assert client.get("/ready").status_code == 200


# --- D17: a 500 keeps the keep-alive connection ---------------------------------------------


def test_keep_alive_survives_a_500(grid: str) -> None:
    app = create_app(Settings(database_url=grid))  # type: ignore[arg-type]

    def boom() -> None:
        raise RuntimeError("a bug")

    app.add_api_route("/boom", boom)
    with serve_in_thread(app) as base:
        port = int(base.rsplit(":", 1)[1])
        with socket.create_connection(("127.0.0.1", port), timeout=30) as sock:
            status, _, body = raw_request(sock, "GET", "/boom", {})
            assert status == 500 and json.loads(body)["error"]["code"] == "internal"
            assert b"a bug" not in body
            status, _, _ = raw_request(sock, "GET", "/health", {})
            assert status == 200
