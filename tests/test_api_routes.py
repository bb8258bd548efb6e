"""POST /terrains/{name}/routes, GET /runs, GET /runs/{id} through the real app, their errors,
and the `iia route` / `iia serve` commands."""

from __future__ import annotations

import json
import math
import os
import socket
import subprocess
import time
from pathlib import Path

import httpx
import psycopg
import pytest
from fastapi.testclient import TestClient
from pyproj import Transformer

from service.app import create_app
from service.settings import Settings
from tests.support.graphs import Grid, ensure_grid

ROOT = Path(__file__).resolve().parent.parent
GEO_ORIGIN = (565_000.0, 5_933_000.0)  # EPSG:32632, Hamburg


@pytest.fixture(scope="module")
def grid(database_url: str) -> Grid:
    g = ensure_grid(database_url, "api_grid", 20, 16)
    with psycopg.connect(database_url) as conn:
        conn.execute(
            "INSERT INTO iia.route_config (terrain_id, name, start_id, dest_id)"
            " SELECT %s, 'corner-to-corner', a.id, b.id FROM iia.navpoint a, iia.navpoint b"
            " WHERE a.terrain_id = %s AND b.terrain_id = %s AND a.ext_id = 'g0_0'"
            "   AND b.ext_id = 'g19_15' ON CONFLICT DO NOTHING",
            (g.id, g.id, g.id),
        )
    return g


@pytest.fixture(scope="module")
def geo_grid(database_url: str) -> Grid:
    return ensure_grid(
        database_url, "api_geo", 12, 12, spacing=10.0, unit_m=1.0, srid=32632, origin=GEO_ORIGIN
    )


@pytest.fixture(scope="module")
def split_grid(database_url: str) -> Grid:
    wall = "POLYGON((1100 -100, 1300 -100, 1300 1100, 1100 1100, 1100 -100))"
    return ensure_grid(database_url, "api_split", 12, 6, obstacles=[wall])


def _post(client: TestClient, terrain: str, body: dict[str, object]) -> httpx.Response:
    # starlette types TestClient against httpx2, so mypy sees its methods as untyped
    resp: httpx.Response = client.post(f"/terrains/{terrain}/routes", json=body)
    return resp


def test_post_route_stores_a_run_that_get_returns(client: TestClient, grid: Grid) -> None:
    r = _post(client, grid.name, {"start": "g1_1", "destination": "g18_14", "seed": 5})
    assert r.status_code == 201, r.text
    route = r.json()
    for key in (
        "run_id",
        "navpoints",
        "path",
        "length",
        "straight_line_distance",
        "segments",
        "timings",
        "seed",
    ):
        assert key in route
    assert route["navpoints"][0] == "g1_1" and route["navpoints"][-1] == "g18_14"
    assert route["straight_line_distance"] == pytest.approx(math.hypot(17 * 200, 13 * 200))
    assert route["path"]["type"] == "LineString"
    assert len(route["path"]["coordinates"]) == len(route["navpoints"])
    assert route["path"]["coordinates"][0] == [200.0, 200.0, 0.0]
    assert route["length"] == pytest.approx(200.0 * (len(route["navpoints"]) - 1))
    assert route["path_wgs84"] is None
    assert route["timings"]["total_ms"] >= route["timings"]["planning_ms"] > 0
    stored = client.get(f"/runs/{route['run_id']}")
    assert stored.status_code == 200
    got = stored.json()
    for key in ("navpoints", "segments", "path", "length", "seed", "params", "category"):
        assert got[key] == route[key]
    listed = client.get("/runs", params={"terrain": grid.name, "category": "IIA"}).json()
    assert route["run_id"] in [x["run_id"] for x in listed]
    assert all(x["category"] == "IIA" for x in listed)


def test_route_by_configuration_and_by_coordinates(client: TestClient, grid: Grid) -> None:
    r = _post(client, grid.name, {"config": "corner-to-corner", "algorithm": "astar"})
    assert r.status_code == 201, r.text
    assert r.json()["route_config"] == "corner-to-corner" and r.json()["category"] == "BOT"
    r = _post(
        client,
        grid.name,
        {"start": {"x": 630.0, "y": 790.0}, "destination": {"x": 3000.0, "y": 2000.0}, "seed": 1},
    )
    assert r.status_code == 201, r.text
    route = r.json()
    assert route["navpoints"][0] == "g3_4"  # nearest to (630, 790): (600, 800)
    snap = route["params"]["snap"]
    assert snap["start"]["distance"] == pytest.approx(math.hypot(30, 10))
    assert snap["destination"]["navpoint"] == "g15_10"
    assert snap["destination"]["distance"] == pytest.approx(0.0)


def test_georeferenced_terrain_answers_wgs84_too(client: TestClient, geo_grid: Grid) -> None:
    r = _post(client, geo_grid.name, {"start": "g0_0", "destination": "g11_11", "seed": 2})
    assert r.status_code == 201, r.text
    route = r.json()
    assert route["params"]["td"] == pytest.approx(85.725)  # the UT2004 default in metres
    to_wgs = Transformer.from_crs(32632, 4326, always_xy=True)
    for (x, y, _), (lon, lat, *_) in zip(
        route["path"]["coordinates"], route["path_wgs84"]["coordinates"], strict=True
    ):
        elon, elat = to_wgs.transform(x, y)
        assert (lon, lat) == pytest.approx((elon, elat), abs=1e-7)


@pytest.mark.parametrize(
    ("body", "field"),
    [
        ({"start": "g0_0", "destination": "g5_5", "params": {"td": -1}}, "params.td"),
        ({"start": "g0_0", "destination": "g5_5", "params": {"rl": -5}}, "params.rl"),
        ({"start": "g0_0", "destination": "g5_5", "params": {"fov_deg": 400}}, "params.fov_deg"),
        ({"start": "g0_0", "destination": "g5_5", "params": {"fov_deg": -1}}, "params.fov_deg"),
        ({"start": "g0_0", "destination": "g0_0"}, "destination"),
        ({"start": {"x": "east", "y": 1}, "destination": "g5_5"}, "start"),
        ({"start": {"x": 1.0}, "destination": "g5_5"}, "start"),
        ({"start": "g0_0", "destination": "g5_5", "seed": -3}, "seed"),
        ({"start": "g0_0", "destination": "g5_5", "algorithm": "dijkstra"}, "algorithm"),
    ],
)
def test_invalid_requests_are_422_naming_the_field(
    client: TestClient, grid: Grid, body: dict[str, object], field: str
) -> None:
    r = _post(client, grid.name, body)
    assert r.status_code == 422, r.text
    err = r.json()["error"]
    assert err["code"] == "invalid_input" and err["field"].startswith(field), err
    assert err["message"]


def test_snapping_onto_the_start_is_422(client: TestClient, grid: Grid) -> None:
    r = _post(client, grid.name, {"start": "g2_2", "destination": {"x": 410.0, "y": 390.0}})
    assert r.status_code == 422
    assert r.json()["error"]["field"] == "destination"
    assert "same navpoint" in r.json()["error"]["message"]


def test_unknown_things_are_404(client: TestClient, grid: Grid) -> None:
    r = _post(client, "no-such-terrain", {"start": "g0_0", "destination": "g5_5"})
    assert r.status_code == 404 and "no-such-terrain" in r.json()["error"]["message"]
    r = _post(client, grid.name, {"start": "g0_0", "destination": "nowhere"})
    assert r.status_code == 404 and r.json()["error"]["field"] == "destination"
    r = _post(client, grid.name, {"config": "no-such-config"})
    assert r.status_code == 404 and r.json()["error"]["field"] == "config"
    assert client.get("/runs/999999999").status_code == 404
    assert client.get("/runs", params={"terrain": "no-such-terrain"}).status_code == 404
    assert client.get("/runs", params={"limit": 5000}).status_code == 422


def test_disconnected_ends_are_422_not_connected(client: TestClient, split_grid: Grid) -> None:
    r = _post(client, split_grid.name, {"start": "g0_0", "destination": "g11_5"})
    assert r.status_code == 422
    err = r.json()["error"]
    assert err["code"] == "not_connected" and "not connected" in err["message"]


def test_database_unreachable_is_503(grid: Grid) -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]  # nothing listens there once the socket closes
    bad = Settings(
        database_url=f"postgresql://x:y@127.0.0.1:{port}/none",  # type: ignore[arg-type]
        pool_timeout_s=0.5,
    )
    with TestClient(create_app(bad)) as c:
        r = _post(c, grid.name, {"start": "g0_0", "destination": "g5_5"})
    assert r.status_code == 503 and r.headers["Retry-After"]
    assert r.json()["error"]["code"] == "unavailable" and "retry" in r.json()["error"]["message"]
    assert "psycopg" not in r.text and "127.0.0.1" not in r.text


def test_statement_timeout_is_503(database_url: str, grid: Grid) -> None:
    slow = Settings(database_url=database_url, statement_timeout_ms=100)  # type: ignore[arg-type]
    with psycopg.connect(database_url) as conn:  # hold a lock the route's INSERT waits for
        conn.execute("LOCK TABLE iia.run IN ACCESS EXCLUSIVE MODE")
        with TestClient(create_app(slow)) as c:
            r = _post(c, grid.name, {"start": "g0_0", "destination": "g5_5", "algorithm": "astar"})
        conn.rollback()
    assert r.status_code == 503, r.text
    assert r.json()["error"]["code"] == "unavailable"


def _cli(*args: str, env: dict[str, str]) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [str(ROOT / ".venv/bin/iia"), *args],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
        check=False,
    )


def test_cli_route_json(database_url: str, grid: Grid) -> None:
    env = {**os.environ, "IIA_DATABASE_URL": database_url}
    common = ("--algorithm", "iia", "--seed", "9", "--fov-deg", "90", "--json")
    res = _cli(
        "route", "--terrain", grid.name, "--from", "g0_0", "--to", "g19_15", *common, env=env
    )
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    for key in ("run_id", "navpoints", "length", "straight_line_distance", "segments", "seed"):
        assert key in out
    assert out["seed"] == 9 and out["params"]["fov_deg"] == 90
    again = _cli("route", "--terrain", grid.name, "--config", "corner-to-corner", *common, env=env)
    assert json.loads(again.stdout)["navpoints"] == out["navpoints"]
    bad = _cli(
        "route", "--terrain", grid.name, "--from", "g0_0", "--to", "g1_1", "--td", "-4", env=env
    )
    assert bad.returncode == 2 and "params.td" in bad.stderr
    ends = ("--from", "g0_0", "--to", "g19_15")
    by_distance = _cli(
        "route", "--terrain", grid.name, *ends, *common, "--td-check", "distance", env=env
    )
    assert by_distance.returncode == 0, by_distance.stderr
    assert json.loads(by_distance.stdout)["params"]["td_check"] == "distance"
    assert out["params"]["td_check"] == "sight"
    final = _cli("route", "--terrain", grid.name, *ends, *common, "--no-candidate", "final",
                 "--max-widenings", "3", env=env)  # fmt: skip
    assert final.returncode == 0, final.stderr
    got = json.loads(final.stdout)["params"]
    assert (got["no_candidate"], got["max_widenings"]) == ("final", 3)
    assert (out["params"]["no_candidate"], out["params"]["max_widenings"]) == ("widen", 20)
    wrong = _cli("route", "--terrain", grid.name, *ends, "--td-check", "seen", env=env)
    assert wrong.returncode == 2 and "params.td_check" in wrong.stderr


def test_cli_serve_answers_http(database_url: str) -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    env = {**os.environ, "IIA_DATABASE_URL": database_url}
    proc = subprocess.Popen(
        [str(ROOT / ".venv/bin/iia"), "serve", "--port", str(port)],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + 30
        while True:
            try:
                r = httpx.get(f"http://127.0.0.1:{port}/ready", timeout=2)
                break
            except httpx.TransportError:
                assert time.monotonic() < deadline, "iia serve did not come up"
                time.sleep(0.2)
        assert r.status_code == 200
        assert httpx.get(f"http://127.0.0.1:{port}/docs", timeout=5).status_code == 200
    finally:
        proc.terminate()
        proc.wait(timeout=10)
