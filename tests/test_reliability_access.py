"""Access: API key on every write endpoint, a read-only database role for GETs, CORS off by
default, and no password in any body, log line or CLI output."""

from __future__ import annotations

import logging
import uuid
from collections.abc import Iterator

import psycopg
import pytest
from fastapi.routing import APIRoute
from fastapi.testclient import TestClient
from psycopg import sql
from psycopg.conninfo import make_conninfo
from typer.testing import CliRunner

from service.api.deps import require_api_key
from service.app import create_app
from service.roles import create_readonly_role
from service.settings import Settings
from tests.support.fuzz import seed_database

TERRAIN = "access-grid"
KEY = "k-" + uuid.uuid4().hex


def _csv(y: int) -> bytes:
    """A short trace; `y` makes its content (and so its hash) unique."""
    rows = [(0, 0, 0, 40, 0), (250, 10, 0, 40, 0), (500, 20, 0, 40, 0), (750, 20, 10, 0, 40)]
    lines = [f"{t},{x},{yy + y},0,{vx},{vy}" for t, x, yy, vx, vy in rows]
    return ("timestamp_ms,x,y,z,vx,vy\n" + "\n".join(lines) + "\n").encode()


CSV = _csv(1)


@pytest.fixture(scope="module")
def seeded(database_url: str) -> str:
    seed_database(database_url, TERRAIN)
    return database_url


def _uses_key(route: APIRoute) -> bool:
    stack = list(route.dependant.dependencies)
    while stack:
        dep = stack.pop()
        if dep.call is require_api_key:
            return True
        stack.extend(dep.dependencies)
    return False


def _write_routes() -> list[APIRoute]:
    """Every route of the service's routers whose method is not GET/HEAD."""
    from service.api import routers

    return [
        r
        for router in routers()
        for r in router.routes
        if isinstance(r, APIRoute) and r.methods is not None and r.methods - {"GET", "HEAD"}
    ]


def test_every_write_endpoint_requires_the_api_key() -> None:
    writes = _write_routes()
    assert {r.path for r in writes} >= {
        "/terrains/{name}/routes",
        "/terrains/{name}/runs",
        "/runs/{run_id}/observations",
        "/runs/{run_id}/follow",
    }
    assert [r.path for r in writes if not _uses_key(r)] == []


def test_writes_without_the_key_are_401_and_with_it_pass(seeded: str) -> None:
    keyed = Settings(database_url=seeded, api_key=KEY)  # type: ignore[arg-type]
    bodies = {
        "/terrains/{name}/routes": {"config": "c1", "seed": 3},
        "/terrains/{name}/runs": {"category": "H2"},
    }
    with TestClient(create_app(keyed)) as client:
        for path, body in bodies.items():
            url = path.format(name=TERRAIN)
            for headers in ({}, {"X-API-Key": "wrong"}, {"X-API-Key": KEY[:-1]}):
                resp = client.post(url, json=body, headers=headers)
                assert resp.status_code == 401, (url, headers)
                assert resp.json()["error"]["code"] == "unauthorized"
            assert client.post(url, json=body, headers={"X-API-Key": KEY}).status_code == 201
        run_id = client.post(
            f"/terrains/{TERRAIN}/runs", json={"category": "H2"}, headers={"X-API-Key": KEY}
        ).json()["run_id"]
        obs = f"/runs/{run_id}/observations"
        ctype = {"Content-Type": "text/csv"}
        assert client.post(obs, content=CSV, headers=ctype).status_code == 401
        resp = client.post(obs, content=CSV, headers={**ctype, "X-API-Key": KEY})
        assert resp.status_code == 201, resp.text
        assert client.post(f"/runs/{run_id}/follow", json={}).status_code == 401
        # reads stay open
        assert client.get("/terrains").status_code == 200
        assert client.get(f"/runs/{run_id}").status_code == 200


@pytest.fixture
def reader_url(seeded: str) -> Iterator[str]:
    role, password = f"iia_reader_{uuid.uuid4().hex[:8]}", "rd-" + uuid.uuid4().hex
    with psycopg.connect(seeded) as conn:
        create_readonly_role(conn, role, password)
    yield make_conninfo(seeded, user=role, password=password)
    with psycopg.connect(seeded, autocommit=True) as conn:
        conn.execute(sql.SQL("DROP OWNED BY {}").format(sql.Identifier(role)))
        conn.execute(sql.SQL("DROP ROLE {}").format(sql.Identifier(role)))


def test_get_endpoints_run_with_a_read_only_role(seeded: str, reader_url: str) -> None:
    with TestClient(create_app(Settings(database_url=seeded))) as writer:  # type: ignore[arg-type]
        run_id = writer.post(f"/terrains/{TERRAIN}/runs", json={"category": "H3"}).json()["run_id"]
        resp = writer.post(
            f"/runs/{run_id}/observations", content=_csv(2), headers={"Content-Type": "text/csv"}
        )
        assert resp.status_code == 201, resp.text
    reader = Settings(database_url=reader_url)  # type: ignore[arg-type]
    with TestClient(create_app(reader)) as client:
        for url in (
            "/ready",
            "/terrains",
            f"/terrains/{TERRAIN}",
            "/runs?limit=5",
            f"/runs/{run_id}",
            f"/runs/{run_id}/metrics",
            f"/terrains/{TERRAIN}/metrics",
            f"/stats?terrain={TERRAIN}",
            "/bands?profile=published",
            f"/runs/{run_id}/assessment",
            f"/stats/classification?terrain={TERRAIN}",
        ):
            resp = client.get(url)
            assert resp.status_code == 200, (url, resp.text)
        resp = client.post(f"/terrains/{TERRAIN}/routes", json={"config": "c1", "seed": 1})
        assert resp.status_code == 403, resp.text
        assert resp.json()["error"]["code"] == "forbidden"
        resp = client.post(f"/terrains/{TERRAIN}/runs", json={"category": "H1"})
        assert resp.status_code == 403
    with psycopg.connect(reader_url) as conn:
        with pytest.raises(psycopg.errors.ReadOnlySqlTransaction):
            conn.execute("CREATE TABLE iia.reader_made (x int)")


def test_cors_is_off_unless_configured(seeded: str) -> None:
    preflight = {
        "Origin": "https://evil.example",
        "Access-Control-Request-Method": "POST",
    }
    with TestClient(create_app(Settings(database_url=seeded))) as client:  # type: ignore[arg-type]
        resp = client.get("/terrains", headers={"Origin": "https://evil.example"})
        assert "access-control-allow-origin" not in resp.headers
        resp = client.options(f"/terrains/{TERRAIN}/routes", headers=preflight)
        assert "access-control-allow-origin" not in resp.headers
    allowed = Settings(database_url=seeded, cors_origins=["https://app.example"])  # type: ignore[arg-type]
    with TestClient(create_app(allowed)) as client:
        resp = client.get("/terrains", headers={"Origin": "https://app.example"})
        assert resp.headers["access-control-allow-origin"] == "https://app.example"
        resp = client.get("/terrains", headers={"Origin": "https://evil.example"})
        assert "access-control-allow-origin" not in resp.headers


def test_no_password_in_bodies_logs_or_cli_output(
    seeded: str,
    caplog: pytest.LogCaptureFixture,
    capfd: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    secret = "Pw-" + uuid.uuid4().hex
    wrong_password = make_conninfo(seeded, password=secret)
    closed_port = f"postgresql://iia:{secret}@127.0.0.1:1/nowhere"
    caplog.set_level(logging.DEBUG)
    bodies = []
    for url in (wrong_password, closed_port):
        s = Settings(database_url=url, pool_timeout_s=1.0)  # type: ignore[arg-type]
        with TestClient(create_app(s), raise_server_exceptions=False) as client:
            for resp in (
                client.get("/ready"),
                client.get("/terrains"),
                client.post(f"/terrains/{TERRAIN}/routes", json={"config": "c1"}),
            ):
                assert resp.status_code == 503, resp.text
                assert resp.headers["retry-after"]
                bodies.append(resp.text)
    from service.cli.main import app as cli

    monkeypatch.setenv("IIA_DATABASE_URL", wrong_password)
    result = CliRunner().invoke(cli, ["migrate"])
    assert result.exit_code != 0
    out, err = capfd.readouterr()
    everything = "\n".join([*bodies, caplog.text, out, err, result.output])
    assert "database is unavailable" in everything or "unavailable" in everything
    assert secret not in everything
