"""A* and IIA* on the real Altona OSM terrain (metric, UTM): optimality against networkx, A* as
IIA*'s special case, and IIA* routes longer than A* over 50 seeds."""

from __future__ import annotations

import random
import statistics
from itertools import pairwise
from typing import Any

import networkx as nx
import psycopg
import pytest

from service.routing import RouteRequest, plan_and_store
from tests.conftest import DATA
from tests.support.graphs import ensure_altona, graph, navpoint_ids

ALTONA_NAME = "altona-planner"

ALTONA = DATA / "osm" / "altona-walkable.overpass.json"


@pytest.fixture(scope="session")
def altona(database_url: str) -> int:
    return ensure_altona(database_url, str(ALTONA), ALTONA_NAME)


def _plan(conn: psycopg.Connection, **fields: Any) -> dict[str, Any]:
    return plan_and_store(conn, ALTONA_NAME, RouteRequest.model_validate(fields))


def _pair(conn: psycopg.Connection, tid: int, distance: float) -> tuple[str, str]:
    """The navpoint nearest the terrain's centre, and the one about `distance` m from it."""
    row = conn.execute(
        "WITH c AS (SELECT n.ext_id, n.geom FROM iia.navpoint n WHERE n.terrain_id = %(t)s"
        "  ORDER BY n.geom <-> (SELECT ST_Centroid(ST_Collect(geom)) FROM iia.navpoint"
        "   WHERE terrain_id = %(t)s), n.id LIMIT 1)"
        " SELECT c.ext_id, n.ext_id FROM c, iia.navpoint n WHERE n.terrain_id = %(t)s"
        " ORDER BY abs(ST_Distance(n.geom, c.geom) - %(d)s), n.id LIMIT 1",
        {"t": tid, "d": distance},
    ).fetchone()
    assert row is not None
    return str(row[0]), str(row[1])


def test_astar_cost_equals_networkx_on_altona(altona: int, conn: psycopg.Connection) -> None:
    g = graph(conn, altona)
    ids = navpoint_ids(conn, altona)
    rng = random.Random(3)
    ext = sorted(ids)
    for _ in range(10):
        a, b = rng.sample(ext, 2)
        route = _plan(conn, algorithm="astar", start=a, destination=b)
        expected = nx.dijkstra_path_length(g, ids[a], ids[b])
        assert route["cost"] == pytest.approx(expected, rel=1e-9)
        nav = [ids[e] for e in route["navpoints"]]
        assert nav[0] == ids[a] and nav[-1] == ids[b]
        assert all(g.has_edge(u, v) for u, v in pairwise(nav))


def test_iia_with_td_beyond_the_diameter_is_astar_on_altona(
    altona: int, conn: psycopg.Connection
) -> None:
    a, b = _pair(conn, altona, 600.0)
    astar = _plan(conn, algorithm="astar", start=a, destination=b)
    iia = _plan(conn, start=a, destination=b, seed=4, params={"td": 5000.0})
    assert iia["navpoints"] == astar["navpoints"]
    assert iia["path_wgs84"]["coordinates"][0][1] == pytest.approx(53.55, abs=0.01)


def test_iia_routes_are_longer_than_astar_over_50_seeds(
    altona: int, conn: psycopg.Connection
) -> None:
    a, b = _pair(conn, altona, 250.0)
    astar = _plan(conn, algorithm="astar", start=a, destination=b)
    sl = astar["straight_line_distance"]
    cd_astar = astar["length"] / sl
    cds = []
    for seed in range(50):
        route = _plan(conn, start=a, destination=b, seed=seed)
        assert route["navpoints"][0] == a and route["navpoints"][-1] == b
        assert route["length"] >= astar["length"] - 1e-6  # nothing beats the shortest path
        cds.append(route["length"] / sl)
    assert statistics.mean(cds) > 1.2 * cd_astar
    assert statistics.median(cds) > cd_astar
    assert len({round(c, 6) for c in cds}) > 40  # the seeds give different routes
