"""Hexagonal pathnode grid: geometry of the pattern, obstacles, connectivity, re-snapped configs."""

from __future__ import annotations

import json
import math
from pathlib import Path

import psycopg
import pytest
from typer.testing import CliRunner

from loaders.configs import load_configs
from loaders.hexgrid import build_hexgrid
from loaders.navgraph import load_navgraph
from loaders.osm import load_osm
from service.cli.main import app
from service.errors import InvalidInput, NotFound
from tests.test_load_osm import HELSINKI

SPACING = 10.0
# In a square of side 100 at spacing 10, a cell of the triangular lattice has area s²·√3/2.
CELL = SPACING**2 * math.sqrt(3) / 2


def square_terrain(conn: psycopg.Connection, tmp_path: Path, name: str) -> None:
    """Corners (0,0)…(100,100), a 20x20 obstacle in the middle, a route configuration."""
    nav = [{"id": f"c{k}", "x": x, "y": y} for k, (x, y) in
           enumerate([(0, 0), (100, 0), (0, 100), (100, 100)])]  # fmt: skip
    reach = [{"from": "c0", "to": "c1"}, {"from": "c2", "to": "c3"}]
    path = tmp_path / "sq.json"
    path.write_text(json.dumps({"navpoints": nav, "reachspecs": reach,
                                "terrain": {"unit_m": 1, "walk_speed": 1.4}}))  # fmt: skip
    load_navgraph(conn, name, path)
    with conn.transaction():
        conn.execute(
            "INSERT INTO iia.obstacle (terrain_id, ext_id, geom) SELECT id, 'box',"
            " 'MULTIPOLYGON(((40 40,60 40,60 60,40 60,40 40)))' FROM iia.terrain WHERE name = %s",
            (name,),
        )
    cfg = tmp_path / "cfg.csv"
    cfg.write_text("name,start,destination\ndiag,c0,c3\n")
    load_configs(conn, name, cfg)


def grid_facts(conn: psycopg.Connection, name: str, clearance: float = 0) -> dict[str, float]:
    row = conn.execute("""
        WITH t AS (SELECT id FROM iia.terrain WHERE name = %(n)s),
        deg AS (SELECT n.id, count(r.id) AS d FROM iia.navpoint n
                LEFT JOIN iia.reachspec r ON n.id IN (r.source, r.target)
                WHERE n.terrain_id = (SELECT id FROM t) GROUP BY n.id)
        SELECT (SELECT count(*) FROM iia.navpoint WHERE terrain_id = (SELECT id FROM t)),
               (SELECT count(*) FROM iia.reachspec WHERE terrain_id = (SELECT id FROM t)),
               (SELECT max(abs(length - %(s)s)) FROM iia.reachspec
                 WHERE terrain_id = (SELECT id FROM t)),
               (SELECT max(d) FROM deg),
               (SELECT count(*) FROM iia.navpoint n JOIN iia.obstacle o
                  ON o.terrain_id = n.terrain_id AND ST_DWithin(n.geom, o.geom, %(c)s)
                 WHERE n.terrain_id = (SELECT id FROM t)),
               (SELECT count(*) FROM iia.reachspec r JOIN iia.obstacle o
                  ON o.terrain_id = r.terrain_id AND ST_DWithin(r.geom, o.geom, %(c)s)
                 WHERE r.terrain_id = (SELECT id FROM t)),
               (SELECT count(*) FROM iia.obstacle WHERE terrain_id = (SELECT id FROM t))
        """, {"n": name, "s": SPACING, "c": clearance * (1 - 1e-9)}).fetchone()  # fmt: skip
    assert row is not None
    keys = ["navpoints", "reachspecs", "length_error", "max_degree", "navpoints_hit",
            "reachspecs_hit", "obstacles"]  # fmt: skip
    return dict(zip(keys, row, strict=True))


def test_square_grid_is_hexagonal_and_avoids_the_obstacle(
    tmp_path: Path, conn: psycopg.Connection
) -> None:
    square_terrain(conn, tmp_path, "hex-square")
    report = build_hexgrid(conn, "hex-square", SPACING)
    facts = grid_facts(conn, "hex-square")
    assert facts["navpoints"] == report.counts["navpoints"]
    # free area 100² − 20², about one navpoint per cell (boundary effects: ±10 %)
    assert abs(report.counts["navpoints"] - (100**2 - 20**2) / CELL) < 0.1 * 9600 / CELL
    assert facts["length_error"] < 1e-9 and facts["max_degree"] == 6
    assert facts["navpoints_hit"] == 0 and facts["reachspecs_hit"] == 0
    assert facts["obstacles"] == 1
    # the corners' graph is gone; the route configuration now joins the grid navpoints
    # nearest (0, 0) and (100, 100)
    row = conn.execute("""
        SELECT s.ext_id, d.ext_id,
               (SELECT min(ST_Distance(n.geom, 'POINT(0 0)')) FROM iia.navpoint n
                 WHERE n.terrain_id = c.terrain_id) - ST_Distance(s.geom, 'POINT(0 0)'),
               (SELECT min(ST_Distance(n.geom, 'POINT(100 100)')) FROM iia.navpoint n
                 WHERE n.terrain_id = c.terrain_id) - ST_Distance(d.geom, 'POINT(100 100)')
        FROM iia.route_config c JOIN iia.navpoint s ON s.id = c.start_id
        JOIN iia.navpoint d ON d.id = c.dest_id
        JOIN iia.terrain t ON t.id = c.terrain_id WHERE t.name = 'hex-square'""").fetchone()
    assert row is not None and row[0].startswith("hex/") and row[1].startswith("hex/")
    assert row[2] == 0 and row[3] == 0
    assert report.counts["route_configs_resnapped"] == 1
    # one component: the free space around the box is wide (≥ 40) compared with the spacing
    comps = conn.execute(
        "SELECT count(DISTINCT component) FROM iia_api.terrain_components("
        "(SELECT id FROM iia.terrain WHERE name = 'hex-square'))").fetchone()  # fmt: skip
    assert comps == (1,)


def test_clearance_rotation_and_rebuild(tmp_path: Path, conn: psycopg.Connection) -> None:
    square_terrain(conn, tmp_path, "hex-clear")
    build_hexgrid(conn, "hex-clear", SPACING)
    plain = grid_facts(conn, "hex-clear")
    report = build_hexgrid(conn, "hex-clear", SPACING, clearance=7, rotation_deg=30)
    facts = grid_facts(conn, "hex-clear", clearance=7)
    assert facts["navpoints_hit"] == 0 and facts["reachspecs_hit"] == 0
    assert facts["length_error"] < 1e-9
    assert isinstance(plain["navpoints"], int) and facts["navpoints"] < plain["navpoints"]
    assert report.counts["route_configs_resnapped"] == 1
    radius = conn.execute(
        "SELECT DISTINCT r.collision_radius FROM iia.reachspec r JOIN"
        " iia.terrain t ON t.id = r.terrain_id WHERE t.name = 'hex-clear'"
    )
    assert radius.fetchall() == [(7.0,)]


def test_walkable_polygon_and_dropped_config(tmp_path: Path, conn: psycopg.Connection) -> None:
    square_terrain(conn, tmp_path, "hex-walk")
    area = tmp_path / "walk.geojson"
    area.write_text(
        json.dumps(
            {
                "type": "FeatureCollection",
                "features": [
                    {
                        "type": "Feature",
                        "properties": {},
                        "geometry": {
                            "type": "Polygon",
                            "coordinates": [[[0, 0], [30, 0], [30, 30], [0, 30], [0, 0]]],
                        },
                    }
                ],
            }
        )
    )
    # the configuration's destination (100, 100) and start (0, 0) snap to distinct navpoints
    # of the small square, so it stays; with a one-point area it is dropped
    report = build_hexgrid(conn, "hex-walk", SPACING, walkable=area)
    extent = conn.execute(
        "SELECT ST_XMax(ST_Extent(n.geom)), ST_YMax(ST_Extent(n.geom)) FROM iia.navpoint n"
        " JOIN iia.terrain t ON t.id = n.terrain_id WHERE t.name = 'hex-walk'"
    ).fetchone()
    assert extent is not None and extent[0] <= 30 and extent[1] <= 30
    assert report.counts["route_configs_resnapped"] == 1
    tiny = tmp_path / "tiny.geojson"
    tiny.write_text(
        json.dumps(
            {"type": "Polygon", "coordinates": [[[49, 0], [52, 0], [52, 3], [49, 3], [49, 0]]]}
        )
    )
    report = build_hexgrid(conn, "hex-walk", SPACING, walkable=tiny)
    assert report.counts["navpoints"] == 1 and report.dropped["route_configs"] == 1
    assert "dropped" in report.messages[0]


def test_bad_arguments(tmp_path: Path, conn: psycopg.Connection) -> None:
    with pytest.raises(NotFound):
        build_hexgrid(conn, "no-such-terrain", 5)
    square_terrain(conn, tmp_path, "hex-bad")
    with pytest.raises(InvalidInput, match="spacing must be a positive"):
        build_hexgrid(conn, "hex-bad", 0)
    with pytest.raises(InvalidInput, match="more than"):
        build_hexgrid(conn, "hex-bad", 0.01)
    before = grid_facts(conn, "hex-bad")
    line = tmp_path / "line.geojson"
    line.write_text('{"type": "LineString", "coordinates": [[0, 0], [1, 1]]}')
    result = CliRunner().invoke(app, ["build", "hexgrid", "--terrain", "hex-bad", "--spacing",
                                      "10", "--walkable", str(line)])  # fmt: skip
    assert result.exit_code == 2 and "not LineString" in result.stderr
    assert grid_facts(conn, "hex-bad") == before


@pytest.fixture(scope="module")
def helsinki_grid(database_url: str) -> str:
    with psycopg.connect(database_url) as c:
        load_osm(c, "helsinki-hex", HELSINKI)
        result = CliRunner().invoke(app, ["build", "hexgrid", "--terrain", "helsinki-hex",
                                          "--spacing", str(SPACING), "--json"])  # fmt: skip
        assert result.exit_code == 0, result.output
    return "helsinki-hex"


def test_helsinki_grid_avoids_buildings(helsinki_grid: str, conn: psycopg.Connection) -> None:
    facts = grid_facts(conn, helsinki_grid)
    assert facts["navpoints_hit"] == 0 and facts["reachspecs_hit"] == 0
    assert facts["obstacles"] == 446 and facts["length_error"] < 1e-6
    assert isinstance(facts["navpoints"], int) and facts["navpoints"] > 10_000


def test_helsinki_grid_is_connected_where_free_space_is(
    helsinki_grid: str, conn: psycopg.Connection
) -> None:
    """Within each connected part of the free space eroded by the spacing (every point of it
    has a free disk of radius `spacing` around it), all grid navpoints form one component.

    Free space F = the grid's extent minus the obstacles. Proof sketch: a path inside a part
    crosses lattice cells whose centres are lattice neighbours, and each such segment lies in
    the free disk around the path's crossing point, so it is a reachspec.
    """
    rows = conn.execute("""
        WITH t AS (SELECT id FROM iia.terrain WHERE name = %(n)s),
        ext AS (SELECT ST_SetSRID(ST_Extent(geom)::geometry, 32635) AS g FROM iia.navpoint
                WHERE terrain_id = (SELECT id FROM t)),
        free AS (SELECT ST_Difference(ext.g, (SELECT ST_Union(geom) FROM iia.obstacle
                                              WHERE terrain_id = (SELECT id FROM t))) AS g
                 FROM ext),
        parts AS (SELECT (ST_Dump(ST_Buffer(g, -%(s)s))).geom AS g FROM free),
        comp AS (SELECT c.navpoint_id, c.component
                 FROM iia_api.terrain_components((SELECT id FROM t)) c)
        SELECT p.g IS NOT NULL, count(DISTINCT comp.component), count(*)
        FROM parts p JOIN iia.navpoint n ON ST_Intersects(p.g, n.geom)
        JOIN comp ON comp.navpoint_id = n.id
        WHERE n.terrain_id = (SELECT id FROM t)
        GROUP BY p.g
        """, {"n": helsinki_grid, "s": SPACING}).fetchall()  # fmt: skip
    assert rows, "the eroded free space holds navpoints"
    # the 10 m grid: 24 such parts (streets, squares, larger courtyards), the largest with
    # most of the grid
    assert len(rows) > 10 and max(r[2] for r in rows) > 5_000
    assert all(r[1] == 1 for r in rows), [r[1:] for r in rows if r[1] != 1]
