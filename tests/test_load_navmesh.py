"""`iia load navmesh`: synthetic Pogamut and OBJ meshes; the navgraph checked against shapely
and networkx, jump links, the walkable area blocking sight lines, errors with line numbers."""

from __future__ import annotations

import itertools
from pathlib import Path

import networkx as nx
import psycopg
import pytest
import shapely

from loaders.navmesh import NavmeshOptions, load_navmesh
from service.errors import Conflict, LoadError
from service.planner.iia import plan_astar
from service.planner.queries import PlannerDb
from tests.support.graphs import graph, navpoint_ids, navpoint_positions
from tests.support.navmesh_maps import write_pogamut

Poly = list[tuple[float, float, float]]


@pytest.fixture(autouse=True)
def _rolled_back(conn: psycopg.Connection) -> None:
    """Open the test's transaction first: every load is then a savepoint, rolled back at the end."""
    conn.execute("SELECT 1")


def pogamut(path: Path, polys: list[Poly]) -> Path:
    """A .navmesh file with one vertex line per distinct vertex and 0-based `p` lines."""
    return write_pogamut(path, polys)


def obj_tiles(path: Path, polys: list[Poly]) -> Path:
    """An OBJ file, y-up, each face with its own vertices (as tiled exports write them), the
    faces in `a/b/c` and negative forms alternately."""
    lines = ["o navmesh", "vt 0 0"]
    for k, poly in enumerate(polys):
        for x, y, z in poly:
            lines.append(f"v {x} {z} {-y}")  # z up in the terrain → y up in the file
        n = len(poly)
        if k % 2:
            lines.append("f " + " ".join(str(-(n - i)) for i in range(n)))
        else:
            first = sum(len(p) for p in polys[:k]) + 1
            lines.append("f " + " ".join(f"{first + i}/1/1" for i in range(n)))
    path.write_text("\n".join(lines) + "\n")
    return path


def square(x: float, y: float, size: float = 100.0, z: float = 0.0) -> Poly:
    return [(x, y, z), (x + size, y, z), (x + size, y + size, z), (x, y + size, z)]


# Shared edge (A, B), T-junction (C's bottom edge on part of A's top edge), vertex-only
# contacts (C and B at (100, 100); D and B at (200, 100)).
MIXED: list[Poly] = [
    square(0, 0),
    square(100, 0),
    [(50, 100, 0), (100, 100, 0), (100, 150, 0), (50, 150, 0)],
    square(200, 100),
]


def expected_portals(polys: list[Poly]) -> dict[tuple[int, int], shapely.Geometry]:
    """Touching pairs by shapely (exact coordinates): their common boundary."""
    shapes = [shapely.Polygon([v[:2] for v in p]) for p in polys]
    out = {}
    for a, b in itertools.combinations(range(len(shapes)), 2):
        common = shapes[a].intersection(shapes[b])
        if not common.is_empty:
            out[(a, b)] = common
    return out


def terrain_graph(conn: psycopg.Connection, name: str) -> tuple[int, nx.DiGraph]:
    row = conn.execute("SELECT id FROM iia.terrain WHERE name = %s", (name,)).fetchone()
    assert row is not None
    return int(row[0]), graph(conn, int(row[0]))


@pytest.mark.parametrize("writer", [pogamut, obj_tiles])
def test_portals_match_shapely(writer: object, tmp_path: Path, conn: psycopg.Connection) -> None:
    path = writer(tmp_path / ("m.navmesh" if writer is pogamut else "m.obj"), MIXED)  # type: ignore[operator]
    report = load_navmesh(conn, "mixed", path)
    expected = expected_portals(MIXED)
    contacts = sum(1 for g in expected.values() if g.geom_type == "Point")
    assert (report.counts["portals"], report.counts["vertex_contacts"]) == (len(expected), contacts)
    assert report.counts["navpoints"] == len(MIXED) + len(expected)
    assert report.counts["reachspecs"] == 2 * len(expected)
    tid, g = terrain_graph(conn, "mixed")
    pos = navpoint_positions(conn, tid)
    for (a, b), common in expected.items():
        x, y, z = pos[f"portal/{a}/{b}"]
        mid = common.centroid  # a segment's midpoint, or the contact point
        assert (x, y, z) == pytest.approx((mid.x, mid.y, 0.0), abs=1e-6)
        # centroid → portal → centroid, both ways, lengths in 3-D
        ca, cb = pos[f"poly/{a}"], pos[f"poly/{b}"]
        ids = navpoint_ids(conn, tid)
        w = g[ids[f"poly/{a}"]][ids[f"portal/{a}/{b}"]]["weight"]
        assert w == pytest.approx(shapely.Point(ca).distance(shapely.Point(x, y, z)))
        back = g[ids[f"portal/{a}/{b}"]][ids[f"poly/{b}"]]["weight"]
        assert back == pytest.approx(shapely.Point(cb).distance(shapely.Point(x, y, z)))
        assert g.has_edge(ids[f"poly/{b}"], ids[f"portal/{a}/{b}"])
    assert pos["poly/0"] == pytest.approx((50, 50, 0))
    assert nx.number_weakly_connected_components(g) == 1


def test_tiled_obj_with_t_junctions(tmp_path: Path, conn: psycopg.Connection) -> None:
    """3×3 tiles, the middle one cut finer: T-junctions on all four sides, triangles."""
    polys: list[Poly] = []
    for i, j in itertools.product(range(3), range(3)):
        if (i, j) == (1, 1):
            polys += [square(100 + 50 * a, 100 + 50 * b, 50) for a in range(2) for b in range(2)]
        else:
            x, y = 100 * i, 100 * j
            polys += [[(x, y, 0), (x + 100, y, 0), (x + 100, y + 100, 0)],
                      [(x, y, 0), (x + 100, y + 100, 0), (x, y + 100, 0)]]  # fmt: skip
    report = load_navmesh(conn, "tiles", obj_tiles(tmp_path / "t.obj", polys))
    expected = expected_portals(polys)
    assert report.counts["portals"] == len(expected)
    assert report.counts["vertex_contacts"] == sum(
        1 for g in expected.values() if g.geom_type == "Point"
    )
    assert report.counts["components_before_links"] == 1
    tid = terrain_graph(conn, "tiles")[0]
    area = conn.execute(
        "SELECT count(*), sum(ST_Area(geom)) FROM iia.walkable_area WHERE terrain_id = %s", (tid,)
    ).fetchone()
    assert area == (len(polys), pytest.approx(300 * 300))


ISLANDS: list[Poly] = [square(0, 0), square(130, 0, z=-20)]  # a 30 wide gap, a 20 drop


def test_two_islands_joined_by_a_generated_link(tmp_path: Path, conn: psycopg.Connection) -> None:
    path = pogamut(tmp_path / "i.navmesh", ISLANDS)
    none = load_navmesh(conn, "islands0", path, NavmeshOptions(jump_gap=20, max_drop=50))
    assert (none.counts["links_generated"], none.counts["components_after_links"]) == (0, 2)
    report = load_navmesh(conn, "islands", path, NavmeshOptions(jump_gap=40, max_drop=25))
    assert report.counts["components_before_links"] == 2
    assert (report.counts["links_generated"], report.counts["components_after_links"]) == (1, 1)
    tid, g = terrain_graph(conn, "islands")
    ids, pos = navpoint_ids(conn, tid), navpoint_positions(conn, tid)
    assert pos["link/0/from"][2] == 0 and pos["link/0/to"][2] == -20  # from the upper side
    assert pos["link/0/to"][0] - pos["link/0/from"][0] == pytest.approx(30)
    jump = g[ids["link/0/from"]][ids["link/0/to"]]["weight"]
    assert jump == pytest.approx((30**2 + 20**2) ** 0.5)  # lengths in 3-D
    # a drop: one-way down (max_climb 0)
    assert g.has_edge(ids["link/0/from"], ids["link/0/to"])
    assert not g.has_edge(ids["link/0/to"], ids["link/0/from"])
    db = PlannerDb(conn, tid)
    plan = plan_astar(db, ids["poly/0"], ids["poly/1"], pos["poly/0"], pos["poly/1"])
    assert ids["link/0/from"] in plan.navpoints and ids["link/0/to"] in plan.navpoints


# An upper floor of three squares (z 0) and a lower one of two (z -200), 30 apart: the
# generated link is a drop (one-way), so the five polygons are one component (weakly) but
# the strongly connected ones are the floors; the upper, with three, is the largest.
FLOORS: list[Poly] = [
    square(0, 0), square(100, 0), square(200, 0), square(330, 0, z=-200), square(430, 0, z=-200),
]  # fmt: skip


def test_largest_component_keeps_the_polygons_one_cannot_fall_out_of(
    tmp_path: Path, conn: psycopg.Connection
) -> None:
    """A real map's pieces are often joined by drops only (Pogamut's CTF-1on1-Joust: 18
    pieces, one component with drops but no piece to return from below): a route into the
    lower piece cannot come back. `largest_only` keeps the navpoints of the largest strongly
    connected component; every polygon stays walkable (sight lines)."""
    path = pogamut(tmp_path / "f.navmesh", FLOORS)
    both = load_navmesh(conn, "floors", path, NavmeshOptions(jump_gap=40.0, max_drop=250.0))
    assert (both.counts["components_after_links"], both.counts["links_generated"]) == (1, 1)
    assert both.counts["navpoints"] == 5 + 3 + 2  # centroids, portals, the link's two ends
    upper = NavmeshOptions(jump_gap=40.0, max_drop=250.0, largest_only=True)
    report = load_navmesh(conn, "upper", path, upper)
    assert report.dropped["polygons_outside_largest_strong_component"] == 2
    tid, g = terrain_graph(conn, "upper")
    assert set(navpoint_ids(conn, tid)) == {
        "poly/0",
        "poly/1",
        "poly/2",
        "portal/0/1",
        "portal/1/2",
    }
    assert nx.is_strongly_connected(g) and g.number_of_edges() == 8
    area = conn.execute(
        "SELECT count(*) FROM iia.walkable_area WHERE terrain_id = %s", (tid,)
    ).fetchone()
    assert area == (5,)
    # the drop made two-way (a climb of 200 allowed): one strong component, nothing dropped
    climb = NavmeshOptions(jump_gap=40.0, max_drop=250.0, max_climb=200.0, largest_only=True)
    whole = load_navmesh(conn, "climb", path, climb)
    assert whole.dropped["polygons_outside_largest_strong_component"] == 0
    assert whole.counts["navpoints"] == 10


def test_links_from_a_file(tmp_path: Path, conn: psycopg.Connection) -> None:
    path = pogamut(tmp_path / "i.navmesh", ISLANDS)
    links = tmp_path / "links.csv"
    links.write_text("from_x,from_y,from_z,to_x,to_y,to_z,two_way\n90,50,0,140,50,-20,true\n")
    report = load_navmesh(conn, "filelinks", path, NavmeshOptions(links=links))
    assert report.counts["links_from_file"] == 1 and report.counts["components_after_links"] == 1
    tid, g = terrain_graph(conn, "filelinks")
    ids = navpoint_ids(conn, tid)
    assert g.has_edge(ids["link/0/to"], ids["link/0/from"])  # two_way
    links.write_text("from_x,from_y,from_z,to_x,to_y,to_z\n90,50,0,140,50,-20\n115,50,0,1,1,0\n")
    with pytest.raises(LoadError) as err:
        load_navmesh(conn, "filelinks2", path, NavmeshOptions(links=links))
    assert err.value.line == 3 and "lies on no polygon" in str(err.value)


def test_a_hole_blocks_sight_lines(tmp_path: Path, conn: psycopg.Connection) -> None:
    """A ring of 8 squares around a hole: across the hole is out of sight, along a side is not."""
    polys = [square(100 * i, 100 * j) for i, j in itertools.product(range(3), range(3))
             if (i, j) != (1, 1)]  # fmt: skip
    load_navmesh(conn, "ring", pogamut(tmp_path / "r.navmesh", polys))
    tid = terrain_graph(conn, "ring")[0]
    ids, pos = navpoint_ids(conn, tid), navpoint_positions(conn, tid)
    db = PlannerDb(conn, tid)
    assert db.frame.has_obstacles
    names = {(int(p[0][0]) // 100, int(p[0][1]) // 100): f"poly/{k}" for k, p in enumerate(polys)}
    left, right, corner = names[(0, 1)], names[(2, 1)], names[(2, 0)]
    origin = pos[names[(0, 0)]]
    seen = db.visible(origin, [(ids[n], pos[n]) for n in (left, right, corner)])
    # (50,50) → (50,150) and → (250,50) stay on the mesh; → (250,150) crosses the hole
    truth = shapely.union_all([shapely.Polygon([v[:2] for v in p]) for p in polys])
    for n in (left, right, corner):
        line = shapely.LineString([origin[:2], pos[n][:2]])
        assert (ids[n] in seen) == truth.covers(line)
    assert seen == {ids[left], ids[corner]}
    # along the hole's edge, y = 100 from portal (0,0)|(0,1) to portal (2,0)|(2,1): in sight
    a, b = pos["portal/0/1"], pos["portal/5/6"]
    assert (a[:2], b[:2]) == ((50, 100), (250, 100))
    assert truth.covers(shapely.LineString([a[:2], b[:2]]))
    assert db.visible(a, [(ids["portal/5/6"], b)]) == {ids["portal/5/6"]}


def test_replace_and_conflict(tmp_path: Path, conn: psycopg.Connection) -> None:
    path = pogamut(tmp_path / "m.navmesh", MIXED)
    load_navmesh(conn, "again", path)
    with pytest.raises(Conflict):
        load_navmesh(conn, "again", path)
    report = load_navmesh(conn, "again", path, replace=True)
    assert report.counts["walkable_polygons"] == 4 and "replaced terrain" in report.messages[0]


BAD = [
    ("bad.navmesh", "v 0 0 0\nv 1 0 0\nv 1 1 0\np 0 1 3\n", 4, "out of range"),
    ("bad.navmesh", "v 0 0 0\nv 1 0 x\n", 2, "not a number"),
    ("bad.navmesh", "v 0 0 0\nv 1 0 0\nv 1 1 0\nf 1 2 3\n", 4, "unknown statement"),
    ("bad.navmesh", "v 0 0 0\nv 1 0 0\n\np 0 1\n", 4, "3 to 256 vertices"),
    ("bad.navmesh", "v 0 0 nan\n", 1, "finite"),
    ("bad.obj", "v 0 0 0\nv 1 0 0\nv 1 1 0\nf 0 1 2\n", 4, "start at 1"),
    ("bad.obj", "v 0 0 0\nv 1 0 0\nv 1 1 0\nf -1 -2 -4\n", 4, "before the first vertex"),
    ("bad.obj", "v 0 0 0\nv 1 0 0\nv 1 1 0\nf 1/a 2 3\nf x 2 3\n", 5, "not a vertex index"),
]


@pytest.mark.parametrize(("name", "text", "line", "reason"), BAD)
def test_errors_carry_the_line(
    name: str, text: str, line: int, reason: str, tmp_path: Path, conn: psycopg.Connection
) -> None:
    path = tmp_path / name
    path.write_text(text)
    with pytest.raises(LoadError) as err:
        load_navmesh(conn, "broken", path)
    assert err.value.line == line and reason in str(err.value)
    assert f"{path}:{line}" in str(err.value)
    assert conn.execute("SELECT count(*) FROM iia.terrain WHERE name = 'broken'").fetchone() == (0,)


def test_links_file_header_and_recast(tmp_path: Path, conn: psycopg.Connection) -> None:
    path = pogamut(tmp_path / "i.navmesh", ISLANDS)
    links = tmp_path / "links.csv"
    links.write_text("a,b\n")
    with pytest.raises(LoadError) as err:
        load_navmesh(conn, "hdr", path, NavmeshOptions(links=links))
    assert err.value.line == 1
    with pytest.raises(LoadError, match="OBJ"):
        load_navmesh(conn, "hdr", path, NavmeshOptions(fmt="recast"))
