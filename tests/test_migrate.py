"""Migrations on an empty database, and the second run changes nothing."""

from __future__ import annotations

import psycopg

from service.migrate import migrate, migration_files


def test_schema_is_current_and_second_run_is_noop(database_url: str) -> None:
    report = migrate(database_url)
    assert not report.changed
    with psycopg.connect(database_url) as conn:
        version = conn.execute("SELECT max(version) FROM iia_meta.schema_migration").fetchone()
        assert version is not None and version[0] == migration_files()[-1][0]
        tables = {
            r[0]
            for r in conn.execute(
                "SELECT table_name FROM information_schema.tables WHERE table_schema = 'iia'"
            )
        }
    assert {"terrain", "navpoint", "reachspec", "obstacle", "route_config", "run"} <= tables


def test_constraints_guard_the_graph(conn: psycopg.Connection) -> None:
    tid = conn.execute(
        "INSERT INTO iia.terrain (name, unit_m, walk_speed) VALUES ('c', 1, 1.4) RETURNING id"
    ).fetchone()[0]  # type: ignore[index]
    a = conn.execute(
        "INSERT INTO iia.navpoint (terrain_id, ext_id, geom) VALUES (%s, 'a', 'POINT Z (0 0 0)')"
        " RETURNING id",
        (tid,),
    ).fetchone()[0]  # type: ignore[index]
    conn.execute("SAVEPOINT s")
    try:
        conn.execute(
            "INSERT INTO iia.reachspec (terrain_id, source, target, length, geom)"
            " VALUES (%s, %s, %s, 0, 'LINESTRING Z (0 0 0, 0 0 0)')",
            (tid, a, a),
        )
        raise AssertionError("a self loop was accepted")
    except psycopg.errors.CheckViolation:
        conn.execute("ROLLBACK TO SAVEPOINT s")
    try:
        conn.execute(
            "INSERT INTO iia.navpoint (terrain_id, ext_id, geom) VALUES (%s, 'a', 'POINT Z (1 1 0)')",
            (tid,),
        )
        raise AssertionError("a duplicate external id was accepted")
    except psycopg.errors.UniqueViolation:
        conn.execute("ROLLBACK TO SAVEPOINT s")


def test_routing_edge_ends_follow_the_geometry(conn: psycopg.Connection) -> None:
    """The stored ends (migration 0023) are the geometry's, on insert and on update."""
    tid = conn.execute(
        "INSERT INTO iia.terrain (name, unit_m, walk_speed) VALUES ('e', 1, 1.4) RETURNING id"
    ).fetchone()[0]  # type: ignore[index]
    ids = [
        conn.execute(
            "INSERT INTO iia.navpoint (terrain_id, ext_id, geom) VALUES (%s, %s, %s::geometry)"
            " RETURNING id",
            (tid, name, wkt),
        ).fetchone()[0]  # type: ignore[index]
        for name, wkt in (("a", "POINT Z (1.5 -2 3)"), ("b", "POINT Z (-7 4.25 0)"))
    ]
    rid = conn.execute(
        "INSERT INTO iia.reachspec (terrain_id, source, target, length, geom)"
        " SELECT %s, a.id, b.id, 1, ST_MakeLine(a.geom, b.geom) FROM iia.navpoint a, iia.navpoint b"
        " WHERE a.id = %s AND b.id = %s RETURNING id",
        (tid, ids[0], ids[1]),
    ).fetchone()[0]  # type: ignore[index]
    edge = "SELECT x1, y1, x2, y2 FROM iia.routing_edge WHERE id = %s"
    assert conn.execute(edge, (rid,)).fetchone() == (1.5, -2.0, -7.0, 4.25)
    conn.execute(
        "UPDATE iia.reachspec SET geom = 'LINESTRING Z (10 20 0, 30 40 0)' WHERE id = %s", (rid,)
    )
    assert conn.execute(edge, (rid,)).fetchone() == (10.0, 20.0, 30.0, 40.0)
