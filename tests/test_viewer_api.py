"""The viewer's endpoints: a terrain's view, vector tiles (decoded and checked against the
grid's own geometry), caps and generalisation, a run's track and segments, GET /runs?config."""

from __future__ import annotations

from typing import Any

import mapbox_vector_tile
import psycopg
import pytest
from fastapi.testclient import TestClient

from service.attribution import OSM_ATTRIBUTION, OSM_ATTRIBUTION_HTML, OSM_COPYRIGHT_URL
from service.viewer.tiles import TileCaps, TileGrid, render_tile
from tests.support.graphs import Grid, ensure_grid

SPACING = 200.0


@pytest.fixture(scope="module")
def grid(database_url: str) -> Grid:
    wall = "POLYGON((500 500, 700 500, 700 700, 500 700, 500 500))"
    g = ensure_grid(database_url, "viewer_grid", 12, 10, obstacles=[wall])
    with psycopg.connect(database_url) as conn:
        conn.execute(
            "INSERT INTO iia.route_config (terrain_id, name, start_id, dest_id)"
            " SELECT %s, 'diagonal', a.id, b.id FROM iia.navpoint a, iia.navpoint b"
            " WHERE a.terrain_id = %s AND b.terrain_id = %s AND a.ext_id = 'g0_0'"
            "   AND b.ext_id = 'g11_9' ON CONFLICT DO NOTHING",
            (g.id, g.id, g.id),
        )
    return g


def _decode(data: bytes) -> dict[str, Any]:
    return mapbox_vector_tile.decode(data, default_options={"y_coord_down": True}) if data else {}


def _to_terrain(
    xy: list[float], bounds: tuple[float, float, float, float], extent: int
) -> tuple[float, float]:
    """Tile coordinates (y down) back to terrain coordinates."""
    x0, y0, x1, y1 = bounds
    return (x0 + xy[0] / extent * (x1 - x0), y1 - xy[1] / extent * (y1 - y0))


def _grid_points(g: Grid, conn: psycopg.Connection) -> dict[str, tuple[float, float]]:
    rows = conn.execute(
        "SELECT ext_id, ST_X(geom), ST_Y(geom) FROM iia.navpoint WHERE terrain_id = %s", (g.id,)
    ).fetchall()
    return {r[0]: (r[1], r[2]) for r in rows}


def test_view_describes_the_terrain_and_its_tile_grid(client: TestClient, grid: Grid) -> None:
    r = client.get(f"/terrains/{grid.name}/view")
    assert r.status_code == 200, r.text
    v = r.json()
    assert v["srid"] == 0 and v["proj4"] is None and v["osm"] is False
    assert v["attribution"] is None and v["backdrop_attribution"] is None
    assert v["extent"] == [0.0, 0.0, 11 * SPACING, 9 * SPACING]
    assert v["origin"] == [0.0, 0.0]
    x0, y0, size = v["tiles"]["grid"]
    # the level-0 tile holds the extent with a margin, centred on it
    assert size == pytest.approx(11 * SPACING * 1.1)
    assert x0 + size / 2 == pytest.approx(11 * SPACING / 2)
    assert y0 + size / 2 == pytest.approx(9 * SPACING / 2)
    assert v["tiles"]["url"].startswith("/terrains/{name}/tiles/{z}/{x}/{y}.mvt?grid=")
    assert v["configs"] == [
        {
            "name": "diagonal",
            "start": {"navpoint": "g0_0", "x": 0.0, "y": 0.0},
            "destination": {"navpoint": "g11_9", "x": 2200.0, "y": 1800.0},
        }
    ]
    assert client.get("/terrains/missing/view").status_code == 404


def test_view_of_a_georeferenced_terrain_has_its_projection(
    client: TestClient, database_url: str
) -> None:
    g = ensure_grid(
        database_url, "viewer_geo", 5, 5, spacing=10.0, unit_m=1.0, srid=32632,
        origin=(565_000.0, 5_933_000.0),
    )  # fmt: skip
    v = client.get(f"/terrains/{g.name}/view").json()
    assert v["georeferenced"] is True and v["osm"] is True
    assert "+proj=utm" in v["proj4"] and "+zone=32" in v["proj4"]
    assert v["attribution"] == OSM_ATTRIBUTION
    assert v["backdrop_attribution"] == OSM_ATTRIBUTION_HTML  # the backdrop's tiles
    assert f'<a href="{OSM_COPYRIGHT_URL}">OpenStreetMap</a> contributors' in OSM_ATTRIBUTION_HTML


def test_level0_tile_holds_every_edge_navpoint_and_obstacle(
    client: TestClient, grid: Grid, database_url: str
) -> None:
    v = client.get(f"/terrains/{grid.name}/view").json()
    gparam = ",".join(repr(x) for x in v["tiles"]["grid"])
    r = client.get(f"/terrains/{grid.name}/tiles/0/0/0.mvt", params={"grid": gparam})
    assert r.status_code == 200, r.text
    assert r.headers["content-type"] == "application/vnd.mapbox-vector-tile"
    with psycopg.connect(database_url) as conn:
        n_edges = conn.execute(
            "SELECT count(*) FROM iia.reachspec WHERE terrain_id = %s", (grid.id,)
        ).fetchone()[0]  # type: ignore[index]
        points = _grid_points(grid, conn)
    tile = _decode(r.content)
    assert int(r.headers["X-Reachspecs"]) == n_edges == len(tile["reachspec"]["features"])
    assert r.headers["X-Generalised"] == "0" and r.headers["X-Truncated"] == "0"
    # the obstacle at (600, 600) removed one navpoint and its four edges
    assert "g3_3" not in points and len(points) == 12 * 10 - 1
    assert n_edges == (11 * 10 + 12 * 9) - 4
    navs = tile["navpoint"]["features"]
    assert sorted(f["properties"]["ext_id"] for f in navs) == sorted(points)
    bounds = TileGrid.parse(gparam).bounds(0, 0, 0)
    quantum = bounds[2] - bounds[0]
    for f in navs:
        x, y = _to_terrain(f["geometry"]["coordinates"], bounds, tile["navpoint"]["extent"])
        px, py = points[f["properties"]["ext_id"]]
        assert abs(x - px) <= quantum / 4096 and abs(y - py) <= quantum / 4096
    assert int(r.headers["X-Obstacles"]) == 1 and len(tile["obstacle"]["features"]) == 1


def test_a_deeper_tile_holds_the_edges_that_reach_into_it(grid: Grid, database_url: str) -> None:
    g = TileGrid(-100.0, -100.0, 2400.0)
    with psycopg.connect(database_url) as conn:
        points = _grid_points(grid, conn)
        tile = render_tile(conn, grid.id, g, 2, 1, 2)  # x 500..1100, y 500..1100
        edges = conn.execute(
            "SELECT a.ext_id, b.ext_id FROM iia.reachspec r JOIN iia.navpoint a ON a.id = r.source"
            " JOIN iia.navpoint b ON b.id = r.target WHERE r.terrain_id = %s",
            (grid.id,),
        ).fetchall()
    x0, y0, x1, y1 = g.bounds(2, 1, 2)
    assert (x0, y0, x1, y1) == (500.0, 500.0, 1100.0, 1100.0)
    pad = (x1 - x0) * 64 / 4096
    # an axis-parallel edge reaches the buffered tile when its bbox overlaps it
    expected = 0
    for a, b in edges:
        (ax, ay), (bx, by) = points[a], points[b]
        if (
            min(ax, bx) <= x1 + pad
            and max(ax, bx) >= x0 - pad
            and min(ay, by) <= y1 + pad
            and max(ay, by) >= y0 - pad
        ):
            expected += 1
    decoded = _decode(tile.data)
    assert tile.reachspecs == expected == len(decoded["reachspec"]["features"])
    inside = [
        p for p in points.values() if x0 - pad <= p[0] <= x1 + pad and y0 - pad <= p[1] <= y1 + pad
    ]
    assert tile.navpoints == len(inside) == len(decoded["navpoint"]["features"])
    props = decoded["reachspec"]["features"][0]["properties"]
    assert props["two_way"] is True and props["cost_factor"] == 1.0


def test_dense_tiles_are_generalised_and_navpoints_left_out(grid: Grid, database_url: str) -> None:
    g = TileGrid(-100.0, -100.0, 2400.0)
    caps = TileCaps(reachspecs=50, scan=100, navpoints=30, obstacles=5)
    with psycopg.connect(database_url) as conn:
        tile = render_tile(conn, grid.id, g, 0, 0, 0, caps)
    assert tile.generalised and tile.truncated  # 214 edges > scan 100
    assert tile.navpoints is None
    decoded = _decode(tile.data)
    assert "navpoint" not in decoded
    assert decoded["reachspec"]["extent"] == 128
    assert 0 < tile.reachspecs == len(decoded["reachspec"]["features"]) <= 100
    # edges far shorter than a lattice step still show (snapped, not dropped)
    with psycopg.connect(database_url) as conn:
        far = render_tile(conn, grid.id, TileGrid(-100.0, -100.0, 96_000.0), 0, 0, 0, caps)
    assert far.generalised and far.reachspecs > 0
    # DISTINCT geometries only
    geoms = [str(f["geometry"]["coordinates"]) for f in decoded["reachspec"]["features"]]
    assert len(set(geoms)) == len(geoms)


def test_tile_errors(client: TestClient, grid: Grid) -> None:
    url = f"/terrains/{grid.name}/tiles"
    assert client.get(f"{url}/0/0/0.mvt").status_code == 422  # no grid
    for bad in ("1,2", "a,b,c", "0,0,-5", "0,0,nan", "0,0,1e300"):
        r = client.get(f"{url}/0/0/0.mvt", params={"grid": bad})
        assert r.status_code == 422 and r.json()["error"]["field"] == "grid", bad
    r = client.get(f"{url}/1/2/0.mvt", params={"grid": "0,0,10"})
    assert r.status_code == 422
    assert client.get(f"{url}/23/0/0.mvt", params={"grid": "0,0,10"}).status_code == 422
    assert client.get("/terrains/nope/tiles/0/0/0.mvt", params={"grid": "0,0,1"}).status_code == 404
    empty = client.get(f"{url}/3/0/0.mvt", params={"grid": "90000,90000,10"})
    assert empty.status_code == 200 and empty.content == b""


def test_track_segments_and_config_filter(client: TestClient, grid: Grid) -> None:
    body = {
        "config": "diagonal",
        "algorithm": "iia",
        "seed": 4,
        "params": {"td": 600, "rl": 300, "inc": 100},
    }
    run = client.post(f"/terrains/{grid.name}/routes", json=body).json()
    rid = run["run_id"]
    track = client.get(f"/runs/{rid}/track").json()
    assert track["kind"] == "planned" and track["samples"] == 0
    assert track["geometry"]["coordinates"] == [c[:2] for c in run["path"]["coordinates"]]
    segs = client.get(f"/runs/{rid}/segments").json()["segments"]
    assert [s["k"] for s in segs] == [s["k"] for s in run["segments"]]
    for mine, stored in zip(segs, run["segments"], strict=True):
        assert mine["box"] == stored["box"] and mine["target"]["navpoint"] == stored["target"]
        ext = {e: i for i, e in enumerate(stored["path"])}
        assert len(mine["path"]) == len(ext)
        i, j = (int(v) for v in stored["target"][1:].split("_"))
        assert mine["target"]["xy"] == [i * SPACING, j * SPACING]
        assert mine["path"][-1] == mine["target"]["xy"]
    # followed: the track is the samples, thinned on request
    client.post(f"/runs/{rid}/follow", json={"dt_ms": 250})
    full = client.get(f"/runs/{rid}/track").json()
    assert full["kind"] == "observed" and full["points"] == full["samples"] > 10
    thin = client.get(f"/runs/{rid}/track", params={"max_points": 5}).json()
    assert thin["points"] <= 6 and thin["step"] > 1
    assert thin["geometry"]["coordinates"][0] == full["geometry"]["coordinates"][0]
    assert thin["geometry"]["coordinates"][-1] == full["geometry"]["coordinates"][-1]
    listed = client.get("/runs", params={"terrain": grid.name, "config": "diagonal"}).json()
    assert rid in [r["run_id"] for r in listed]
    mine = next(r for r in listed if r["run_id"] == rid)
    assert mine["route_config"] == "diagonal" and mine["observations"] is True
    none = client.get("/runs", params={"terrain": grid.name, "config": "nope"}).json()
    assert none == []
    assert client.get("/runs/999999999/track").status_code == 404
    assert client.get("/runs/999999999/segments").status_code == 404


def test_viewer_page_is_served(client: TestClient) -> None:
    r = client.get("/viewer/")
    assert r.status_code == 200 and "<title>" in r.text and "/viewer/vendor/ol/ol.js" in r.text
    assert client.get("/viewer", follow_redirects=False).status_code in (302, 307)
    js = client.get("/viewer/vendor/ol/ol.js")
    assert js.status_code == 200 and len(js.content) > 500_000
    assert "BSD" in client.get("/viewer/vendor/ol/LICENSE.md").text
