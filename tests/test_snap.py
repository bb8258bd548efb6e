"""Snapping coordinates to the nearest navpoint: confined to its terrain (also among terrains
of other SRIDs that share its coordinates), an index walk, and refused beyond a limit."""

from __future__ import annotations

import json
import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import psycopg
import pytest
from fastapi.testclient import TestClient
from typer.testing import CliRunner

from loaders.configs import load_configs
from service.app import create_app
from service.cli.main import app
from service.errors import LoadError
from service.settings import Settings
from tests.support.graphs import Grid, ensure_grid, insert_grid

UTM = (565_000.0, 5_933_000.0)  # EPSG:32632, Hamburg
NEAR = "SELECT ext_id, distance FROM iia_api.nearest_navpoint(%s, %s, %s)"


@pytest.fixture(scope="module")
def game(database_url: str) -> Grid:
    """A UT2004 terrain (srid 0, unreal units) around the origin."""
    return ensure_grid(database_url, "snap-game", 10, 10, spacing=200.0)


@pytest.fixture(scope="module")
def utm(database_url: str) -> Grid:
    """A metric UTM terrain (EPSG:32632) in Hamburg."""
    return ensure_grid(database_url, "snap-utm", 10, 10, spacing=10.0, unit_m=1.0, srid=32632,
                       origin=UTM)  # fmt: skip


@pytest.fixture(scope="module")
def overlap(database_url: str, game: Grid) -> Grid:
    """Another SRID at the game terrain's coordinates, its points between the game's."""
    return ensure_grid(database_url, "snap-overlap", 10, 10, spacing=200.0, unit_m=1.0,
                       srid=25832, origin=(100.0, 100.0))  # fmt: skip


def brute_nearest(g: Grid, x: float, y: float) -> tuple[str, float]:
    """The nearest grid point by exhaustive search in Python (ties: the lowest id, i.e. the
    first in (i, j) order, as the grids are inserted)."""
    best = min(
        (math.dist((x, y), (g.origin[0] + i * g.spacing, g.origin[1] + j * g.spacing)), i, j)
         for i in range(g.n) for j in range(g.m)
    )  # fmt: skip
    return Grid.ext(best[1], best[2]), best[0]


POINTS = [(9.93, 53.55), (150.0, 150.0), (333.3, 1234.5), (-5000.0, 77.0), (*UTM,),
          (UTM[0] + 44.9, UTM[1] + 3.0), (1e7, -1e7)]  # fmt: skip


@pytest.mark.parametrize("name", ["game", "utm", "overlap"])
def test_nearest_is_its_own_terrains_across_srids(
    name: str, request: pytest.FixtureRequest, conn: psycopg.Connection, overlap: Grid,
    utm: Grid,
) -> None:  # fmt: skip
    """Lat/lon on the UTM terrain, UTM on the game terrain, a point between the game's and the
    overlapping terrain's navpoints: each answers its own terrain's nearest navpoint exactly.
    (The previous form raised `ST_Distance: Operation on mixed SRID geometries` as soon as its
    index walk met another SRID's navpoint.)"""
    g: Grid = request.getfixturevalue(name)
    for x, y in POINTS:
        ext, dist = conn.execute(NEAR, (g.id, x, y)).fetchone()  # type: ignore[misc]
        want_ext, want_dist = brute_nearest(g, x, y)
        assert (ext, dist) == (want_ext, pytest.approx(want_dist, rel=1e-12)), (x, y)


def _plan(conn: psycopg.Connection, tid: int, x: float, y: float) -> list[dict[str, Any]]:
    """The executed plan's nodes, depth first."""
    row = conn.execute(
        "EXPLAIN (ANALYZE, COSTS OFF, TIMING OFF, FORMAT JSON)"
        " SELECT * FROM iia_api.nearest_navpoint(%s, %s, %s)", (tid, x, y)).fetchone()  # fmt: skip
    assert row is not None
    nodes: list[dict[str, Any]] = []

    def walk(node: dict[str, Any]) -> None:
        nodes.append(node)
        for child in node.get("Plans", []):
            walk(child)

    walk((row[0] if isinstance(row[0], list) else json.loads(row[0]))[0]["Plan"])
    return nodes


def _scans(nodes: list[dict[str, Any]]) -> tuple[dict[str, Any], dict[str, Any]]:
    """The KNN walk of navpoint_geom_gix and the call of the box query (the fallback)."""
    scans = [n for n in nodes if n["Node Type"] == "Index Scan"
             and n.get("Index Name") == "navpoint_geom_gix"]  # fmt: skip
    assert len(scans) == 1 and "<#>" in scans[0]["Order By"], nodes
    box = [n for n in nodes if n.get("Function Name") == "nearest_navpoint_in_box"]
    assert len(box) == 1, nodes
    return scans[0], box[0]


@pytest.mark.parametrize(("x", "y"), [(150.0, 150.0), (9.93, 53.55), (333.3, 1234.5), (1e7, 0)])
def test_nearest_walks_the_gist_index_of_its_terrain(
    conn: psycopg.Connection, game: Grid, overlap: Grid, x: float, y: float
) -> None:
    """A KNN walk of navpoint_geom_gix (`<#>`) filtered to the terrain that stops after 16
    candidates, also far outside the terrain and with an overlapping terrain of another SRID
    in every box; the box query (the fallback for a ring of 16 equidistant candidates) does
    not run. No scan of the navpoints. (For a terrain this small among many navpoints of others
    the planner may rightly take the terrain's rows by the btree of (terrain_id, ext_id) and
    sort them, which is exact too; with sorting priced out the walk must be there. A large
    terrain gets it unforced: bench/bench_nearest.py checks its plan.)"""
    conn.execute("SET LOCAL enable_sort = off")
    conn.execute("SET LOCAL jit = off")
    nodes = _plan(conn, overlap.id, x, y)
    # no scan of the navpoints (the terrain's own row may be read either way: a few rows)
    seq = [n for n in nodes if "Seq Scan" in n["Node Type"]]
    assert [n.get("Relation Name") for n in seq if n.get("Relation Name") != "terrain"] == []
    knn, box = _scans(nodes)
    assert f"terrain_id = {overlap.id}" in knn["Filter"], knn
    assert knn["Actual Rows"] == 16 and knn["Actual Loops"] == 1
    assert box["Actual Loops"] == 0


def test_a_ring_of_equidistant_candidates_takes_the_box_query(conn: psycopg.Connection) -> None:
    """20 navpoints at one position (their box distances all equal the exact one): the
    candidates cannot rule out a 17th, so the box query decides, and the lowest id wins."""
    ring = insert_grid(conn, "snap-ring", 5, 5, spacing=10.0)
    conn.execute(
        "INSERT INTO iia.navpoint (terrain_id, ext_id, geom) SELECT %s, 'dup' || k,"
        " ST_MakePoint(15, 15, 0) FROM generate_series(1, 20) AS k ORDER BY k", (ring.id,))  # fmt: skip
    conn.execute("ANALYZE iia.navpoint")
    assert conn.execute(NEAR, (ring.id, 15.0, 15.0)).fetchone() == ("dup1", 0.0)
    assert conn.execute(NEAR, (ring.id, 16.0, 15.0)).fetchone() == ("dup1", 1.0)
    box = [n for n in _plan(conn, ring.id, 16.0, 15.0)
           if n.get("Function Name") == "nearest_navpoint_in_box"]  # fmt: skip
    assert box[0]["Actual Loops"] == 1 and box[0]["Actual Rows"] == 1


def test_the_default_limit(conn: psycopg.Connection, database_url: str, game: Grid,
                           utm: Grid) -> None:  # fmt: skip
    """10 % of the extent's diagonal, at least 100 m in the terrain's units."""
    limit = "SELECT iia_api.snap_limit(%s)"
    game_floor = 100.0 / 0.01905  # 5249 uu; the extent's 10 %: 0.1 · 1800 · √2 = 254.6
    assert conn.execute(limit, (game.id,)).fetchone()[0] == pytest.approx(game_floor)  # type: ignore[index]
    assert conn.execute(limit, (utm.id,)).fetchone()[0] == pytest.approx(100.0)  # type: ignore[index]
    big = ensure_grid(database_url, "snap-big", 11, 3, spacing=300.0, unit_m=1.0, srid=32632)
    diagonal = math.hypot(10 * 300.0, 2 * 300.0)
    assert conn.execute(limit, (big.id,)).fetchone()[0] == pytest.approx(0.1 * diagonal)  # type: ignore[index]


@pytest.fixture(scope="module")
def client(settings: Settings) -> Iterator[TestClient]:
    with TestClient(create_app(settings)) as c:
        yield c


def test_route_by_far_coordinates_is_422_with_the_distance(client: TestClient,
                                                           utm: Grid) -> None:  # fmt: skip
    """Longitude/latitude sent to a UTM terrain: a 422 that says how far, not a 500."""
    body = {"start": {"x": 9.93, "y": 53.55}, "destination": "g9_9", "algorithm": "astar"}
    r = client.post(f"/terrains/{utm.name}/routes", json=body)
    assert r.status_code == 422, r.text
    err = r.json()["error"]
    far = math.dist((9.93, 53.55), UTM)
    assert err["field"] == "start" and err["navpoint"] == "g0_0"
    assert err["distance"] == pytest.approx(far) and err["max_snap_distance"] == pytest.approx(100)
    assert f"{far:,.1f} terrain units" in err["message"] and "EPSG:32632" in err["message"]
    assert "max_snap_distance" in err["message"]
    # within the default (50 m away) it snaps; a larger limit lets a far snap through
    near = {"start": {"x": UTM[0] - 50, "y": UTM[1]}, "destination": "g9_9", "algorithm": "astar"}
    ok = client.post(f"/terrains/{utm.name}/routes", json=near)
    assert ok.status_code == 201, ok.text
    assert ok.json()["params"]["snap"]["start"]["distance"] == pytest.approx(50)
    r = client.post(f"/terrains/{utm.name}/routes", json={**body, "max_snap_distance": 1e7})
    assert r.status_code == 201, r.text
    r = client.post(f"/terrains/{utm.name}/routes", json={**near, "max_snap_distance": 49.9})
    assert r.status_code == 422 and r.json()["error"]["max_snap_distance"] == 49.9


def _stored_configs(conn: psycopg.Connection, tid: int) -> int:
    row = conn.execute("SELECT count(*) FROM iia.route_config WHERE terrain_id = %s", (tid,))
    return int(row.fetchone()[0])  # type: ignore[index]


def test_configs_by_far_coordinates_are_refused(tmp_path: Path, conn: psycopg.Connection,
                                                utm: Grid) -> None:  # fmt: skip
    path = tmp_path / "far.csv"
    path.write_text(f"name,start_x,start_y,dest_x,dest_y\nok,{UTM[0]},{UTM[1]},{UTM[0] + 90},"
                    f"{UTM[1]}\nfar,{UTM[0] + 90},{UTM[1]},10.0,53.55\n")  # fmt: skip
    before = _stored_configs(conn, utm.id)
    far = f"{math.dist((10.0, 53.55), UTM):,.1f}"
    with pytest.raises(LoadError, match=r"far\.csv:3: field 'dest_x': the nearest navpoint to "
                       rf"\(10, 53\.55\) is 'g0_0', {far} terrain units"):  # fmt: skip
        load_configs(conn, utm.name, path)
    conn.rollback()
    assert _stored_configs(conn, utm.id) == before
    cli = CliRunner().invoke(app, ["load", "configs", "--terrain", utm.name, str(path)])
    assert cli.exit_code == 2
    assert "a larger --max-snap-distance allows a longer snap" in cli.stderr
    report = load_configs(conn, utm.name, path, max_snap_distance=6e6)
    assert report.counts["created"] == 2
