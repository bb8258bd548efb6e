"""Route noise, the human route-choice model (docs/algorithm.md#route-noise): every pgr_aStar
of a run minimises perceived edge costs, true cost × exp(sigma·|Z|), seeded per run;
route_noise 0 runs exactly today's queries; lengths and costs stay the true ones."""

from __future__ import annotations

import math
import random
from collections.abc import Iterator
from itertools import pairwise

import networkx as nx
import numpy as np
import psycopg
import pytest
from psycopg import sql
from scipy import stats

from service.planner.iia import plan_astar, plan_iia
from service.planner.noise import RouteNoise, run_noise
from service.planner.params import IIAParams, resolve
from service.planner.queries import XYZ, Box, PlannerDb
from service.routing import RouteRequest, plan_and_store
from tests.conftest import DATA
from tests.support.graphs import ensure_altona, ensure_grid, graph

ALTONA_NAME = "altona-planner"  # shared with tests/test_planner_altona.py
ALTONA = DATA / "osm" / "altona-walkable.overpass.json"


@pytest.fixture(scope="module")
def altona(database_url: str) -> int:
    return ensure_altona(database_url, str(ALTONA), ALTONA_NAME)


@pytest.fixture(scope="module")
def grid(database_url: str) -> int:
    return ensure_grid(database_url, "noise-grid", 20, 20, spacing=500.0).id


@pytest.fixture
def conn(database_url: str) -> Iterator[psycopg.Connection]:
    with psycopg.connect(database_url) as c:
        yield c


def _navpoints(conn: psycopg.Connection, tid: int) -> list[tuple[int, XYZ]]:
    rows = conn.execute(
        "SELECT id, ST_X(geom), ST_Y(geom), ST_Z(geom) FROM iia.navpoint WHERE terrain_id = %s"
        " ORDER BY id",
        (tid,),
    ).fetchall()
    return [(int(r[0]), (float(r[1]), float(r[2]), float(r[3]))) for r in rows]


def _pairs(
    conn: psycopg.Connection, tid: int, n: int, lo: float, hi: float, seed: int
) -> list[tuple[tuple[int, XYZ], tuple[int, XYZ]]]:
    """n navpoint pairs whose straight line lies in [lo, hi], drawn with `seed`."""
    nps = _navpoints(conn, tid)
    rng = random.Random(seed)
    out: list[tuple[tuple[int, XYZ], tuple[int, XYZ]]] = []
    while len(out) < n:
        a, b = rng.sample(nps, 2)
        if lo <= math.dist(a[1][:2], b[1][:2]) <= hi:
            out.append((a, b))
    return out


def _perceived(db: PlannerDb, box: Box | None, noise: RouteNoise | None) -> nx.DiGraph:
    """The directed graph of the edges query pgr_aStar gets, with its costs."""
    g = nx.DiGraph()
    edges = sql.SQL(db.edges_sql(box, noise))  # the planner composed it with psycopg.sql
    query = sql.SQL("SELECT id, source, target, cost, reverse_cost FROM ({}) q").format(edges)
    for eid, s, t, cost, rev in db.conn.execute(query).fetchall():
        g.add_edge(int(s), int(t), weight=float(cost), id=int(eid))
        if rev >= 0:
            g.add_edge(int(t), int(s), weight=float(rev), id=int(eid))
    return g


def _path_cost(g: nx.DiGraph, nodes: list[int]) -> float:
    return float(sum(g[u][v]["weight"] for u, v in pairwise(nodes)))


def test_zero_noise_runs_todays_queries_and_routes(
    conn: psycopg.Connection, altona: int, grid: int
) -> None:
    """sigma 0: the edges query is byte for byte today's, and A* and IIA* routes (with any
    route_noise_length) equal the noise-free ones; the default is 0."""
    assert run_noise(0.0, 100.0, 5) is None
    for tid in (altona, grid):
        db = PlannerDb(conn, tid)
        box = (0.0, 0.0, 5000.0, 5000.0)
        assert db.edges_sql(box, RouteNoise(0.0, 100.0, 5)) == db.edges_sql(box)
        assert db.edges_sql(None, RouteNoise(0.0, 0.0, 5)) == db.edges_sql(None)
        unit, real = db.frame.unit_m, db.frame.real_world
        plain = resolve(IIAParams(), unit, real_world=real)
        zero = resolve(IIAParams(route_noise=0.0, route_noise_length=37.0), unit, real_world=real)
        assert plain.route_noise == 0.0
        lo, hi = (200.0, 600.0) if tid == altona else (3000.0, 8000.0)
        for k, (a, b) in enumerate(_pairs(conn, tid, 6, lo, hi, seed=tid)):
            p0 = plan_iia(db, a[0], b[0], a[1], b[1], plain, k)
            p1 = plan_iia(db, a[0], b[0], a[1], b[1], zero, k)
            assert (p1.navpoints, p1.length, p1.cost) == (p0.navpoints, p0.length, p0.cost)
            s0 = plan_astar(db, a[0], b[0], a[1], b[1])
            s1 = plan_astar(db, a[0], b[0], a[1], b[1], run_noise(0.0, 100.0, k))
            assert (s1.navpoints, s1.cost) == (s0.navpoints, s0.cost)
        conn.rollback()


def test_perceived_costs_are_folded_lognormal_and_spatially_correlated(
    conn: psycopg.Connection, altona: int
) -> None:
    """Every perceived cost is the true cost × exp(sigma·|Z|) (reverse alike), |Z| of a
    standard normal (KS against the half-normal), fixed by (seed, edge); with a correlation
    length, edges close together are perceived alike."""
    db = PlannerDb(conn, altona)
    true = {(u, v): d["weight"] for u, v, d in _perceived(db, None, None).edges(data=True)}
    sigma = 0.4
    zs: dict[float, dict[int, float]] = {}
    for length in (0.0, 100.0):
        g = _perceived(db, None, RouteNoise(sigma, length, 11))
        z: dict[int, float] = {}
        for u, v, d in g.edges(data=True):
            ratio = d["weight"] / true[(u, v)]
            assert ratio >= 1.0
            zu = math.log(ratio) / sigma
            # both directions of an edge share its multiplier
            assert z.setdefault(d["id"], zu) == pytest.approx(zu, abs=1e-9)
        if length == 0:  # independent edges: one seed is an iid sample
            assert stats.kstest(list(z.values()), stats.halfnorm.cdf).pvalue > 0.01
        zs[length] = z
        again = _perceived(db, None, RouteNoise(sigma, length, 11))
        assert [d["weight"] for *_, d in again.edges(data=True)] == [
            d["weight"] for *_, d in g.edges(data=True)
        ]
        other = _perceived(db, None, RouteNoise(sigma, length, 12))
        assert (
            sum(
                a["weight"] != b["weight"]
                for (*_, a), (*_, b) in zip(g.edges(data=True), other.edges(data=True), strict=True)
            )
            > 0.9 * g.number_of_edges()
        )
    mids = {
        int(r[0]): (float(r[1]), float(r[2]))
        for r in conn.execute(
            "SELECT id, (x1 + x2) / 2, (y1 + y2) / 2 FROM iia_api.routing_edge WHERE terrain_id = %s",
            (altona,),
        ).fetchall()
    }
    ids = sorted(zs[0.0])
    xy = np.array([mids[i] for i in ids])
    d = np.hypot(xy[:, None, 0] - xy[None, :, 0], xy[:, None, 1] - xy[None, :, 1])
    near = np.argwhere((d > 0) & (d < 30.0))

    def near_corr(z: dict[int, float]) -> float:
        v = np.array([z[i] for i in ids])
        return float(np.corrcoef(v[near[:, 0]], v[near[:, 1]])[0, 1])

    assert len(near) > 500
    assert abs(near_corr(zs[0.0])) < 0.1  # independent edges
    assert near_corr(zs[100.0]) > 0.15  # half the variance of Z is the field's
    # with the field, an iid sample: edges at least 300 m apart, over seeds
    apart: list[int] = []
    for i, eid in enumerate(ids):
        if all(d[i, ids.index(j)] > 300.0 for j in apart):
            apart.append(eid)
    assert len(apart) >= 8
    sample = [
        math.log(d["weight"] / true[(u, v)]) / sigma
        for seed in range(100, 160)
        for u, v, d in _perceived(db, None, RouteNoise(sigma, 100.0, seed)).edges(data=True)
        if d["id"] in apart and true[(u, v)] > 0 and (u, v) == min((u, v), (v, u))
    ]
    assert stats.kstest(sample, stats.halfnorm.cdf).pvalue > 0.01


def test_noisy_astar_is_the_least_perceived_cost_path_measured_by_true_lengths(
    conn: psycopg.Connection, altona: int
) -> None:
    """With noise, A* returns the least perceived-cost path (networkx on the perceived
    graph), never shorter than the shortest path; its length and cost are the true ones."""
    db = PlannerDb(conn, altona)
    truth = graph(conn, altona)
    lengths = {
        (int(r[0]), int(r[1])): float(r[2])
        for r in conn.execute(
            "SELECT source, target, length FROM iia.reachspec WHERE terrain_id = %s", (altona,)
        ).fetchall()
    }
    changed = 0
    for k, (a, b) in enumerate(_pairs(conn, altona, 12, 300.0, 800.0, seed=4)):
        noise = RouteNoise(0.5, 100.0, 1000 + k)
        g = _perceived(db, None, noise)
        plan = plan_astar(db, a[0], b[0], a[1], b[1], noise)
        nodes = plan.navpoints
        assert _path_cost(g, nodes) == pytest.approx(
            nx.dijkstra_path_length(g, a[0], b[0]), rel=1e-9
        )
        assert plan.cost == pytest.approx(_path_cost(truth, nodes), rel=1e-9)
        walked = sum(lengths.get((u, v), lengths.get((v, u), math.nan)) for u, v in pairwise(nodes))
        assert plan.length == pytest.approx(walked, rel=1e-9)
        shortest = nx.dijkstra_path_length(truth, a[0], b[0])
        assert plan.cost >= shortest - 1e-9
        changed += plan.cost > shortest + 1e-6
    assert changed >= 3  # sigma 0.5 makes people leave the shortest path


def test_iia_segments_and_final_plan_with_perceived_costs(
    conn: psycopg.Connection, grid: int
) -> None:
    """Every segment of an IIA* route with noise is a least perceived-cost path inside its
    box (the final one on its box or the whole graph), seeded by the route's seed."""
    db = PlannerDb(conn, grid)
    p = resolve(IIAParams(route_noise=0.6), db.frame.unit_m)
    segments = 0
    for k, (a, b) in enumerate(_pairs(conn, grid, 4, 4000.0, 8000.0, seed=9)):
        plan = plan_iia(db, a[0], b[0], a[1], b[1], p, 50 + k)
        again = plan_iia(db, a[0], b[0], a[1], b[1], p, 50 + k)
        assert again.navpoints == plan.navpoints
        noise = RouteNoise(0.6, p.route_noise_length, 50 + k)
        for seg in plan.segments:
            g = _perceived(db, seg.box, noise)
            best = nx.dijkstra_path_length(g, seg.from_id, seg.target_id)
            assert _path_cost(g, seg.path) == pytest.approx(best, rel=1e-9)
            segments += 1
    assert segments >= 8


def test_route_request_takes_route_noise(conn: psycopg.Connection, altona: int) -> None:
    """The API's IIA* takes route_noise: stored with the run, the stored length the true
    one, and the same seed the same route."""
    (a, b), *_ = _pairs(conn, altona, 1, 400.0, 700.0, seed=21)
    ext: dict[int, str] = dict(
        conn.execute(
            "SELECT id, ext_id FROM iia.navpoint WHERE id = ANY(%s)", ([a[0], b[0]],)
        ).fetchall()
    )
    req = {
        "algorithm": "iia",
        "start": ext[a[0]],
        "destination": ext[b[0]],
        "params": {"td": 5000.0, "route_noise": 0.7},
        "seed": 3,
    }
    runs = [plan_and_store(conn, ALTONA_NAME, RouteRequest.model_validate(req)) for _ in (0, 1)]
    conn.commit()
    assert runs[0]["navpoints"] == runs[1]["navpoints"]
    stored = conn.execute(
        "SELECT params, length FROM iia.run WHERE id = %s", (runs[0]["run_id"],)
    ).fetchone()
    assert stored is not None
    assert stored[0]["route_noise"] == 0.7 and stored[0]["route_noise_length"] == 100.0
    assert stored[1] == pytest.approx(runs[0]["length"], rel=1e-12)


def test_batch_routes_with_route_noise_equal_single_routes(
    conn: psycopg.Connection, grid: int
) -> None:
    """The batch planner (its cached PlannerDb) plans noisy routes as a single request does."""
    from service.batch import BatchRequest, plan_batch

    name = conn.execute("SELECT name FROM iia.terrain WHERE id = %s", (grid,)).fetchone()
    assert name is not None
    ext = [
        str(r[0])
        for r in conn.execute(
            "SELECT ext_id FROM iia.navpoint WHERE terrain_id = %s ORDER BY id", (grid,)
        ).fetchall()
    ]
    routes = [
        {"start": ext[i], "destination": ext[j], "params": {"route_noise": 0.6}}
        for i, j in ((0, 399), (19, 380), (5, 250))
    ]
    batch = BatchRequest.model_validate({"routes": routes, "seed_base": 7})
    lines = list(plan_batch(conn, str(name[0]), batch))
    for i, (route, line) in enumerate(zip(routes, lines, strict=True)):
        single = plan_and_store(
            conn, str(name[0]), RouteRequest.model_validate({**route, "seed": 7 + i})
        )
        assert line["navpoints"] == single["navpoints"]
        assert line["length"] == pytest.approx(single["length"], rel=1e-12)
    conn.commit()
