"""OSM loader: Overpass JSON and PBF, against independent counts computed with json + networkx."""

from __future__ import annotations

import json
from pathlib import Path

import networkx as nx
import osmium
import psycopg
import pytest

from loaders.osm import load_osm, utm_epsg, walkable
from service.errors import Conflict
from tests.conftest import DATA

ALTONA = DATA / "osm" / "altona-walkable.overpass.json"
HELSINKI = DATA / "osm" / "helsinki-centre.osm.pbf"


def _altona_graph() -> tuple[nx.Graph, int, int]:
    """The walkable graph of the Altona file by the issue's rule, with plain json + networkx."""
    doc = json.loads(ALTONA.read_text())
    ways = [e for e in doc["elements"] if e["type"] == "way"]
    foot_no = [w for w in ways if w.get("tags", {}).get("foot") == "no"]
    no_highway = [w for w in ways if not w.get("tags", {}).get("highway")]
    g = nx.Graph()
    for w in ways:
        if w in foot_no or w in no_highway:
            continue
        g.add_nodes_from(w["nodes"])
        g.add_edges_from((a, b) for a, b in zip(w["nodes"], w["nodes"][1:], strict=False) if a != b)
    return g, len(foot_no), len(no_highway)


def _stored(conn: psycopg.Connection, terrain: str) -> tuple[set[str], set[frozenset[str]]]:
    nodes = {
        r[0]
        for r in conn.execute(
            "SELECT n.ext_id FROM iia.navpoint n JOIN iia.terrain t ON t.id = n.terrain_id"
            " WHERE t.name = %s",
            (terrain,),
        )
    }
    edges = {
        frozenset(r)
        for r in conn.execute(
            "SELECT a.ext_id, b.ext_id FROM iia.reachspec r JOIN iia.terrain t ON t.id = r.terrain_id"
            " JOIN iia.navpoint a ON a.id = r.source JOIN iia.navpoint b ON b.id = r.target"
            " WHERE t.name = %s",
            (terrain,),
        )
    }
    return nodes, edges


@pytest.fixture(scope="module")
def altona(database_url: str) -> str:
    with psycopg.connect(database_url) as c:
        load_osm(c, "altona", ALTONA)
    return "altona"


def test_altona_largest_component_matches_networkx(altona: str, conn: psycopg.Connection) -> None:
    g, foot_no, no_highway = _altona_graph()
    assert (foot_no, no_highway) == (3, 2)
    assert g.number_of_nodes() == 1738
    largest = max(nx.connected_components(g), key=len)
    assert len(largest) == 1719
    nodes, edges = _stored(conn, altona)
    assert nodes == {f"node/{n}" for n in largest}
    expected = {frozenset((f"node/{a}", f"node/{b}")) for a, b in g.subgraph(largest).edges}
    assert edges == expected
    row = conn.execute(
        "SELECT srid, unit_m, walk_speed FROM iia.terrain WHERE name = %s", (altona,)
    ).fetchone()
    assert row == (utm_epsg(9.94, 53.55), 1.0, 1.4) == (32632, 1.0, 1.4)


def test_altona_geometry_is_projected_metres(altona: str, conn: psycopg.Connection) -> None:
    # Every reachspec's length is the distance of its end navpoints in the UTM frame; the
    # graph spans about 1.2 km x 1.1 km (lat 53.5458-53.5555, lon 9.9286-9.9470).
    row = conn.execute(
        "SELECT max(abs(r.length - ST_3DDistance(a.geom, b.geom))), bool_and(r.two_way),"
        " ST_SRID(ST_Collect(r.geom)),"
        " ST_XMax(ST_Extent(a.geom)) - ST_XMin(ST_Extent(a.geom)),"
        " ST_YMax(ST_Extent(a.geom)) - ST_YMin(ST_Extent(a.geom))"
        " FROM iia.reachspec r JOIN iia.navpoint a ON a.id = r.source"
        " JOIN iia.navpoint b ON b.id = r.target JOIN iia.terrain t ON t.id = r.terrain_id"
        " WHERE t.name = %s",
        (altona,),
    ).fetchone()
    assert row is not None
    assert row[0] < 1e-6 and row[1] is True and row[2] == 32632
    assert 1000 < row[3] < 1300 and 900 < row[4] < 1200


def test_all_components_keeps_every_node(database_url: str, conn: psycopg.Connection) -> None:
    report = load_osm(conn, "altona-all", ALTONA, all_components=True)
    g, _, _ = _altona_graph()
    nodes, edges = _stored(conn, "altona-all")
    assert len(nodes) == g.number_of_nodes() == report.counts["navpoints"]
    assert len(edges) == g.number_of_edges() == report.counts["reachspecs"]


def test_existing_terrain_needs_replace(altona: str, conn: psycopg.Connection) -> None:
    with pytest.raises(Conflict, match="exists already") as raised:
        load_osm(conn, altona, ALTONA)
    assert raised.value.details == {"option": "replace"}  # each interface names its option
    report = load_osm(conn, "altona-r", ALTONA)
    report = load_osm(conn, "altona-r", ALTONA, replace=True)
    assert any("replaced terrain" in m for m in report.messages)
    assert conn.execute("SELECT count(*) FROM iia.terrain WHERE name = 'altona-r'").fetchone() == (
        1,
    )
    nodes, _ = _stored(conn, "altona-r")
    assert len(nodes) == 1719


def test_walkable_rule() -> None:
    assert walkable({"highway": "footway"})
    assert walkable({"highway": "secondary", "oneway": "yes"})
    assert not walkable({"highway": "motorway"})
    assert walkable({"highway": "trunk", "foot": "yes"})
    assert not walkable({"highway": "residential", "access": "private"})
    assert walkable({"highway": "service", "access": "no", "foot": "yes"})
    assert not walkable({"highway": "path", "foot": "no"})
    assert not walkable({"building": "yes"})


def _pbf_buildings() -> tuple[int, int, int]:
    """Building-tagged ways, the closed ones with all their nodes in the extract, and building
    multipolygon relations."""
    counts = [0, 0, 0]

    class H(osmium.SimpleHandler):
        def way(self, w: osmium.osm.Way) -> None:
            if "building" in w.tags:
                counts[0] += 1
                counts[1] += w.is_closed() and all(n.location.valid() for n in w.nodes)

        def relation(self, r: osmium.osm.Relation) -> None:
            if "building" in r.tags and r.tags.get("type") == "multipolygon":
                counts[2] += 1

    H().apply_file(str(HELSINKI), locations=True)
    return counts[0], counts[1], counts[2]


@pytest.fixture(scope="module")
def helsinki(database_url: str) -> tuple[str, dict[str, object]]:
    with psycopg.connect(database_url) as c:
        report = load_osm(c, "helsinki", HELSINKI)
    return "helsinki", report.as_dict()


def test_helsinki_buildings_become_valid_obstacles(
    helsinki: tuple[str, dict[str, object]], conn: psycopg.Connection
) -> None:
    name, report = helsinki
    ways, closed, relations = _pbf_buildings()
    assert ways == 433
    row = conn.execute(
        "SELECT count(*) FILTER (WHERE o.ext_id LIKE 'way/%%'),"
        " count(*) FILTER (WHERE o.ext_id LIKE 'relation/%%'),"
        " bool_and(ST_IsValid(o.geom) AND NOT ST_IsEmpty(o.geom)), min(ST_SRID(o.geom))"
        " FROM iia.obstacle o JOIN iia.terrain t ON t.id = o.terrain_id WHERE t.name = %s",
        (name,),
    ).fetchone()
    assert row is not None
    # 433 building ways, but 48 of them cross the extract's edge (nodes missing): 385 obstacles.
    assert closed == 385
    assert row[0] == closed
    assert 0 < row[1] <= relations
    assert row[2] is True and row[3] == 32635
    dropped = report["dropped"]
    assert isinstance(dropped, dict)
    assert dropped["buildings_not_assembled"] == ways + relations - row[0] - row[1]


def test_unknown_extension_is_a_load_error(tmp_path: Path, conn: psycopg.Connection) -> None:
    from service.errors import LoadError

    bad = tmp_path / "x.osm.xml"
    bad.write_text("<osm/>")
    with pytest.raises(LoadError, match="unknown OSM format"):
        load_osm(conn, "x", bad)
