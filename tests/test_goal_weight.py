"""Goal awareness: the reference heading of the turn limit is the direction of
(1 − w)·u_last + w·u_dest (w = goal_weight); w = 0 is the dissertation's IIA*."""

from __future__ import annotations

import math
import random
from itertools import pairwise
from typing import Any

import psycopg
import pytest

from service.planner.geometry import reference_heading
from service.routing import RouteRequest, plan_and_store
from tests.support.graphs import Grid, ensure_grid, graph, navpoint_ids

A, B = Grid.ext(2, 3), Grid.ext(27, 25)


@pytest.fixture(scope="module")
def grid(database_url: str) -> Grid:
    return ensure_grid(database_url, "goal_grid", 30, 30)


def _bearing(a: tuple[float, ...], b: tuple[float, ...]) -> float:
    return math.degrees(math.atan2(b[1] - a[1], b[0] - a[0]))


def _turn(a: float, b: float) -> float:
    return abs((a - b + 180.0) % 360.0 - 180.0)


def test_reference_heading_is_the_weighted_direction() -> None:
    rng = random.Random(5)
    for _ in range(200):
        prev, cur, dest = ((rng.uniform(-9, 9), rng.uniform(-9, 9), 0.0) for _ in range(3))
        w = rng.random()
        ul = (cur[0] - prev[0], cur[1] - prev[1])
        ud = (dest[0] - cur[0], dest[1] - cur[1])
        nl, nd = math.hypot(*ul), math.hypot(*ud)
        hx = (1 - w) * ul[0] / nl + w * ud[0] / nd
        hy = (1 - w) * ul[1] / nl + w * ud[1] / nd
        expected = math.degrees(math.atan2(hy, hx))
        assert _turn(reference_heading(prev, cur, dest, w), expected) < 1e-9
    # the two ends: exactly the last move, exactly the destination bearing
    prev, cur, dest = (0.0, 0.0, 0.0), (3.0, 4.0, 0.0), (-7.0, 11.0, 0.0)
    assert reference_heading(prev, cur, dest, 0.0) == pytest.approx(53.13010235415598, abs=1e-12)
    assert reference_heading(prev, cur, dest, 1.0) == pytest.approx(_bearing(cur, dest), abs=1e-12)
    # a right angle, halfway: the bisector
    assert reference_heading((0, -1, 0), (0, 0, 0), (5, 0, 0), 0.5) == pytest.approx(45.0)


def test_first_segment_and_cancelling_vectors() -> None:
    cur, dest = (1.0, 1.0, 0.0), (1.0, 9.0, 0.0)
    for w in (0.0, 0.3, 0.5, 1.0):  # no last move yet: the bearing to the destination
        assert reference_heading(cur, cur, dest, w) == pytest.approx(90.0)
    # walking straight away from the destination with w = 0.5: the unit vectors cancel and the
    # last move's heading is kept (the dissertation's reference; documented in docs/calibration.md)
    prev = (1.0, 2.0, 0.0)
    assert reference_heading(prev, cur, dest, 0.5) == pytest.approx(-90.0)
    assert reference_heading(prev, cur, dest, 0.5 + 1e-6) == pytest.approx(90.0)
    assert reference_heading(prev, cur, dest, 0.5 - 1e-6) == pytest.approx(-90.0)


def _plan(conn: psycopg.Connection, grid: Grid, seed: int, **params: Any) -> dict[str, Any]:
    req = RouteRequest.model_validate(
        {"start": A, "destination": B, "seed": seed, "params": params}
    )
    return plan_and_store(conn, grid.name, req)


def _xyz(conn: psycopg.Connection, tid: int) -> dict[str, tuple[float, float, float]]:
    rows = conn.execute(
        "SELECT ext_id, ST_X(geom), ST_Y(geom), ST_Z(geom) FROM iia.navpoint WHERE terrain_id = %s",
        (tid,),
    ).fetchall()
    return {r[0]: (r[1], r[2], r[3]) for r in rows}


@pytest.mark.parametrize("seed", [1, 2, 3, 4])
def test_goal_weight_zero_is_the_default_iia(
    seed: int, grid: Grid, conn: psycopg.Connection
) -> None:
    req = RouteRequest.model_validate({"start": A, "destination": B, "seed": seed})
    default = plan_and_store(conn, grid.name, req)
    zero = _plan(conn, grid, seed, goal_weight=0.0)
    assert default["params"]["goal_weight"] == 0.0
    assert zero["navpoints"] == default["navpoints"]
    assert [s["target"] for s in zero["segments"]] == [s["target"] for s in default["segments"]]
    xyz = _xyz(conn, grid.id)
    explore = [s for s in zero["segments"] if s["kind"] == "explore"]
    assert len(explore) >= 2
    assert explore[0]["heading_deg"] == pytest.approx(_bearing(xyz[A], xyz[B]))
    for before, s in pairwise(explore):  # the last move, independently from the positions
        expected = _bearing(xyz[before["walked"][-2]], xyz[before["walked"][-1]])
        assert s["heading_deg"] == pytest.approx(expected, abs=1e-9)


@pytest.mark.parametrize(("seed", "fov"), [(1, 30.0), (2, 60.0), (3, 105.0), (4, 150.0)])
def test_goal_weight_one_never_turns_beyond_fov_from_the_destination(
    seed: int, fov: float, grid: Grid, conn: psycopg.Connection
) -> None:
    route = _plan(conn, grid, seed, goal_weight=1.0, fov_deg=fov)
    xyz = _xyz(conn, grid.id)
    explore = [s for s in route["segments"] if s["kind"] == "explore"]
    assert explore
    for s in explore:
        if "relaxed_turn" in (s["fallback"] or ""):
            continue
        cur, tgt = xyz[s["from"]], xyz[s["target"]]
        assert _turn(_bearing(cur, tgt), _bearing(cur, xyz[B])) <= fov + 1e-9
        assert s["heading_deg"] == pytest.approx(_bearing(cur, xyz[B]), abs=1e-9)


@pytest.mark.parametrize("w", [0.25, 0.5, 0.75, 1.0])
def test_spec_properties_hold_for_every_goal_weight(
    w: float, grid: Grid, conn: psycopg.Connection
) -> None:
    ids = navpoint_ids(conn, grid.id)
    edges = {frozenset(e) for e in graph(conn, grid.id).to_undirected().edges}
    xyz = _xyz(conn, grid.id)
    for seed in (5, 6):
        route = _plan(conn, grid, seed, goal_weight=w, fov_deg=80.0)
        nav = route["navpoints"]
        assert nav[0] == A and nav[-1] == B
        assert all(frozenset((ids[u], ids[v])) in edges for u, v in pairwise(nav))
        explore = [s for s in route["segments"] if s["kind"] == "explore"]
        for before, s in pairwise(explore):
            prev, cur = xyz[before["walked"][-2]], xyz[before["walked"][-1]]
            expected = reference_heading(prev, cur, xyz[B], w)
            assert s["heading_deg"] == pytest.approx(expected, abs=1e-9)
    req = RouteRequest.model_validate({"algorithm": "astar", "start": A, "destination": B})
    astar = plan_and_store(conn, grid.name, req)
    iia = _plan(conn, grid, 9, goal_weight=w, td=grid.diameter + 1)
    assert iia["navpoints"] == astar["navpoints"]


def test_goal_awareness_shortens_the_wandering(grid: Grid, conn: psycopg.Connection) -> None:
    # with a turn limit below 90 degrees, w = 1 makes every exploring segment head towards the
    # destination, while w = 0 keeps the last move's direction (and may walk past it)
    def mean_length(w: float) -> float:
        routes = [_plan(conn, grid, s, goal_weight=w, fov_deg=60.0, td=1500.0) for s in range(6)]
        return sum(float(r["length"]) for r in routes) / len(routes)

    assert mean_length(1.0) < 0.8 * mean_length(0.0)
