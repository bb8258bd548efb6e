"""The navgraph loader's bulk path (indexes, unique keys, foreign keys and the reachspec
insert trigger dropped and re-created in the load's transaction): the schema comes back
whole, errors store nothing, a replace leaves other terrains alone, the trigger still works."""

from __future__ import annotations

from pathlib import Path

import psycopg
import pytest

import loaders.graph
from loaders.navgraph import load_navgraph
from service.errors import LoadError
from tests.test_load_navgraph import (
    NAVPOINTS,
    REACHSPECS,
    check_stored,
    counts,
    csv_dump,
    stored,
)

GRAPH_TABLES = ("iia.navpoint", "iia.reachspec")


def schema(conn: psycopg.Connection) -> set[tuple[str, str, str]]:
    """Every index, constraint and trigger of the graph tables, by name and definition."""
    rows = conn.execute(
        "SELECT 'index', c.relname::text, pg_get_indexdef(indexrelid) FROM pg_index"
        " JOIN pg_class c ON c.oid = indexrelid WHERE indrelid = ANY(%(t)s::regclass[])"
        " UNION ALL SELECT 'constraint', conname, pg_get_constraintdef(oid) FROM pg_constraint"
        " WHERE conrelid = ANY(%(t)s::regclass[])"
        " UNION ALL SELECT 'trigger', tgname, pg_get_triggerdef(oid) FROM pg_trigger"
        " WHERE tgrelid = ANY(%(t)s::regclass[]) AND NOT tgisinternal",
        {"t": list(GRAPH_TABLES)},
    ).fetchall()
    return {(str(a), str(b), str(c)) for a, b, c in rows}


@pytest.fixture
def bulk(monkeypatch: pytest.MonkeyPatch) -> None:
    """Every load takes the bulk path, whatever its size."""
    monkeypatch.setattr(loaders.graph, "is_bulk", lambda *_: True)


def test_schema_after_migrations(conn: psycopg.Connection) -> None:
    """0008 dropped the btree_gist (terrain_id, geom) indexes of the graph tables; the plain
    GiST indexes, the ext_id key and the obstacle's composite index remain."""
    names = {name for kind, name, _ in schema(conn) if kind != "trigger"}
    assert "navpoint_terrain_geom_gix" not in names
    assert "reachspec_terrain_geom_gix" not in names
    assert {"navpoint_geom_gix", "reachspec_geom_gix"} <= names
    assert "navpoint_terrain_id_ext_id_key" in names
    obstacle = conn.execute(
        "SELECT indexdef FROM pg_indexes WHERE schemaname = 'iia' AND tablename = 'obstacle'"
    ).fetchall()
    assert (
        "CREATE INDEX obstacle_terrain_geom_gix ON iia.obstacle USING gist (terrain_id, geom)",
    ) in obstacle


def test_bulk_load_keeps_the_whole_schema(
    tmp_path: Path, conn: psycopg.Connection, bulk: None
) -> None:
    before = schema(conn)
    assert {kind for kind, _, _ in before} == {"index", "constraint", "trigger"}
    load_navgraph(conn, "bulk-schema", csv_dump(tmp_path))
    check_stored(stored(conn, "bulk-schema"))
    assert schema(conn) == before
    # The re-built unique key is enforced again.
    with pytest.raises(psycopg.errors.UniqueViolation), conn.transaction():
        conn.execute(
            "INSERT INTO iia.navpoint (terrain_id, ext_id, geom) SELECT id, 'Map.PathNode0',"
            " 'POINT Z (1 1 1)' FROM iia.terrain WHERE name = 'bulk-schema'"
        )


@pytest.mark.parametrize(
    "case, message",
    [
        (
            "unknown",
            r"m\.reachspecs\.csv:3 \(Map\.PathNode1 -> Map\.Nowhere\): unknown navpoint 'Map\.Nowhere'",
        ),
        (
            "duplicate",
            r"m\.navpoints\.csv:4 \(id 'Map\.PathNode0'\): duplicate id \(first at line 2\)",
        ),
    ],
)
def test_bulk_load_errors_store_nothing(
    tmp_path: Path, conn: psycopg.Connection, bulk: None, case: str, message: str
) -> None:
    nav, reach = [dict(n) for n in NAVPOINTS], [dict(r) for r in REACHSPECS]
    if case == "unknown":
        reach[1]["to"] = "Map.Nowhere"
    else:
        nav[2]["id"] = nav[0]["id"]
    before, before_schema = counts(conn), schema(conn)
    with pytest.raises(LoadError, match=message):
        load_navgraph(conn, f"bulk-{case}", csv_dump(tmp_path, nav, reach))
    assert counts(conn) == before
    assert schema(conn) == before_schema


def _rows(conn: psycopg.Connection, terrain: str) -> tuple[list[tuple[object, ...]], ...]:
    nav = conn.execute(
        "SELECT n.id, n.ext_id, ST_AsText(n.geom) FROM iia.navpoint n JOIN iia.terrain t"
        " ON t.id = n.terrain_id WHERE t.name = %s ORDER BY n.id", (terrain,)).fetchall()  # fmt: skip
    reach = conn.execute(
        "SELECT r.id, r.source, r.target, ST_AsText(r.geom) FROM iia.reachspec r JOIN iia.terrain t"
        " ON t.id = r.terrain_id WHERE t.name = %s ORDER BY r.id", (terrain,)).fetchall()  # fmt: skip
    return nav, reach


def test_bulk_replace_leaves_other_terrains_intact(
    tmp_path: Path, conn: psycopg.Connection, bulk: None
) -> None:
    """Terrains sharing one frame: replacing one keeps the other's rows, ids included."""
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    load_navgraph(conn, "bulk-a", csv_dump(tmp_path / "a"))
    load_navgraph(conn, "bulk-b", csv_dump(tmp_path / "b"))
    b_before = _rows(conn, "bulk-b")
    assert len(b_before[0]) == 4 and len(b_before[1]) == 3
    report = load_navgraph(
        conn, "bulk-a", csv_dump(tmp_path / "a", NAVPOINTS[:2], REACHSPECS[:1]), replace=True
    )
    assert report.counts == {"navpoints": 2, "reachspecs": 1}
    assert _rows(conn, "bulk-b") == b_before
    a_nav, a_reach = _rows(conn, "bulk-a")
    assert [r[1] for r in a_nav] == ["Map.PathNode0", "Map.PathNode1"]
    assert a_reach[0][3] == "LINESTRING Z (0 0 0,300 400 0)"
    # Both terrains are found by a box query on the re-built GiST index.
    conn.execute("SET LOCAL enable_seqscan = off")
    in_box = conn.execute(
        "SELECT t.name, count(*) FROM iia.navpoint n JOIN iia.terrain t ON t.id = n.terrain_id"
        " WHERE t.name IN ('bulk-a', 'bulk-b')"
        " AND n.geom && ST_MakeEnvelope(-1, -1, 301, 401, 0) GROUP BY t.name"
    ).fetchall()
    assert dict(in_box) == {"bulk-a": 2, "bulk-b": 3}  # PathNode3 lies at x = -50.25


def test_insert_trigger_works_after_a_bulk_load(
    tmp_path: Path, conn: psycopg.Connection, bulk: None
) -> None:
    """The dropped and re-created trigger clears a terrain's component cache on insert."""
    load_navgraph(conn, "bulk-trigger", csv_dump(tmp_path))
    tid = conn.execute("SELECT id FROM iia.terrain WHERE name = 'bulk-trigger'").fetchone()[0]  # type: ignore[index]
    assert conn.execute(
        "SELECT count(*) FROM iia.component_cache WHERE terrain_id = %s", (tid,)
    ).fetchone() == (0,)
    conn.execute("INSERT INTO iia.component_cache (terrain_id, components) VALUES (%s, 2)", (tid,))
    conn.execute(
        "INSERT INTO iia.reachspec (terrain_id, source, target, length, geom)"
        " SELECT %s, a.id, b.id, 1, ST_MakeLine(a.geom, b.geom) FROM iia.navpoint a, iia.navpoint b"
        " WHERE a.terrain_id = %s AND b.terrain_id = %s"
        " AND a.ext_id = 'Map.PathNode2' AND b.ext_id = 'Map.PathNode3'",
        (tid, tid, tid),
    )
    assert conn.execute(
        "SELECT count(*) FROM iia.component_cache WHERE terrain_id = %s", (tid,)
    ).fetchone() == (0,)
