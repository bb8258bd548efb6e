"""Navgraph dumps (JSON, CSV): what is stored, and bad input stores nothing."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Any

import psycopg
import pytest

from loaders.navgraph import detect_format, load_navgraph
from service.errors import Conflict, LoadError

NAVPOINTS: list[dict[str, Any]] = [
    {"id": "Map.PathNode0", "kind": "playerstart", "x": 0, "y": 0, "z": 0},
    {"id": "Map.PathNode1", "x": 300, "y": 400, "z": 0, "flags": ["door"]},
    {"id": "Map.PathNode2", "x": 300, "y": 400, "z": 120.5},
    {"id": "Map.PathNode3", "x": -50.25, "y": 10, "z": 2},
]
REACHSPECS: list[dict[str, Any]] = [
    {"from": "Map.PathNode0", "to": "Map.PathNode1", "collision_radius": 72},
    {"from": "Map.PathNode1", "to": "Map.PathNode2", "one_way": True, "flags": ["ladder"],
     "cost_factor": 2.5},
    {"from": "Map.PathNode0", "to": "Map.PathNode3", "length": 99},
]  # fmt: skip


def dump(tmp_path: Path, navpoints: list[Any] | None = None, reachspecs: list[Any] | None = None,
         terrain: dict[str, Any] | None = None, name: str = "g.json") -> Path:  # fmt: skip
    doc: dict[str, Any] = {
        "navpoints": NAVPOINTS if navpoints is None else navpoints,
        "reachspecs": REACHSPECS if reachspecs is None else reachspecs,
    }
    if terrain:
        doc["terrain"] = terrain
    path = tmp_path / name
    path.write_text(json.dumps(doc, indent=1))
    return path


def write_csv(path: Path, rows: list[dict[str, Any]], columns: list[str]) -> None:
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(columns)
        for r in rows:
            values = []
            for c in columns:
                v = r.get(c)
                values.append("|".join(v) if isinstance(v, list) else "" if v is None else v)
            w.writerow(values)


def csv_dump(tmp_path: Path, navpoints: list[dict[str, Any]] = NAVPOINTS,
             reachspecs: list[dict[str, Any]] = REACHSPECS) -> Path:  # fmt: skip
    write_csv(tmp_path / "m.navpoints.csv", navpoints, ["id", "kind", "x", "y", "z", "flags"])
    write_csv(
        tmp_path / "m.reachspecs.csv",
        reachspecs,
        ["from", "to", "cost_factor", "collision_radius", "flags", "one_way", "length"],
    )
    return tmp_path / "m.navpoints.csv"


def counts(conn: psycopg.Connection) -> dict[str, int]:
    """Rows in every table of schema iia."""
    tables = [r[0] for r in conn.execute(
        "SELECT table_name FROM information_schema.tables WHERE table_schema = 'iia'"
        " AND table_type = 'BASE TABLE' ORDER BY 1")]  # fmt: skip
    return {
        t: conn.execute(psycopg.sql.SQL("SELECT count(*) FROM {}").format(
            psycopg.sql.Identifier("iia", t))).fetchone()[0]  # type: ignore[index]
        for t in tables
    }  # fmt: skip


def stored(conn: psycopg.Connection, terrain: str) -> dict[str, Any]:
    nav = {r[0]: r[1:] for r in conn.execute(
        "SELECT n.ext_id, n.kind, n.flags, ST_X(n.geom), ST_Y(n.geom), ST_Z(n.geom)"
        " FROM iia.navpoint n JOIN iia.terrain t ON t.id = n.terrain_id WHERE t.name = %s",
        (terrain,))}  # fmt: skip
    reach = {(r[0], r[1]): r[2:] for r in conn.execute(
        "SELECT a.ext_id, b.ext_id, r.length, r.cost_factor, r.collision_radius, r.flags,"
        " r.two_way, ST_AsText(r.geom) FROM iia.reachspec r JOIN iia.terrain t"
        " ON t.id = r.terrain_id JOIN iia.navpoint a ON a.id = r.source"
        " JOIN iia.navpoint b ON b.id = r.target WHERE t.name = %s", (terrain,))}  # fmt: skip
    return {"navpoints": nav, "reachspecs": reach}


def check_stored(graph: dict[str, Any]) -> None:
    nav, reach = graph["navpoints"], graph["reachspecs"]
    assert nav["Map.PathNode0"] == ("playerstart", [], 0, 0, 0)
    assert nav["Map.PathNode1"] == ("pathnode", ["door"], 300, 400, 0)
    assert nav["Map.PathNode3"][2:] == (-50.25, 10, 2)
    r01 = reach[("Map.PathNode0", "Map.PathNode1")]
    assert r01[:5] == (500.0, 1.0, 72.0, [], True)  # 3-4-5 triangle
    assert r01[5] == "LINESTRING Z (0 0 0,300 400 0)"
    r12 = reach[("Map.PathNode1", "Map.PathNode2")]
    assert r12[:5] == (120.5, 2.5, None, ["ladder"], False)
    assert reach[("Map.PathNode0", "Map.PathNode3")][0] == 99  # a given length wins


def test_json_dump_is_stored_exactly(tmp_path: Path, conn: psycopg.Connection) -> None:
    report = load_navgraph(conn, "nav-json", dump(tmp_path))
    assert report.counts == {"navpoints": 4, "reachspecs": 3}
    check_stored(stored(conn, "nav-json"))
    row = conn.execute("SELECT srid, unit_m, walk_speed FROM iia.terrain WHERE name = 'nav-json'")
    assert row.fetchone() == (0, 0.01905, 440.0)


def test_csv_dump_is_stored_exactly(tmp_path: Path, conn: psycopg.Connection) -> None:
    path = csv_dump(tmp_path)
    (tmp_path / "m.terrain.json").write_text('{"unit_m": 0.5, "walk_speed": 3, "srid": 0}')
    report = load_navgraph(conn, "nav-csv", path)
    assert report.counts == {"navpoints": 4, "reachspecs": 3}
    check_stored(stored(conn, "nav-csv"))
    assert conn.execute("SELECT unit_m, walk_speed FROM iia.terrain WHERE name = 'nav-csv'"
                        ).fetchone() == (0.5, 3.0)  # fmt: skip
    assert detect_format(tmp_path) == "csv"


def test_terrain_metadata_from_json(tmp_path: Path, conn: psycopg.Connection) -> None:
    meta = {"unit_m": 1, "srid": 25832, "walk_speed": 1.4, "description": "a test"}
    load_navgraph(conn, "nav-meta", dump(tmp_path, terrain=meta))
    assert conn.execute(
        "SELECT srid, unit_m, walk_speed, description FROM iia.terrain WHERE name = 'nav-meta'"
    ).fetchone() == (25832, 1.0, 1.4, "a test")
    srids = conn.execute(
        "SELECT DISTINCT ST_SRID(n.geom) FROM iia.navpoint n JOIN iia.terrain t"
        " ON t.id = n.terrain_id WHERE t.name = 'nav-meta'").fetchall()  # fmt: skip
    assert srids == [(25832,)]


def test_replace(tmp_path: Path, conn: psycopg.Connection) -> None:
    load_navgraph(conn, "nav-r", dump(tmp_path))
    smaller = dump(tmp_path, NAVPOINTS[:2], REACHSPECS[:1], name="small.json")
    with pytest.raises(Conflict, match="exists already") as raised:
        load_navgraph(conn, "nav-r", smaller)
    # neutral words: each interface names its own option (CLI --replace, Python replace=True)
    assert raised.value.body() == {"error": {
        "code": "conflict", "message": "terrain 'nav-r' exists already", "field": "terrain",
        "option": "replace"}}  # fmt: skip
    assert len(stored(conn, "nav-r")["navpoints"]) == 4
    report = load_navgraph(conn, "nav-r", smaller, replace=True)
    assert "4 navpoints removed" in report.messages[0]
    graph = stored(conn, "nav-r")
    assert len(graph["navpoints"]) == 2 and len(graph["reachspecs"]) == 1


def _bad_json(tmp_path: Path, case: str) -> Path:
    nav = [dict(n) for n in NAVPOINTS]
    reach = [dict(r) for r in REACHSPECS]
    if case == "broken":
        path = dump(tmp_path)
        text = path.read_text().splitlines()
        text[5] = text[5].replace(",", "")  # drop a comma on line 6
        path.write_text("\n".join(text))
        return path
    if case == "unknown":
        reach[2]["to"] = "Map.PathNode9"
    elif case == "duplicate":
        nav[3]["id"] = "Map.PathNode1"
    elif case == "coordinate":
        nav[2]["y"] = "north"
    elif case == "empty":
        (tmp_path / "e.json").write_text("")
        return tmp_path / "e.json"
    return dump(tmp_path, nav, reach)


@pytest.mark.parametrize(("case", "expect"), [
    ("broken", r"g\.json:7 \(navpoints\[0\]\): not valid JSON: Expecting ',' delimiter"),
    ("unknown", r"g\.json \(reachspecs\[2\] Map.PathNode0 -> Map.PathNode9\): unknown navpoint"
                r" 'Map.PathNode9'"),
    ("duplicate", r"g\.json \(navpoints\[3\] id 'Map.PathNode1'\): duplicate id \(first at "
                  r"navpoints\[1\]\)"),
    ("coordinate", r"g\.json:\d+ \(navpoints\[2\] id 'Map.PathNode2'\): field 'y': not a finite"),
    ("empty", r"e\.json: the file is empty"),
])  # fmt: skip
def test_bad_json_stores_nothing(
    tmp_path: Path, conn: psycopg.Connection, case: str, expect: str
) -> None:
    before = counts(conn)
    with pytest.raises(LoadError, match=expect) as exc:
        load_navgraph(conn, f"bad-{case}", _bad_json(tmp_path, case))
    assert str(tmp_path) in exc.value.message
    assert counts(conn) == before


@pytest.mark.parametrize(("case", "expect"), [
    ("unknown", r"m\.reachspecs\.csv:3 \(Map.PathNode1 -> Map.PathNode7\): unknown navpoint"),
    ("duplicate", r"m\.navpoints\.csv:5 \(id 'Map.PathNode0'\): duplicate id \(first at line 2\)"),
    ("coordinate", r"m\.navpoints\.csv:3: field 'x': invalid input syntax for type number: \"3O0\""),
    ("columns", r"m\.navpoints\.csv:4: extra data after last expected column"),
    ("cost", r"m\.reachspecs\.csv:2 .*cost_factor must be a number >= 1"),
    ("empty", r"m\.navpoints\.csv:1: the file is empty"),
    ("header", r"m\.reachspecs\.csv:1: missing required columns \['to'\]"),
])  # fmt: skip
def test_bad_csv_stores_nothing(
    tmp_path: Path, conn: psycopg.Connection, case: str, expect: str
) -> None:
    path = csv_dump(tmp_path)
    nav_file, reach_file = path, tmp_path / "m.reachspecs.csv"
    nav_lines = nav_file.read_text().splitlines()
    reach_lines = reach_file.read_text().splitlines()
    if case == "unknown":
        reach_lines[2] = reach_lines[2].replace("PathNode2", "PathNode7")
    elif case == "duplicate":
        nav_lines[4] = nav_lines[4].replace("PathNode3", "PathNode0")
    elif case == "coordinate":
        nav_lines[2] = nav_lines[2].replace(",300,", ",3O0,")
    elif case == "columns":
        nav_lines[3] += ",extra"
    elif case == "cost":
        reach_lines[1] = "Map.PathNode0,Map.PathNode1,0.5,,,,"
    elif case == "empty":
        nav_lines = []
    elif case == "header":
        reach_lines[0] = "from,cost_factor"
    nav_file.write_text("\n".join(nav_lines))
    reach_file.write_text("\n".join(reach_lines))
    before = counts(conn)
    with pytest.raises(LoadError, match=expect):
        load_navgraph(conn, f"bad-csv-{case}", path)
    assert counts(conn) == before


def test_unknown_format(tmp_path: Path, conn: psycopg.Connection) -> None:
    path = tmp_path / "graph.xml"
    path.write_text("<graph/>")
    before = counts(conn)
    with pytest.raises(LoadError, match=r"graph\.xml: unknown format"):
        load_navgraph(conn, "bad-format", path)
    with pytest.raises(LoadError, match=r"unknown format 'yaml'"):
        load_navgraph(conn, "bad-format", dump(tmp_path), fmt="yaml")
    assert counts(conn) == before


def test_non_finite_and_terrain_errors(tmp_path: Path, conn: psycopg.Connection) -> None:
    with pytest.raises(LoadError, match=r"terrain\): unit_m must be a positive number"):
        load_navgraph(conn, "bad-meta", dump(tmp_path, terrain={"unit_m": -1}))
    nav = [dict(n) for n in NAVPOINTS]
    nav[0]["x"] = math.inf
    path = tmp_path / "inf.json"
    path.write_text(json.dumps({"navpoints": nav, "reachspecs": []}))  # json writes Infinity
    with pytest.raises(LoadError, match=r"navpoints\[0\].*Infinity is not a JSON number"):
        load_navgraph(conn, "bad-inf", path)


def _schema(conn: psycopg.Connection) -> set[tuple[str, str]]:
    indexes = conn.execute(
        "SELECT indexname, indexdef FROM pg_indexes WHERE schemaname = 'iia'"
        " AND tablename IN ('navpoint', 'reachspec')").fetchall()  # fmt: skip
    fks = conn.execute(
        "SELECT conname, pg_get_constraintdef(oid) FROM pg_constraint WHERE contype = 'f'"
        " AND conrelid IN ('iia.navpoint'::regclass, 'iia.reachspec'::regclass)"
    ).fetchall()
    return set(indexes) | set(fks)


def test_bulk_load_rebuilds_indexes_and_keys(
    tmp_path: Path, conn: psycopg.Connection, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The bulk path (indexes and foreign keys dropped, then re-created) stores the same graph
    and leaves the schema as it was."""
    import loaders.graph

    before = _schema(conn)
    assert len(before) >= 8  # 2 + 4 indexes, 2 foreign keys
    monkeypatch.setattr(loaders.graph, "is_bulk", lambda *_: True)
    load_navgraph(conn, "nav-bulk", csv_dump(tmp_path))
    check_stored(stored(conn, "nav-bulk"))
    assert _schema(conn) == before
