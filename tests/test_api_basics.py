"""Health, readiness, terrains and the error body, through the real app and database."""

from __future__ import annotations

import psycopg
import pytest
from fastapi.testclient import TestClient
from typer.testing import CliRunner

from service.app import create_app
from service.cli.main import app as cli
from service.settings import Settings
from tests.support.terrains import insert_terrain


def _make_terrain(url: str, name: str) -> None:
    with psycopg.connect(url) as conn:
        tid, _ = insert_terrain(conn, name, unit_m=1.0, source="test")
        ids = []
        for i, (x, y) in enumerate([(0, 0), (10, 0), (10, 10), (50, 50)]):
            row = conn.execute(
                "INSERT INTO iia.navpoint (terrain_id, ext_id, geom)"
                " VALUES (%s, %s, ST_MakePoint(%s, %s, 0)) RETURNING id",
                (tid, f"n{i}", x, y),
            ).fetchone()
            ids.append(row[0])  # type: ignore[index]
        for a, b in [(0, 1), (1, 2)]:
            conn.execute(
                "INSERT INTO iia.reachspec (terrain_id, source, target, length, geom)"
                " SELECT %s, a.id, b.id, ST_3DDistance(a.geom, b.geom), ST_MakeLine(a.geom, b.geom)"
                " FROM iia.navpoint a, iia.navpoint b WHERE a.id = %s AND b.id = %s",
                (tid, ids[a], ids[b]),
            )


def test_health_ready_and_terrains(settings: Settings, database_url: str) -> None:
    _make_terrain(database_url, "basics 'quoted'; name")
    with TestClient(create_app(settings)) as client:
        assert client.get("/health").json() == {"status": "ok"}
        ready = client.get("/ready").json()
        assert ready["status"] == "ready" and ready["schema_version"] >= 1
        names = [t["name"] for t in client.get("/terrains").json()]
        assert "basics 'quoted'; name" in names
        info = client.get("/terrains/basics 'quoted'; name").json()
        assert info["navpoints"] == 4 and info["reachspecs"] == 2
        # three navpoints joined by two reachspecs, one isolated navpoint
        assert info["components"] == 2 and info["largest_component"] == 3
        assert info["extent"] == [0.0, 0.0, 50.0, 50.0]
        missing = client.get("/terrains/nowhere")
        assert missing.status_code == 404
        assert missing.json()["error"]["code"] == "not_found"
        assert "nowhere" in missing.json()["error"]["message"]


def test_ready_is_503_when_the_database_is_unreachable() -> None:
    dead = Settings(database_url="postgresql://x:y@127.0.0.1:1/none", pool_timeout_s=0.5)  # type: ignore[arg-type]
    with TestClient(create_app(dead)) as client:
        resp = client.get("/ready")
        assert resp.status_code == 503
        assert resp.headers["Retry-After"]
        body = resp.json()["error"]
        assert body["code"] == "unavailable" and "127.0.0.1" not in body["message"]


def test_cli_terrain_show_json(database_url: str) -> None:
    _make_terrain(database_url, "cli-terrain")
    result = CliRunner().invoke(cli, ["terrain", "show", "cli-terrain", "--json"])
    assert result.exit_code == 0, result.output
    import json

    info = json.loads(result.stdout)
    for key in ("navpoints", "reachspecs", "obstacles", "components", "extent", "unit_m"):
        assert key in info
    assert info["navpoints"] == 4 and info["unit_m"] == 1.0
    missing = CliRunner().invoke(cli, ["terrain", "show", "nope"])
    assert missing.exit_code == 2 and "no terrain named" in missing.output


def test_an_empty_variable_means_unset(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("IIA_API_KEY", "")
    assert Settings().api_key is None
    monkeypatch.setenv("IIA_API_KEY", "k3y")
    key = Settings().api_key
    assert key is not None and key.get_secret_value() == "k3y"
