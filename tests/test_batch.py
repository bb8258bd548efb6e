"""Batch route planning (POST /terrains/{name}/routes/batch, `iia route --batch`): every route
of a batch equals the single route for the same request and seed, errors keep their place and
shape, the size limit holds, runs are stored."""

from __future__ import annotations

import json
import os
import random
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import psycopg
import pytest
from fastapi.testclient import TestClient

from service.app import create_app
from service.batch_db import CachedPlannerDb
from service.batch_lockstep import Lockstep
from service.planner.iia import plan_iia
from service.planner.noise import RouteNoise
from service.planner.params import IIAParams, resolve
from service.planner.queries import PathRows, PlannerDb, square
from service.settings import Settings
from tests.support.graphs import Grid, ensure_grid

# Fields that differ between two stored copies of the same route.
VOLATILE = {"run_id", "created_at", "timings", "index"}
WALL = "POLYGON((1500 300, 1700 300, 1700 2900, 1500 2900, 1500 300))"  # a gap at either end


@pytest.fixture(scope="module")
def grid(database_url: str) -> Grid:
    g = ensure_grid(database_url, "batch_grid", 16, 16, obstacles=[WALL])
    with psycopg.connect(database_url) as conn:
        conn.execute(
            "INSERT INTO iia.route_config (terrain_id, name, start_id, dest_id)"
            " SELECT %s, 'across', a.id, b.id FROM iia.navpoint a, iia.navpoint b"
            " WHERE a.terrain_id = %s AND b.terrain_id = %s AND a.ext_id = 'g0_7'"
            "   AND b.ext_id = 'g15_8' ON CONFLICT DO NOTHING",
            (g.id, g.id, g.id),
        )
    return g


@pytest.fixture(scope="module")
def client(settings: Settings) -> Iterator[TestClient]:
    limits = {"batch_max_routes": 8, "batch_overlap": True}  # half-groups from 8 routes on
    with TestClient(create_app(settings.model_copy(update=limits))) as c:
        yield c


@pytest.fixture
def made(monkeypatch: pytest.MonkeyPatch) -> list[Lockstep]:
    """The lockstep drivers the test's batches ran, in order."""
    drivers: list[Lockstep] = []
    original = Lockstep.run

    def run(self: Lockstep, jobs: Any) -> list[Any]:
        drivers.append(self)
        return original(self, jobs)

    monkeypatch.setattr(Lockstep, "run", run)
    return drivers


def _stable(body: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in body.items() if k not in VOLATILE}


ITEMS: list[dict[str, Any]] = [
    {"start": "g0_7", "destination": "g15_8"},
    {"config": "across", "params": {"fov_deg": 90}},
    {"start": {"x": 10.0, "y": 1390.0}, "destination": {"x": 2990.0, "y": 1610.0}},
    {"start": "g0_0", "destination": "g15_15", "seed": 77},
    {"start": "g0_7", "destination": "nowhere"},
    {"start": "g2_2", "destination": "g13_13", "algorithm": "astar"},
]


def test_batch_routes_equal_single_routes(client: TestClient, grid: Grid) -> None:
    r = client.post(f"/terrains/{grid.name}/routes/batch", json={"routes": ITEMS, "seed_base": 40})
    assert r.status_code == 200, r.text
    assert r.headers["content-type"].startswith("application/x-ndjson")
    lines = [json.loads(line) for line in r.text.splitlines()]
    assert [line["index"] for line in lines] == list(range(len(ITEMS)))
    for i, (item, line) in enumerate(zip(ITEMS, lines, strict=True)):
        single_body = dict(item)
        if item.get("algorithm") != "astar":
            single_body.setdefault("seed", 40 + i)
        single = client.post(f"/terrains/{grid.name}/routes", json=single_body)
        if "error" in line:
            assert line["status"] == single.status_code == 404
            assert {"error": line["error"]} == single.json()
            continue
        assert single.status_code == 201, single.text
        assert _stable(line) == _stable(single.json())
        assert line["seed"] == (77 if i == 3 else None if i == 5 else 40 + i)
        stored = client.get(f"/runs/{line['run_id']}").json()
        assert stored["navpoints"] == line["navpoints"] and stored["segments"] == line["segments"]
    # the wall is in the way of the route across: the sight-line test ran
    assert any(s["fallback"] is None for s in lines[0]["segments"])


def test_navpoint_ends_resolved_set_based(
    client: TestClient, grid: Grid, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Pairs of navpoint ends are resolved for the chunk at once: the single route's
    resolution (`resolve_ends`) runs only for a route configuration, coordinates and an unknown
    navpoint (whose 404 it gives); the lines equal the single requests' (the test above)."""
    from service.routing import resolve_ends as original

    alone: list[dict[str, Any]] = []

    def spy(conn: Any, tid: int, req: Any) -> Any:
        alone.append(req.model_dump(include={"config", "start", "destination"}))
        return original(conn, tid, req)

    monkeypatch.setattr("service.routing.resolve_ends", spy)
    r = client.post(f"/terrains/{grid.name}/routes/batch", json={"routes": ITEMS})
    lines = [json.loads(line) for line in r.text.splitlines()]
    assert [line.get("status") for line in lines] == [None, None, None, None, 404, None]
    assert lines[0]["route_config"] == "across"  # found for the pair set-based
    assert [a.get("config") for a in alone] == ["across", None, None]
    assert alone[2]["destination"] == {"navpoint": "nowhere", "x": None, "y": None}


def test_batch_stores_one_run_per_route(client: TestClient, grid: Grid, database_url: str) -> None:
    with psycopg.connect(database_url) as conn:
        before = conn.execute("SELECT count(*) FROM iia.run").fetchone()
    routes = [{"start": "g0_0", "destination": f"g15_{k}"} for k in range(5)]
    r = client.post(f"/terrains/{grid.name}/routes/batch", json={"routes": routes})
    ids = [json.loads(line)["run_id"] for line in r.text.splitlines()]
    with psycopg.connect(database_url) as conn:
        after = conn.execute("SELECT count(*) FROM iia.run").fetchone()
        dests = conn.execute(
            "SELECT n.ext_id FROM iia.run r JOIN iia.navpoint n ON n.id = r.dest_id"
            " WHERE r.id = ANY(%s) ORDER BY r.id",
            (ids,),
        ).fetchall()
    assert before is not None and after is not None and after[0] - before[0] == 5
    assert [d[0] for d in dests] == [f"g15_{k}" for k in range(5)]


def test_batch_limits_and_errors(client: TestClient, grid: Grid) -> None:
    url = f"/terrains/{grid.name}/routes/batch"
    many = {"routes": [{"start": "g0_0", "destination": "g1_1"}] * 9}
    r = client.post(url, json=many)
    assert r.status_code == 422 and r.json()["error"]["field"] == "routes"
    assert "at most 8" in r.json()["error"]["message"]
    r = client.post("/terrains/no-such-terrain/routes/batch", json={"routes": ITEMS[:1]})
    assert r.status_code == 404 and r.json()["error"]["field"] == "terrain"
    r = client.post(url, json={"routes": [{"start": "g0_0"}]})
    assert r.status_code == 422
    r = client.post(url, json={"routes": []})
    assert r.status_code == 422


def test_cli_route_batch(tmp_path: Path, grid: Grid, database_url: str) -> None:
    env = {**os.environ, "IIA_DATABASE_URL": database_url}
    path = tmp_path / "routes.json"
    path.write_text(json.dumps({"routes": ITEMS[:2], "seed_base": 40}))
    cmd = [
        str(Path(sys.executable).parent / "iia"),
        "route",
        "--terrain",
        grid.name,
        "--batch",
        str(path),
    ]
    res = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=120, check=False)
    assert res.returncode == 0, res.stderr
    lines = [json.loads(line) for line in res.stdout.splitlines()]
    assert [(x["index"], x["seed"]) for x in lines] == [(0, 40), (1, 41)]
    path.write_text(json.dumps(ITEMS[4:5]))
    bad = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=120, check=False)
    assert bad.returncode == 1 and "1 of 1 routes failed" in bad.stderr
    assert json.loads(bad.stdout)["error"]["code"] == "not_found"


@pytest.mark.parametrize("utm", [False, True])
def test_cached_candidates_equal_the_sql(database_url: str, grid: Grid, utm: bool) -> None:
    """The batch's in-memory candidate query against the SQL one, on boxes, windows and turn
    limits that fall exactly on grid navpoints (ties at every boundary) and on random ones;
    `utm`: a grid at UTM coordinates 10.3 m apart, where float4 boxes round (PostGIS `&&`)."""
    if utm:
        grid = ensure_grid(
            database_url, "batch_utm", 14, 14, spacing=10.3, unit_m=1.0, srid=32632,
            origin=(565_000.0, 5_933_000.0),
        )  # fmt: skip
    step = grid.spacing
    rng = random.Random(5)
    with psycopg.connect(database_url) as conn:
        sql_db, mem_db = PlannerDb(conn, grid.id), CachedPlannerDb(conn, grid.id)
        assert mem_db.cached
        ids = [int(r[0]) for r in conn.execute(
            "SELECT id FROM iia.navpoint WHERE terrain_id = %s ORDER BY id", (grid.id,)
        )]  # fmt: skip
        checked = 0
        for n in range(300):
            cur = rng.choice(ids)
            xyz = sql_db.position(cur)
            assert mem_db.position(cur) == xyz
            exact = n % 2 == 0
            outer = step * rng.randint(1, 6) if exact else rng.uniform(0.25, 6.5) * step
            inner = step * rng.randint(0, 2) if exact else rng.uniform(0, outer)
            half = outer if exact else rng.uniform(outer * 0.5, outer * 1.2)
            heading = 45.0 * rng.randint(-4, 4) if exact else rng.uniform(-180, 180)
            turns = (45.0 * rng.randint(0, 2), 45.0 * rng.randint(2, 4))
            box = square(xyz, half)
            want = sql_db.candidates(cur, xyz, box, (inner, outer), heading, turns)
            got = mem_db.candidates(cur, xyz, box, (inner, outer), heading, turns)
            assert got == want, (cur, box, inner, outer, heading, turns)
            checked += len(want)
        assert checked > 1000


def test_cached_planner_plans_the_same_routes(database_url: str) -> None:
    """On a grid cut in two but for its first and last rows: every segment A* of a box that
    holds both sides, answered by the cached planner (targets it knows unreachable skipped)
    and by pgr_aStar, is the same; and IIA* plans the same routes on both planners."""
    grid = ensure_grid(database_url, "batch_cut", 24, 24)
    with psycopg.connect(database_url) as conn:
        conn.execute(
            "DELETE FROM iia.reachspec r USING iia.navpoint a, iia.navpoint b"
            " WHERE r.terrain_id = %s AND a.id = r.source AND b.id = r.target"
            " AND ST_X(a.geom) + ST_X(b.geom) = 2 * 2300 AND ST_Y(a.geom) NOT IN (0, 4600)",
            (grid.id,),
        )
        conn.commit()
        sql_db, mem_db = PlannerDb(conn, grid.id), CachedPlannerDb(conn, grid.id)
        ids: dict[str, int] = dict(conn.execute(
            "SELECT ext_id, id FROM iia.navpoint WHERE terrain_id = %s", (grid.id,)
        ).fetchall())  # fmt: skip
        box = (1000.0, 1000.0, 3600.0, 3600.0)  # both sides, neither gap
        source = ids["g10_12"]
        for i in range(5, 19):
            for j in (6, 12, 17):
                target = ids[f"g{i}_{j}"]
                if target != source:
                    assert mem_db.astar(source, target, box) == sql_db.astar(source, target, box)
        assert mem_db.skipped >= 3 * 5  # the far side, after its first pgr_aStar
        params = resolve(IIAParams(fov_deg=120.0, td=400.0), sql_db.frame.unit_m)
        for seed in range(6):
            a, b = ids["g0_12"], ids[f"g23_{seed * 4}"]
            ends = (a, b, sql_db.position(a), sql_db.position(b))
            assert plan_iia(mem_db, *ends, params, seed) == plan_iia(sql_db, *ends, params, seed)


def test_batch_route_deadline(settings: Settings, grid: Grid) -> None:
    """Each route of a batch has a single route's deadline: past it, its line is the 503."""
    late = settings.model_copy(update={"route_deadline_s": 1e-6})
    with TestClient(create_app(late)) as c:
        body = {"routes": [{"start": "g0_7", "destination": "g15_8", "seed": 1}] * 2}
        r = c.post(f"/terrains/{grid.name}/routes/batch", json=body)
    lines = [json.loads(line) for line in r.text.splitlines()]
    assert [(x["index"], x["status"], x["error"]["code"]) for x in lines] == [
        (0, 503, "deadline_exceeded"),
        (1, 503, "deadline_exceeded"),
    ]
    assert "IIA_ROUTE_DEADLINE_S" in lines[0]["error"]["message"]


def _batch_equals_singles(
    client: TestClient, grid: Grid, routes: list[dict[str, Any]]
) -> list[dict[str, Any]]:
    """POST `routes` as one batch; assert each answer equals the same request sent alone.
    Returns the batch's answers."""
    r = client.post(f"/terrains/{grid.name}/routes/batch", json={"routes": routes})
    assert r.status_code == 200, r.text
    lines = [json.loads(line) for line in r.text.splitlines()]
    for body, line in zip(routes, lines, strict=True):
        single = client.post(f"/terrains/{grid.name}/routes", json=body)
        assert single.status_code == 201, single.text
        assert _stable(line) == _stable(single.json())
    return lines


def test_lockstep_group_equals_single_routes(
    client: TestClient, grid: Grid, database_url: str, made: list[Lockstep]
) -> None:
    """A group of walkers in lockstep (a parameter profile read through the driver, sight
    lines past the wall, unreachable targets): every route equals its single request, and
    the walkers' searches and sight lines went out set-based, in two half-groups."""
    with psycopg.connect(database_url) as conn:
        conn.execute(
            "INSERT INTO iia.param_profile (name, params) VALUES ('batch-wide', %s)"
            " ON CONFLICT (name) DO NOTHING",
            ('{"fov_deg": 120, "goal_weight": 0.3}',),
        )
    routes: list[dict[str, Any]] = [
        {"start": f"g0_{k}", "destination": f"g15_{15 - k}", "seed": 500 + k}
        | ({"profile": "batch-wide"} if k % 2 else {})
        for k in range(8)
    ]
    lines = _batch_equals_singles(client, grid, routes)
    assert [line["params"].get("profile") for line in lines] == [None, "batch-wide"] * 4
    assert len(made) == 1 and 0 < made[0].counts.search_statements < made[0].counts.searches
    assert 0 < made[0].counts.sight_statements < made[0].counts.sights
    # two half-groups of 4, on the request's connection and a spare one of the pool
    assert [c.searches > 0 for c in made[0].per_connection] == [True, True]


def test_lockstep_noisy_routes_equal_single_routes(
    client: TestClient, grid: Grid, made: list[Lockstep]
) -> None:
    """Routes with route noise (a spatial field, and independent edges) planned in lockstep
    on the walled grid equal their single requests for the same seeds; their noisy searches
    went out in the group's set statements."""
    routes: list[dict[str, Any]] = [
        {
            "start": f"g0_{k}",
            "destination": f"g15_{(k * 5) % 16}",
            "seed": 900 + k,
            "params": {
                "route_noise": 0.5 + 0.25 * (k % 3),
                "route_noise_length": 0 if k % 2 else 300,
            },
        }
        for k in range(8)
    ]
    lines = _batch_equals_singles(client, grid, routes)
    for body, line in zip(routes, lines, strict=True):
        assert line["params"]["route_noise"] == body["params"]["route_noise"]
    assert len(made) == 1 and 0 < made[0].counts.search_statements < made[0].counts.searches


@pytest.mark.parametrize("halves", [False, True])
def test_lockstep_reads_equal_the_planner_db(database_url: str, halves: bool) -> None:
    """Each walker's answers from the set statements equal `PlannerDb`'s, read alone: segment
    A* with and without route noise (positions, lengths, perceived and true costs; edges with
    a cost factor) and sight lines past two walls, including points hidden and seen; `halves`:
    the walkers in two half-groups on two connections, each answered on its own."""
    walls = [
        "POLYGON((900 100, 1100 100, 1100 1900, 900 1900, 900 100))",
        "POLYGON((1500 700, 2500 700, 2500 900, 1500 900, 1500 700))",
    ]
    grid = ensure_grid(database_url, "batch_sight", 14, 14, obstacles=walls)
    rng = random.Random(11)
    with psycopg.connect(database_url) as conn:
        conn.execute(
            "UPDATE iia.reachspec SET cost_factor = 1 + (id %% 7) / 4.0 WHERE terrain_id = %s",
            (grid.id,),
        )
        conn.commit()
        sql_db, cache = PlannerDb(conn, grid.id), CachedPlannerDb(conn, grid.id)
        assert sql_db.frame.has_obstacles
        nav = [
            (int(i), (float(x), float(y), float(z)))
            for i, x, y, z in conn.execute(
                "SELECT id, ST_X(geom), ST_Y(geom), ST_Z(geom) FROM iia.navpoint"
                " WHERE terrain_id = %s ORDER BY id",
                (grid.id,),
            ).fetchall()
        ]
        asks: list[list[Any]] = []
        for w in range(12):
            steps: list[Any] = []
            for _ in range(6):
                (s, sxyz), (t, _) = rng.sample(nav, 2)
                box = None if rng.random() < 0.2 else square(sxyz, rng.uniform(300, 1500))
                noise = RouteNoise(rng.choice([0.3, 1.0]), rng.choice([0.0, 400.0]), w)
                steps.append(("astar", s, t, box, noise if w % 3 else None))
                steps.append(("visible", sxyz, rng.sample(nav, 8)))
            asks.append(steps)

        def answer(db: PlannerDb, ask: Any) -> Any:
            if ask[0] == "astar":
                return db.astar(*ask[1:])
            return db.visible(ask[1], ask[2])

        want = [[answer(sql_db, a) for a in steps] for steps in asks]
        conn.rollback()

        def job(steps: list[Any]) -> Any:
            return lambda walker, _proxy: [answer(walker, a) for a in steps]

        with psycopg.connect(database_url) as second:
            driver = Lockstep(conn, cache, second if halves else None)
            jobs: list[Any] = [job(steps) for steps in asks]
            got = driver.run(jobs)
        assert got == want
        each = driver.per_connection
        assert len(each) == (2 if halves else 1)
        assert [c.searches for c in each] == [12 * 6 // len(each)] * len(each)
        assert driver.counts.search_statements < driver.counts.searches == 12 * 6
        assert driver.counts.sight_statements < driver.counts.sights == 12 * 6
        seen = [len(v) for steps in want for v in steps if isinstance(v, set)]
        assert 0 < sum(seen) < 12 * 6 * 8  # some points hidden, some seen
        assert any(isinstance(v, PathRows) and v.step_costs for steps in want for v in steps)
