"""Patience: a walker who has walked patience × SL without the destination in view heads for
it, which bounds the route's length (docs/locomotion.md#patience); on by default on
real-world terrains, off (the dissertation's IIA*) elsewhere."""

from __future__ import annotations

import math
from collections.abc import Iterator
from itertools import pairwise

import networkx as nx
import psycopg
import pytest

from service.planner.iia import Plan, plan_astar, plan_iia
from service.planner.params import REAL_WORLD_PATIENCE, IIAParams, resolve
from service.planner.queries import PlannerDb
from service.routing import RouteRequest, plan_and_store
from tests.support.graphs import UTM_ORIGIN, Grid, ensure_grid, ensure_utm_grid, graph, navpoint_ids

SPACING = 20.0
#: A wanderer: any turn, no pull to the destination, the destination seen only from close by.
WANDER = {"fov_deg": 180.0, "goal_weight": 0.0, "td": 30.0}
START, DEST = (2, 2), (12, 8)


@pytest.fixture(scope="module")
def grids(database_url: str) -> tuple[Grid, Grid]:
    real = ensure_utm_grid(database_url, "patience-utm", 30, 30, SPACING)
    game = ensure_grid(
        database_url,
        "patience-game",
        30,
        30,
        spacing=SPACING,
        unit_m=1.0,
        origin=UTM_ORIGIN,
    )
    return real, game


@pytest.fixture
def conn(database_url: str) -> Iterator[psycopg.Connection]:
    with psycopg.connect(database_url) as c:
        yield c


def final_start(plan: Plan) -> int:
    """The index in the route where the final segment (the shortest path) began; the last
    index when an exploring segment reached the destination."""
    last = plan.segments[-1]
    return len(plan.navpoints) - (len(last.walked) if last.kind == "final" else 1)


def explored_length(plan: Plan) -> float:
    """The length walked before the final segment began."""
    return sum(math.dist(a, b) for a, b in pairwise(plan.positions[: final_start(plan) + 1]))


def plans(conn: psycopg.Connection, grid: Grid, params: IIAParams, seeds: range) -> list[Plan]:
    db = PlannerDb(conn, grid.id)
    ids = navpoint_ids(conn, grid.id)
    s, d = ids[grid.ext(*START)], ids[grid.ext(*DEST)]
    p = resolve(params, 1.0, real_world=db.frame.real_world)
    return [plan_iia(db, s, d, db.position(s), db.position(d), p, seed) for seed in seeds]


def sl_and_astar(conn: psycopg.Connection, grid: Grid) -> tuple[float, float]:
    db = PlannerDb(conn, grid.id)
    ids = navpoint_ids(conn, grid.id)
    s, d = ids[grid.ext(*START)], ids[grid.ext(*DEST)]
    a, b = db.position(s), db.position(d)
    return math.dist(a, b), plan_astar(db, s, d, a, b).length


@pytest.mark.parametrize("patience", [1.2, REAL_WORLD_PATIENCE, 4.0])
def test_patience_bounds_the_walked_length(
    grids: tuple[Grid, Grid], conn: psycopg.Connection, patience: float
) -> None:
    real, _ = grids
    sl, astar = sl_and_astar(conn, real)
    g = graph(conn, real.id)
    fired = 0
    for plan in plans(
        conn, real, IIAParams.model_validate({**WANDER, "patience": patience}), range(40)
    ):
        explored = explored_length(plan)
        # exploring stops at the navpoint where patience × SL is reached: one step beyond
        assert explored <= patience * sl + SPACING + 1e-6
        # then the shortest path from there (computed here with networkx)
        c = plan.navpoints[final_start(plan)]
        rest = nx.dijkstra_path_length(g, c, plan.navpoints[-1])
        assert plan.length == pytest.approx(explored + rest, abs=1e-6)
        # the documented bound on two-way graphs: back to the start, then A*
        assert plan.length <= 2 * (patience * sl + SPACING) + astar + 1e-6
        fired += plan.segments[-1].fallback == "patience"
    assert fired >= 10  # the wanderer does lose patience


def test_goal_mode_turns_to_the_destination_then_gives_up(
    grids: tuple[Grid, Grid], conn: psycopg.Connection
) -> None:
    real, _ = grids
    sl, astar = sl_and_astar(conn, real)
    params = IIAParams.model_validate({**WANDER, "patience": 1.5, "patience_mode": "goal"})
    impatient = 0
    for plan in plans(conn, real, params, range(40)):
        assert explored_length(plan) <= 2 * 1.5 * sl + SPACING + 1e-6
        assert plan.length <= 2 * (2 * 1.5 * sl + SPACING) + astar + 1e-6
        labels = [s.fallback or "" for s in plan.segments if s.kind == "explore"]
        impatient += any("impatient" in x for x in labels)
    assert impatient >= 10


def test_patience_is_on_by_default_on_real_world_terrains_only(
    grids: tuple[Grid, Grid], conn: psycopg.Connection
) -> None:
    real, game = grids
    for grid, mode in ((real, "astar"), (game, "off")):
        body = {"start": grid.ext(*START), "destination": grid.ext(*DEST), "seed": 3}
        run = plan_and_store(conn, grid.name, RouteRequest.model_validate(body))
        assert run["params"]["patience_mode"] == mode
        assert run["params"]["patience"] == REAL_WORLD_PATIENCE
    conn.rollback()
    assert resolve(IIAParams(patience=3.0), 0.01905).patience_mode == "astar"  # asked for
    assert resolve(IIAParams(patience_mode="off"), 1.0, real_world=True).patience_mode == "off"


def test_patience_off_is_the_dissertations_iia(
    grids: tuple[Grid, Grid], conn: psycopg.Connection
) -> None:
    real, game = grids
    off = plans(conn, real, IIAParams.model_validate({**WANDER, "patience_mode": "off"}), range(15))
    dissertation = plans(conn, game, IIAParams.model_validate(WANDER), range(15))
    ext_real = {v: k for k, v in navpoint_ids(conn, real.id).items()}
    ext_game = {v: k for k, v in navpoint_ids(conn, game.id).items()}
    for a, b in zip(off, dissertation, strict=True):
        assert [ext_real[i] for i in a.navpoints] == [ext_game[i] for i in b.navpoints]
        assert all(s.fallback != "patience" for s in a.segments)
    # and without patience the wanderer walks far longer than the patient one can
    sl, astar = sl_and_astar(conn, real)
    assert max(p.length for p in off) > 2 * (REAL_WORLD_PATIENCE * sl + SPACING) + astar
