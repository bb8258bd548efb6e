"""Parameter profiles over HTTP and the CLI, and route requests that name one."""

from __future__ import annotations

import json

import psycopg
import pytest
from fastapi.testclient import TestClient
from typer.testing import CliRunner

from service.app import create_app
from service.cli.main import app as cli
from service.settings import Settings
from tests.support.graphs import Grid, ensure_grid

A, B = Grid.ext(1, 1), Grid.ext(18, 14)
PARAMS = {"fov_deg": 70.0, "goal_weight": 0.6, "td": 900.0, "rl": 700.0, "inc": 250.0}


@pytest.fixture(scope="module")
def grid(database_url: str) -> Grid:
    return ensure_grid(database_url, "profile_grid", 20, 16)


def _route(client: TestClient, body: dict[str, object]) -> dict[str, object]:
    r = client.post("/terrains/profile_grid/routes", json=body)
    assert r.status_code == 201, r.text
    out: dict[str, object] = r.json()
    return out


def test_save_list_show_delete_over_http(client: TestClient, grid: Grid) -> None:
    r = client.put(
        "/profiles/http-a", json={"params": PARAMS, "terrain": grid.name, "description": "x"}
    )
    assert r.status_code == 200, r.text
    assert r.json()["params"] == PARAMS and r.json()["terrain"] == grid.name
    assert client.put("/profiles/http-global", json={"params": {"fov_deg": 90}}).status_code == 200
    names = [p["name"] for p in client.get("/profiles").json()]
    assert {"http-a", "http-global"} <= set(names) and names == sorted(names)
    shown = client.get("/profiles/http-a").json()
    assert shown["description"] == "x" and shown["fit"] is None
    # replacing keeps one row
    client.put("/profiles/http-a", json={"params": {"fov_deg": 50}, "terrain": grid.name})
    assert client.get("/profiles/http-a").json()["params"] == {"fov_deg": 50}
    assert client.delete("/profiles/http-a").status_code == 204
    assert client.get("/profiles/http-a").status_code == 404
    assert client.delete("/profiles/http-a").status_code == 404
    assert client.delete("/profiles/http-global").status_code == 204


def test_invalid_profiles_are_rejected(client: TestClient, grid: Grid) -> None:
    bad = client.put("/profiles/bad", json={"params": {"fov_deg": -3}})
    assert bad.status_code == 422
    assert client.put("/profiles/bad", json={"params": {"nope": 1}}).status_code == 422
    assert client.put("/profiles/bad", json={"params": {}, "terrain": "nowhere"}).status_code == 404
    assert client.get("/profiles/bad").status_code == 404


def test_write_endpoints_need_the_api_key(settings: Settings, grid: Grid) -> None:
    keyed = Settings(database_url=settings.database_url, api_key="sekrit")  # type: ignore[arg-type]
    with TestClient(create_app(keyed)) as c:
        assert c.put("/profiles/keyed", json={"params": {}}).status_code == 401
        ok = c.put("/profiles/keyed", json={"params": {}}, headers={"X-API-Key": "sekrit"})
        assert ok.status_code == 200
        assert c.delete("/profiles/keyed").status_code == 401
        assert c.get("/profiles/keyed").status_code == 200
        assert c.delete("/profiles/keyed", headers={"X-API-Key": "sekrit"}).status_code == 204


def test_a_route_by_profile_equals_the_route_with_the_params_listed(
    client: TestClient, grid: Grid
) -> None:
    client.put("/profiles/route-p", json={"params": PARAMS, "terrain": grid.name})
    for seed in (1, 2, 3):
        listed = _route(client, {"start": A, "destination": B, "seed": seed, "params": PARAMS})
        named = _route(client, {"start": A, "destination": B, "seed": seed, "profile": "route-p"})
        assert named["navpoints"] == listed["navpoints"]
        params = named["params"]
        assert isinstance(params, dict) and params["profile"] == "route-p"
        assert {k: params[k] for k in PARAMS} == PARAMS  # the resolved parameters are stored
    # explicit params override the profile's, field by field
    over = _route(
        client,
        {"start": A, "destination": B, "seed": 4, "profile": "route-p", "params": {"fov_deg": 40}},
    )
    same = _route(
        client, {"start": A, "destination": B, "seed": 4, "params": {**PARAMS, "fov_deg": 40}}
    )
    assert over["navpoints"] == same["navpoints"]
    assert over["params"]["fov_deg"] == 40 and over["params"]["goal_weight"] == 0.6  # type: ignore[index]


def test_unknown_foreign_and_invalid_stored_profiles(
    client: TestClient, grid: Grid, database_url: str
) -> None:
    missing = client.post(
        "/terrains/profile_grid/routes", json={"start": A, "destination": B, "profile": "nope"}
    )
    assert missing.status_code == 404 and "nope" in missing.text
    ensure_grid(database_url, "profile_other", 6, 6)
    client.put("/profiles/foreign", json={"params": {}, "terrain": "profile_other"})
    foreign = client.post(
        "/terrains/profile_grid/routes", json={"start": A, "destination": B, "profile": "foreign"}
    )
    assert foreign.status_code == 422 and "profile_other" in foreign.text
    with psycopg.connect(database_url) as conn:  # edited by hand into nonsense
        conn.execute(
            "INSERT INTO iia.param_profile (name, params) VALUES ('broken', %s)"
            " ON CONFLICT (name) DO UPDATE SET params = EXCLUDED.params",
            (json.dumps({"fov_deg": 500, "goal_weight": 2}),),
        )
    broken = client.post(
        "/terrains/profile_grid/routes", json={"start": A, "destination": B, "profile": "broken"}
    )
    assert broken.status_code == 422 and "broken" in broken.text
    with psycopg.connect(database_url) as conn:
        n = conn.execute(
            "SELECT count(*) FROM iia.run r JOIN iia.terrain t ON t.id = r.terrain_id"
            " WHERE t.name = 'profile_grid' AND r.params->>'profile' IN ('broken', 'nope', 'foreign')"
        ).fetchone()
    assert n is not None and n[0] == 0
    astar = client.post(
        "/terrains/profile_grid/routes",
        json={"start": A, "destination": B, "profile": "route-p", "algorithm": "astar"},
    )
    assert astar.status_code == 422


def test_profiles_over_the_cli(grid: Grid) -> None:
    run = CliRunner().invoke
    saved = run(
        cli,
        ["profile", "save", "cli-p", "--params", json.dumps(PARAMS), "--terrain", grid.name],
    )
    assert saved.exit_code == 0, saved.output
    listed = run(cli, ["profile", "list", "--json"])
    assert listed.exit_code == 0 and "cli-p" in [p["name"] for p in json.loads(listed.output)]
    shown = run(cli, ["profile", "show", "cli-p"])
    assert json.loads(shown.output)["params"] == PARAMS
    common = ["route", "--terrain", grid.name, "--from", A, "--to", B, "--seed", "3", "--json"]
    routed = run(cli, [*common, "--profile", "cli-p"])
    assert routed.exit_code == 0, routed.output
    listed_params = run(
        cli, [*common, *(f"--{k.replace('_', '-')}={v}" for k, v in PARAMS.items())]
    )
    by_profile, by_params = json.loads(routed.output), json.loads(listed_params.output)
    assert by_profile["navpoints"] == by_params["navpoints"]
    assert by_profile["params"]["profile"] == "cli-p"
    assert run(cli, ["profile", "save", "x", "--params", "{bad"]).exit_code == 2
    assert run(cli, ["profile", "save", "x", "--params", '{"fov_deg": -1}']).exit_code == 2
    assert run(cli, ["profile", "delete", "cli-p"]).exit_code == 0
    gone = run(cli, ["profile", "show", "cli-p"])
    assert gone.exit_code == 2 and "cli-p" in gone.output
