"""Route configurations from CSV: by navpoint id, by snapped coordinates, --replace."""

from __future__ import annotations

import math
from pathlib import Path

import psycopg
import pytest

from loaders.configs import load_configs
from loaders.navgraph import load_navgraph
from service.errors import LoadError, NotFound
from tests.test_load_navgraph import NAVPOINTS, counts, dump


@pytest.fixture(scope="module")
def graph(database_url: str, tmp_path_factory: pytest.TempPathFactory) -> str:
    with psycopg.connect(database_url) as c:
        load_navgraph(c, "cfg", dump(tmp_path_factory.mktemp("cfg")))
    return "cfg"


def configs(conn: psycopg.Connection, terrain: str) -> dict[str, tuple[str, str]]:
    return {r[0]: (r[1], r[2]) for r in conn.execute(
        "SELECT c.name, a.ext_id, b.ext_id FROM iia.route_config c JOIN iia.terrain t"
        " ON t.id = c.terrain_id JOIN iia.navpoint a ON a.id = c.start_id"
        " JOIN iia.navpoint b ON b.id = c.dest_id WHERE t.name = %s", (terrain,))}  # fmt: skip


IDS = "SELECT c.name, c.id FROM iia.route_config c JOIN iia.terrain t ON t.id = c.terrain_id"
IDS += " WHERE t.name = %s"


def write(tmp_path: Path, text: str, name: str = "c.csv") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_by_id_and_replace(graph: str, tmp_path: Path, conn: psycopg.Connection) -> None:
    path = write(tmp_path, "name,start,destination\nr1,Map.PathNode0,Map.PathNode2\n"
                 "r2,Map.PathNode3,Map.PathNode1\n")  # fmt: skip
    report = load_configs(conn, graph, path)
    assert report.counts == {"configs": 2, "created": 2, "replaced": 0}
    assert configs(conn, graph)["r1"] == ("Map.PathNode0", "Map.PathNode2")
    ids: dict[str, int] = dict(conn.execute(IDS, (graph,)).fetchall())
    again = write(tmp_path, "name,start,destination\nr3,Map.PathNode1,Map.PathNode0\n"
                  "r1,Map.PathNode2,Map.PathNode3\n", "again.csv")  # fmt: skip
    before = counts(conn)
    with pytest.raises(LoadError, match=r"again\.csv:3: field 'name': route configuration 'r1' "
                       "exists already; use --replace"):  # fmt: skip
        load_configs(conn, graph, again)
    assert counts(conn) == before
    report = load_configs(conn, graph, again, replace=True)
    assert report.counts == {"configs": 2, "created": 1, "replaced": 1}
    stored = configs(conn, graph)
    assert stored["r1"] == ("Map.PathNode2", "Map.PathNode3") and "r3" in stored
    ids_after: dict[str, int] = dict(conn.execute(IDS, (graph,)).fetchall())
    assert ids_after["r1"] == ids["r1"]  # replaced in place: the id stays


def test_by_coordinates_snaps_to_nearest(graph: str, tmp_path: Path,
                                         conn: psycopg.Connection) -> None:  # fmt: skip
    path = write(tmp_path, "name,start_x,start_y,dest_x,dest_y\nxy,3,-4,-50.25,13\n")
    report = load_configs(conn, graph, path)
    assert configs(conn, graph)["xy"] == ("Map.PathNode0", "Map.PathNode3")
    # nearest to (3, -4) is PathNode0 at (0, 0), 5 units; to (-50.25, 13) PathNode3, 3 units
    assert math.dist((3, -4), (NAVPOINTS[0]["x"], NAVPOINTS[0]["y"])) == 5
    assert math.dist((-50.25, 13), (NAVPOINTS[3]["x"], NAVPOINTS[3]["y"])) == 3
    assert "at 5.000" in report.messages[0] and "at 3.000" in report.messages[0]
    assert report.messages[-1] == "snap distance: max 5.000, mean 4.000 (terrain units)"


@pytest.mark.parametrize(("text", "expect"), [
    ("", r"c\.csv:1: the file is empty"),
    ("name,from,to\n", r"c\.csv:1: the header must be"),
    ("name,start,destination\n", r"c\.csv: no route configurations"),
    ("name,start,destination\na,Map.PathNode0,Nowhere\n",
     r"c\.csv:2: field 'destination': unknown navpoint 'Nowhere'"),
    ("name,start,destination\na,Map.PathNode0,Map.PathNode1\na,Map.PathNode1,Map.PathNode0\n",
     r"c\.csv:3: field 'name': duplicate name 'a' \(first at line 2\)"),
    ("name,start_x,start_y,dest_x,dest_y\na,1,2,x,4\n", r"c\.csv:2: field 'dest_x': not a number"),
    ("name,start_x,start_y,dest_x,dest_y\na,1,2,0,0\n",
     r"c\.csv:2 \(a\): start and destination are the same navpoint"),
    ("name,start,destination\na,Map.PathNode0\n", r"c\.csv:2: 2 values, expected 3"),
])  # fmt: skip
def test_bad_configs_store_nothing(graph: str, tmp_path: Path, conn: psycopg.Connection,
                                   text: str, expect: str) -> None:  # fmt: skip
    before = counts(conn)
    with pytest.raises(LoadError, match=expect):
        load_configs(conn, graph, write(tmp_path, text))
    assert counts(conn) == before


def test_unknown_terrain(tmp_path: Path, conn: psycopg.Connection) -> None:
    with pytest.raises(NotFound):
        load_configs(conn, "no-such", write(tmp_path, "name,start,destination\na,b,c\n"))


# The plan of iia_api.nearest_navpoint and terrains of other SRIDs: tests/test_snap.py.
def test_nearest_is_in_the_plane_of_its_own_terrain(graph: str, tmp_path: Path,
                                                     conn: psycopg.Connection) -> None:  # fmt: skip
    """The snap ignores z and other terrains sharing the frame (as UT2004 maps do)."""
    other = [{"id": "Other.A", "x": 1, "y": 0, "z": 0}, {"id": "Other.B", "x": 5, "y": 5, "z": 0}]
    load_navgraph(conn, "cfg-other", dump(tmp_path, other, [{"from": "Other.A", "to": "Other.B"}]))
    tid = conn.execute("SELECT id FROM iia.terrain WHERE name = %s", (graph,)).fetchone()[0]  # type: ignore[index]  # fmt: skip
    near = "SELECT ext_id, distance FROM iia_api.nearest_navpoint(%s, %s, %s)"
    # Other.A lies at (1, 0) itself, but only this terrain's navpoints count; (300, 400, 0)
    # and (300, 400, 120.5) are both 1 unit away from (300, 401) in the plane.
    assert conn.execute(near, (tid, 1, 0)).fetchone() == ("Map.PathNode0", 1)
    ext, dist = conn.execute(near, (tid, 300, 401)).fetchone()  # type: ignore[misc]
    assert ext in ("Map.PathNode1", "Map.PathNode2") and dist == 1
    assert conn.execute(near, (tid, -50.25, 12)).fetchone() == ("Map.PathNode3", 2)
