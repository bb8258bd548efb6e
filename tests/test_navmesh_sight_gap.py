"""`iia load navmesh --sight-gap W`: unwalkable space narrower than W stops blocking sight
lines (an opening of the outside area, docs/navmesh.md), checked with the planner's own
occlusion test on a mesh with a strip, a hole and a wide unwalkable region of known sizes."""

from __future__ import annotations

import json
import math
from pathlib import Path

import psycopg
import pytest
import shapely
from typer.testing import CliRunner

from loaders.navmesh import NavmeshOptions, load_navmesh
from service.cli.main import app as cli
from service.errors import InvalidInput
from service.planner.queries import XYZ, PlannerDb
from tests.support.navmesh_maps import Vertex, write_pogamut

STRIP, HOLE = 40.0, 60.0


def rect(x0: float, y0: float, x1: float, y1: float) -> list[Vertex]:
    return [(x0, y0, 0.0), (x1, y0, 0.0), (x1, y1, 0.0), (x0, y1, 0.0)]


# Envelope 1500 × 600. A left block and a right block, 40 apart (the strip x 400–440,
# y 100–500), joined by a bottom and a top row; a 60 × 60 hole in the right block
# (x 640–700, y 270–330); a tower at the right end of the bottom row, so that a 500 × 500
# unwalkable region (x 900–1400, y 100–600) lies between the right block and the tower.
MESH: list[list[Vertex]] = [
    rect(0, 0, 1500, 100),  # bottom row
    rect(0, 500, 900, 600),  # top row
    rect(0, 100, 400, 500),  # left block
    rect(440, 100, 640, 500),  # the right block, around the hole
    rect(700, 100, 900, 500),
    rect(640, 100, 700, 270),
    rect(640, 330, 700, 500),
    rect(1400, 100, 1500, 600),  # tower
]
#: (from, to) sight lines: across the strip, through the hole, across the wide region.
ACROSS_STRIP: tuple[XYZ, XYZ] = ((300.0, 300.0, 0.0), (540.0, 300.0, 0.0))
THROUGH_HOLE: tuple[XYZ, XYZ] = ((600.0, 300.0, 0.0), (740.0, 300.0, 0.0))
ACROSS_WIDE: tuple[XYZ, XYZ] = ((850.0, 450.0, 0.0), (1450.0, 450.0, 0.0))
#: Inside the walkable area, past the strip's and the hole's corners: always in sight.
ON_MESH: tuple[XYZ, XYZ] = ((50.0, 50.0, 0.0), (1450.0, 550.0, 0.0))


@pytest.fixture(autouse=True)
def _rolled_back(conn: psycopg.Connection) -> None:
    """Open the test's transaction first: every load is then a savepoint, rolled back at the end."""
    conn.execute("SELECT 1")


def load(conn: psycopg.Connection, tmp_path: Path, name: str, gap: float | None) -> PlannerDb:
    """MESH loaded as terrain `name` (`gap` None: without the option), its planner db."""
    options = NavmeshOptions() if gap is None else NavmeshOptions(sight_gap=gap)
    load_navmesh(conn, name, write_pogamut(tmp_path / "m.navmesh", MESH), options)
    row = conn.execute("SELECT id FROM iia.terrain WHERE name = %s", (name,)).fetchone()
    assert row is not None
    return PlannerDb(conn, int(row[0]))


def in_sight(db: PlannerDb, line: tuple[XYZ, XYZ]) -> bool:
    return db.visible(line[0], [(1, line[1])]) == {1}


def obstacles(conn: psycopg.Connection, db: PlannerDb) -> shapely.Geometry:
    row = conn.execute(
        "SELECT ST_AsBinary(ST_Union(geom)) FROM iia.obstacle WHERE terrain_id = %s",
        (db.frame.id,),
    ).fetchone()
    assert row is not None
    return shapely.from_wkb(bytes(row[0]))


def test_the_mesh_is_one_graph(tmp_path: Path, conn: psycopg.Connection) -> None:
    report = load_navmesh(conn, "one", write_pogamut(tmp_path / "m.navmesh", MESH))
    assert report.counts["components_before_links"] == 1
    walkable = shapely.union_all([shapely.Polygon([v[:2] for v in p]) for p in MESH])
    for line in (ACROSS_STRIP, THROUGH_HOLE, ACROSS_WIDE):
        assert not walkable.covers(shapely.LineString([line[0][:2], line[1][:2]]))
    assert walkable.covers(shapely.LineString([ON_MESH[0][:2], (50.0, 550.0)]))


@pytest.mark.parametrize(
    ("gap", "strip", "hole"),
    [
        (0.0, False, False),
        (STRIP - 10, False, False),
        (STRIP + 10, True, False),  # wider than the strip, narrower than the hole
        (HOLE + 10, True, True),
        (200.0, True, True),
    ],
)
def test_what_narrower_than_the_gap_stops_blocking(
    gap: float, strip: bool, hole: bool, tmp_path: Path, conn: psycopg.Connection
) -> None:
    db = load(conn, tmp_path, f"gap{gap:g}", gap)
    assert in_sight(db, ACROSS_STRIP) is strip
    assert in_sight(db, THROUGH_HOLE) is hole
    assert not in_sight(db, ACROSS_WIDE)  # 500 wide: blocks at every gap tested
    # the opening only removes obstacles: a line on the mesh stays in sight
    assert db.visible(ON_MESH[0], [(1, (50.0, 550.0, 0.0)), (2, (1450.0, 50.0, 0.0))]) == {1, 2}


def test_zero_gap_is_the_default_rule(tmp_path: Path, conn: psycopg.Connection) -> None:
    default, zero = load(conn, tmp_path, "default", None), load(conn, tmp_path, "zero", 0.0)
    a, b = obstacles(conn, default), obstacles(conn, zero)
    assert a.equals(b) and a.area == pytest.approx(b.area, rel=1e-12)
    counts = [
        conn.execute(
            "SELECT count(*) FROM iia.obstacle WHERE terrain_id = %s", (db.frame.id,)
        ).fetchone()
        for db in (default, zero)
    ]
    assert counts[0] == counts[1]
    description = conn.execute(
        "SELECT description FROM iia.terrain WHERE id = %s", (zero.frame.id,)
    ).fetchone()
    assert description == ("navigation mesh m.navmesh (pogamut, 8 polygons)",)


def test_the_opening_removes_the_strip_and_the_hole(
    tmp_path: Path, conn: psycopg.Connection
) -> None:
    """Against the default's obstacles: the opened ones lie inside them, and what they lose is
    the strip and the hole, plus a corner at each of the wide region's two convex corners:
    (1 - π/4) r² for a disk of radius r = W/2, (1 - cos 45°) r² for the buffers' arcs of two
    segments a quarter (quad_segs 2)."""
    base = obstacles(conn, load(conn, tmp_path, "base", None))
    gap = HOLE + 10
    report = load_navmesh(
        conn, "open", write_pogamut(tmp_path / "o.navmesh", MESH), NavmeshOptions(sight_gap=gap)
    )
    assert any("sight gap 70" in m for m in report.messages)
    row = conn.execute("SELECT id, description FROM iia.terrain WHERE name = 'open'").fetchone()
    assert row is not None and row[1].endswith("; sight gap 70)")
    # the frame beyond the extent is kept wider than the gap: compare inside the default's
    opened = obstacles(conn, PlannerDb(conn, int(row[0]))).intersection(shapely.box(*base.bounds))
    assert opened.difference(base).area == pytest.approx(0.0, abs=1e-6)
    lost = base.area - opened.area - (STRIP * 400 + HOLE**2)
    r = gap / 2
    assert 2 * (1 - math.pi / 4) * r**2 < lost <= 2 * (1 - math.cos(math.pi / 4)) * r**2 + 1


@pytest.mark.parametrize("gap", [-1.0, math.nan, math.inf, 1e6])
def test_a_bad_gap_is_refused_and_stores_nothing(
    gap: float, tmp_path: Path, conn: psycopg.Connection
) -> None:
    with pytest.raises(InvalidInput) as err:
        load(conn, tmp_path, "bad", gap)
    assert err.value.field == "sight_gap"
    assert "sight_gap" in str(err.value)
    assert conn.execute("SELECT count(*) FROM iia.terrain WHERE name = 'bad'").fetchone() == (0,)


def test_the_cli_option(tmp_path: Path, database_url: str) -> None:
    path = write_pogamut(tmp_path / "m.navmesh", MESH)
    args = ["load", "navmesh", str(path), "--terrain", "cli-sight-gap", "--json"]
    bad = CliRunner().invoke(cli, [*args, "--sight-gap", "-5"])
    assert bad.exit_code == 2 and "sight_gap must be a finite number >= 0" in bad.output
    try:
        ok = CliRunner().invoke(cli, [*args, "--sight-gap", "70"])
        assert ok.exit_code == 0, ok.output
        assert "sight gap 70: unwalkable space narrower" in " ".join(
            json.loads(ok.stdout)["messages"]
        )
    finally:
        with psycopg.connect(database_url, autocommit=True) as c:
            c.execute("DELETE FROM iia.terrain WHERE name = 'cli-sight-gap'")
