"""A* and IIA* on generated grids: optimality against networkx, the algorithm.md §5 properties of every
IIA* route (window, turn limit, line of sight, reachspec steps), determinism and concurrency."""

from __future__ import annotations

import math
import random
from concurrent.futures import ThreadPoolExecutor
from itertools import pairwise
from typing import Any

import networkx as nx
import psycopg
import pytest
import shapely
from shapely import wkt as shapely_wkt

from service.errors import NotConnected
from service.planner.params import IIAParams, resolve
from service.routing import RouteRequest, plan_and_store
from tests.support.graphs import Grid, ensure_grid, graph, navpoint_ids

WALL = "POLYGON((1900 -100, 2100 -100, 2100 3300, 1900 3300, 1900 -100))"  # a gap at the top
OBSTACLES = [
    "POLYGON((1500 1500, 4500 1500, 4500 2500, 1500 2500, 1500 1500))",
    "POLYGON((900 3900, 2900 3900, 2900 4300, 900 4300, 900 3900))",
]


@pytest.fixture(scope="session")
def grid4(database_url: str) -> Grid:
    return ensure_grid(database_url, "grid4", 30, 30)


def _uneven_costs(database_url: str, grid: Grid) -> Grid:
    with psycopg.connect(database_url) as conn:
        conn.execute(
            "UPDATE iia.reachspec SET cost_factor = 1 + (id %% 5) * 0.4 WHERE terrain_id = %s",
            (grid.id,),
        )
    return grid


@pytest.fixture(scope="session")
def grid8_costly(database_url: str) -> Grid:
    """8-neighbour grid with uneven cost factors and a wall that forces detours."""
    return _uneven_costs(
        database_url, ensure_grid(database_url, "grid8c", 24, 20, neighbours=8, obstacles=[WALL])
    )


@pytest.fixture(scope="session")
def grid8_open(database_url: str) -> Grid:
    """8-neighbour grid with uneven cost factors, no obstacles."""
    return _uneven_costs(database_url, ensure_grid(database_url, "grid8u", 22, 18, neighbours=8))


@pytest.fixture(scope="session")
def grid_obstacles(database_url: str) -> Grid:
    return ensure_grid(database_url, "grid_obs", 32, 32, neighbours=8, obstacles=OBSTACLES)


def _plan(conn: psycopg.Connection, terrain: str, **fields: Any) -> dict[str, Any]:
    return plan_and_store(conn, terrain, RouteRequest.model_validate(fields))


def _coords(conn: psycopg.Connection, tid: int) -> dict[str, tuple[float, float, float]]:
    rows = conn.execute(
        "SELECT ext_id, ST_X(geom), ST_Y(geom), ST_Z(geom) FROM iia.navpoint WHERE terrain_id = %s",
        (tid,),
    ).fetchall()
    return {r[0]: (r[1], r[2], r[3]) for r in rows}


@pytest.mark.parametrize("fixture", ["grid4", "grid8_costly"])
def test_astar_cost_equals_networkx_shortest_path(
    fixture: str, request: pytest.FixtureRequest, conn: psycopg.Connection
) -> None:
    grid: Grid = request.getfixturevalue(fixture)
    g = graph(conn, grid.id)
    ids = navpoint_ids(conn, grid.id)
    ext = sorted(ids)
    rng = random.Random(7)
    boxes = set()
    for _ in range(12):
        a, b = rng.sample(ext, 2)
        route = _plan(conn, grid.name, algorithm="astar", start=a, destination=b)
        expected = nx.dijkstra_path_length(g, ids[a], ids[b])
        assert route["cost"] == pytest.approx(expected, rel=1e-9)
        nav = [ids[e] for e in route["navpoints"]]
        assert nav[0] == ids[a] and nav[-1] == ids[b]
        assert sum(g[u][v]["weight"] for u, v in pairwise(nav)) == pytest.approx(expected)
        assert route["category"] == "BOT" and route["seed"] is None
        boxes.add(route["segments"][0]["box"] is None)
    if fixture == "grid8_costly":
        assert boxes == {True, False}, "both the certified box and the whole-graph fallback ran"


@pytest.mark.parametrize("fixture", ["grid4", "grid8_open"])
def test_iia_with_td_beyond_the_diameter_is_the_astar_route(
    fixture: str, request: pytest.FixtureRequest, conn: psycopg.Connection
) -> None:
    grid: Grid = request.getfixturevalue(fixture)
    a, b = Grid.ext(0, 0), Grid.ext(grid.n - 1, grid.m - 2)
    astar = _plan(conn, grid.name, algorithm="astar", start=a, destination=b)
    for seed in (1, 2, 3):
        params = {"td": grid.diameter + 1, "fov_deg": 30}
        iia = _plan(conn, grid.name, start=a, destination=b, seed=seed, params=params)
        assert iia["navpoints"] == astar["navpoints"]
        assert iia["length"] == pytest.approx(astar["length"])
        assert [s["kind"] for s in iia["segments"]] == ["final"]


def _check_route(
    conn: psycopg.Connection,
    grid: Grid,
    route: dict[str, Any],
    a: str,
    b: str,
    obstacles: list[str],
) -> None:
    xyz = _coords(conn, grid.id)
    edges = {frozenset(e) for e in graph(conn, grid.id).to_undirected().edges}
    ids = navpoint_ids(conn, grid.id)
    nav = route["navpoints"]
    assert nav[0] == a and nav[-1] == b
    assert all(frozenset((ids[u], ids[v])) in edges for u, v in pairwise(nav))
    p = route["params"]
    polys = [shapely_wkt.loads(w) for w in obstacles]
    walked: list[str] = [a]
    for s in route["segments"]:
        assert s["walked"] == s["path"][: len(s["walked"])] and s["path"][0] == walked[-1]
        walked += s["walked"][1:]
        if s["kind"] == "final":
            continue
        cur, tgt = xyz[s["from"]], xyz[s["target"]]
        dist = math.dist(cur, tgt)
        assert s["target_distance"] == pytest.approx(dist)
        lo, hi = s["window"]
        assert lo == p["rl"] and lo < dist < hi
        half = (s["box"][2] - s["box"][0]) / 2
        assert half == pytest.approx(hi) and s["box"][0] == pytest.approx(cur[0] - hi)
        bearing = math.degrees(math.atan2(tgt[1] - cur[1], tgt[0] - cur[0]))
        turn = abs((bearing - s["heading_deg"] + 180) % 360 - 180)
        tmin, tmax = s["turn_limits_deg"]
        assert tmin - 1e-9 <= turn <= tmax + 1e-9
        if "relaxed_turn" not in (s["fallback"] or ""):
            assert (tmin, tmax) == (p["min_turn_deg"], min(p["fov_deg"], 180))
        sight = shapely.LineString([cur[:2], tgt[:2]])
        assert not any(sight.intersects(poly) for poly in polys), "an occluded target"
        steps = list(pairwise(s["walked"]))
        walked_len = sum(math.dist(xyz[u], xyz[v]) for u, v in steps)
        assert walked_len >= s["reach"] - 1e-9 or s["walked"][-1] in (s["target"], b)
    assert walked == nav
    explore = [s for s in route["segments"] if s["kind"] == "explore"]
    for before, s in pairwise(explore):  # the reference heading: the last move
        prev, cur = xyz[before["walked"][-2]], xyz[before["walked"][-1]]
        expected = math.degrees(math.atan2(cur[1] - prev[1], cur[0] - prev[0]))
        assert s["heading_deg"] == pytest.approx(expected, abs=1e-9)


@pytest.mark.parametrize("seed", [1, 2, 3, 4, 5, 6])
def test_iia_routes_keep_the_spec_invariants(
    seed: int, grid_obstacles: Grid, conn: psycopg.Connection
) -> None:
    a, b = Grid.ext(0, 0), Grid.ext(31, 31)
    route = _plan(
        conn,
        grid_obstacles.name,
        start=a,
        destination=b,
        seed=seed,
        params={"fov_deg": 60 + 10 * seed, "min_turn_deg": 5 * (seed % 3)},
    )
    assert route["category"] == "IIA" and route["seed"] == seed
    assert any(s["kind"] == "explore" for s in route["segments"])
    _check_route(conn, grid_obstacles, route, a, b, OBSTACLES)
    final = route["segments"][-1]
    if final["kind"] == "final" and final["fallback"] is None:
        assert final["target_distance"] <= route["params"]["td"]


def test_same_seed_same_route_different_seeds_differ(grid4: Grid, conn: psycopg.Connection) -> None:
    a, b = Grid.ext(2, 3), Grid.ext(27, 25)
    first = _plan(conn, grid4.name, start=a, destination=b, seed=11)
    again = _plan(conn, grid4.name, start=a, destination=b, seed=11)
    assert again["navpoints"] == first["navpoints"] and again["run_id"] != first["run_id"]
    assert [s["target"] for s in again["segments"]] == [s["target"] for s in first["segments"]]
    routes = {
        tuple(_plan(conn, grid4.name, start=a, destination=b, seed=s)["navpoints"])
        for s in range(20, 28)
    }
    assert len(routes) >= 6


def test_a_drawn_seed_is_returned_and_replays(grid4: Grid, conn: psycopg.Connection) -> None:
    a, b = Grid.ext(0, 29), Grid.ext(29, 0)
    drawn = _plan(conn, grid4.name, start=a, destination=b)
    assert isinstance(drawn["seed"], int)
    replay = _plan(conn, grid4.name, start=a, destination=b, seed=drawn["seed"])
    assert replay["navpoints"] == drawn["navpoints"]


def test_concurrent_requests_match_sequential_ones(grid_obstacles: Grid, database_url: str) -> None:
    ends = [(Grid.ext(i % 4, 0), Grid.ext(31, 31 - i % 5)) for i in range(16)]

    def plan(i: int) -> list[str]:
        with psycopg.connect(database_url) as c:
            a, b = ends[i]
            route = _plan(c, grid_obstacles.name, start=a, destination=b, seed=100 + i)
            c.rollback()
            return list(route["navpoints"])

    sequential = [plan(i) for i in range(16)]
    with ThreadPoolExecutor(max_workers=16) as pool:
        concurrent = list(pool.map(plan, range(16)))
    assert concurrent == sequential


def test_defaults_are_converted_by_the_terrain_unit() -> None:
    metric = resolve(IIAParams(), unit_m=1.0)
    assert (metric.td, metric.rl, metric.inc) == pytest.approx((85.725, 28.575, 7.62))
    ut = resolve(IIAParams(), unit_m=0.01905)
    assert (ut.td, ut.rl, ut.inc, ut.fov_deg) == pytest.approx((4500, 1500, 400, 105))
    assert resolve(IIAParams(td=10.0), unit_m=1.0).td == 10.0


def test_a_wall_without_a_gap_means_not_connected(
    database_url: str, conn: psycopg.Connection
) -> None:
    grid = ensure_grid(
        database_url,
        "grid_split",
        12,
        6,
        obstacles=["POLYGON((1100 -100, 1300 -100, 1300 1100, 1100 1100, 1100 -100))"],
    )
    with pytest.raises(NotConnected, match="not connected"):
        _plan(conn, grid.name, start=Grid.ext(0, 0), destination=Grid.ext(11, 5))
    route = _plan(
        conn, grid.name, algorithm="astar", start=Grid.ext(0, 0), destination=Grid.ext(5, 5)
    )
    assert route["navpoints"][-1] == Grid.ext(5, 5)


def test_td_check_distance_ignores_the_sight_line(
    grid_obstacles: Grid, conn: psycopg.Connection
) -> None:
    """The destination 2,000 uu away behind the first obstacle: with `td_check` sight (the
    default) the route explores; with distance (the listing's checkDestination) it is the A*
    route at once; a destination beyond td is explored towards with either."""
    a, b, far = Grid.ext(15, 5), Grid.ext(15, 15), Grid.ext(15, 31)
    astar = _plan(conn, grid_obstacles.name, algorithm="astar", start=a, destination=b)
    for seed in (1, 2, 3):
        sight = _plan(conn, grid_obstacles.name, start=a, destination=b, seed=seed)
        assert sight["params"]["td_check"] == "sight"
        assert sight["segments"][0]["kind"] == "explore"
        by_distance = {"td_check": "distance"}
        dist = _plan(
            conn, grid_obstacles.name, start=a, destination=b, seed=seed, params=by_distance
        )
        assert dist["params"]["td_check"] == "distance"
        assert [(s["kind"], s["fallback"]) for s in dist["segments"]] == [("final", None)]
        assert dist["navpoints"] == astar["navpoints"]
        beyond = _plan(
            conn, grid_obstacles.name, start=a, destination=far, seed=seed, params=by_distance
        )
        assert beyond["segments"][0]["kind"] == "explore"
        _check_route(conn, grid_obstacles, beyond, a, far, OBSTACLES)
