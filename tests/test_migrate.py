"""Migrations on an empty database, the second run changes nothing, and a database of an
earlier schema version upgrades with its data."""

from __future__ import annotations

import hashlib
import math
import struct
from pathlib import Path

import psycopg
import pytest
from psycopg.rows import dict_row

from service.metric_catalogue import COLUMNS
from service.migrate import META, MigrationError, migrate, migration_files
from tests.support.database import fresh_database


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
    edge = "SELECT x1, y1, x2, y2 FROM iia_api.routing_edge WHERE id = %s"
    assert conn.execute(edge, (rid,)).fetchone() == (1.5, -2.0, -7.0, 4.25)
    conn.execute(
        "UPDATE iia.reachspec SET geom = 'LINESTRING Z (10 20 0, 30 40 0)' WHERE id = %s", (rid,)
    )
    assert conn.execute(edge, (rid,)).fetchone() == (10.0, 20.0, 30.0, 40.0)


#: The re-runnable SQL of schema version 21, frozen (tests/fixtures/README.md).
SCHEMA_0021 = Path(__file__).parent / "fixtures" / "schema_0021"


def _at_version_21(url: str) -> None:
    """The database as the release at schema version 21 left it: its migrations, recorded as
    `migrate` records them, and its sql/ files applied in name order."""
    with psycopg.connect(url, autocommit=True) as conn:
        conn.execute("SET client_min_messages = warning")
        conn.execute(META)
        for version, path in migration_files():
            if version > 21:
                continue
            with conn.transaction():
                conn.execute(path.read_text())
                conn.execute(
                    "INSERT INTO iia_meta.schema_migration (version, name, checksum)"
                    " VALUES (%s, %s, %s)",
                    (version, path.name, hashlib.sha256(path.read_bytes()).hexdigest()),
                )
        with conn.transaction():
            for path in sorted(SCHEMA_0021.glob("*.sql")):
                conn.execute(path.read_text())


def _store_walk(conn: psycopg.Connection, tid: int, category: str, turn: float) -> int:
    rid = conn.execute(
        "INSERT INTO iia.run (terrain_id, category, source) VALUES (%s, %s, 'human') RETURNING id",
        (tid, category),
    ).fetchone()[0]  # type: ignore[index]
    rows = []
    x = y = 0.0
    for i in range(30):
        h = turn * math.sin(i / 4)
        vx, vy = 40 * math.cos(h), 40 * math.sin(h)
        rows.append((rid, i, 250 * i, x, y, vx, vy))
        x, y = x + vx / 4, y + vy / 4
    with conn.cursor() as cur:
        cur.executemany(
            "INSERT INTO iia.observation (run_id, seq, t_ms, geom, vx, vy)"
            " VALUES (%s, %s, %s, ST_MakePoint(%s, %s, 0), %s, %s)",
            [(r, s, t, px, py, vx, vy) for r, s, t, px, py, vx, vy in rows],
        )
    return int(rid)


def test_upgrade_from_version_21_keeps_the_metrics() -> None:
    """A database at version 21 with runs: `iia migrate` renames the table, moves the views
    and functions to iia_api (leaving none behind in iia), keeps every stored metric value,
    fills the new column, and the triggers keep working through the new schema."""
    with fresh_database(prepare=_at_version_21) as url:
        with psycopg.connect(url) as conn:
            tid = conn.execute(
                "INSERT INTO iia.terrain (name, unit_m, walk_speed) VALUES ('up', 1, 1.4)"
                " RETURNING id"
            ).fetchone()[0]  # type: ignore[index]
            rids = [_store_walk(conn, tid, c, t) for c, t in (("H1", 0.3), ("H2", 0.8))]
            # a loaded run's content hash of the release (of its COPY text): 0024 recomputes it
            conn.execute("UPDATE iia.run SET content_sha256 = 'text' WHERE id = %s", (rids[0],))
            conn.commit()
            with conn.cursor(row_factory=dict_row) as cur:
                cur.execute("SELECT * FROM iia.run_metrics ORDER BY run_id")
                before = cur.fetchall()
        assert [r["run_id"] for r in before] == rids and before[1]["ccd"] > 0

        report = migrate(url)
        assert (
            report.applied
            == [
                "0022_metric_store.sql",
                "0023_reachspec_ends.sql",
                "0024_content_hash_binary.sql",
                "0025_observation_load_marks.sql",
            ]
            and report.sql_reapplied
        )
        with psycopg.connect(url) as conn:
            samples = conn.execute(
                "SELECT t_ms, ST_X(geom), ST_Y(geom), ST_Z(geom), vx, vy, vz, yaw"
                " FROM iia.observation WHERE run_id = %s ORDER BY seq",
                (rids[0],),
            ).fetchall()
            raw = b"".join(
                struct.pack(">8d", *(math.nan if v is None else float(v) for v in s))
                for s in samples
            )
            hashes = conn.execute(
                "SELECT content_sha256 FROM iia.run WHERE id = ANY(%s) ORDER BY id", (rids,)
            ).fetchall()
            assert hashes == [(hashlib.sha256(raw).hexdigest(),), (None,)]
            with conn.cursor(row_factory=dict_row) as cur:
                cur.execute("SELECT * FROM iia_api.run_metrics ORDER BY run_id")
                after = cur.fetchall()
            for old, new in zip(before, after, strict=True):
                for key, value in old.items():
                    if isinstance(value, float):
                        assert new[key] == pytest.approx(value, rel=1e-12, nan_ok=True), key
                    else:
                        assert new[key] == value, key
                # a metric the catalogue gained since version 21 is filled on every row
                for key in set(COLUMNS) - set(old):
                    assert new[key] is not None, key
            left = conn.execute(
                "SELECT count(*) FROM pg_proc p WHERE p.pronamespace = 'iia'::regnamespace"
                " AND p.prorettype <> 'trigger'::regtype AND NOT EXISTS (SELECT 1 FROM"
                " pg_depend d WHERE d.objid = p.oid AND d.deptype = 'e')"  # btree_gist's
            ).fetchone()
            views = conn.execute(
                "SELECT count(*) FROM pg_class WHERE relnamespace = 'iia'::regnamespace"
                " AND relkind = 'v'"
            ).fetchone()
            assert left == (0,) and views == (0,)
            assert conn.execute("SELECT to_regclass('iia.run_metric')").fetchone() == (None,)
            # the deferred trigger now calls iia_api.refresh_run_metrics
            rid = _store_walk(conn, tid, "H3", 0.5)
            conn.commit()
            n = conn.execute(
                "SELECT count(*) FROM iia.run_metric_store WHERE run_id = %s", (rid,)
            ).fetchone()
            assert n == (1,)
        assert not migrate(url).changed


def test_a_users_view_on_iia_api_is_named_not_dropped(database_url: str) -> None:
    """Recreating iia_api would drop views built on it: migrate refuses and names them."""
    with psycopg.connect(database_url, autocommit=True) as conn:
        conn.execute("CREATE VIEW public.my_cd AS SELECT run_id, cd FROM iia_api.run_metrics")
        conn.execute("DELETE FROM iia_meta.sql_file")  # makes migrate re-apply sql/
        try:
            with pytest.raises(MigrationError, match=r"public\.my_cd|my_cd"):
                migrate(database_url)
            assert conn.execute("SELECT to_regclass('public.my_cd')").fetchone() != (None,)
        finally:
            conn.execute("DROP VIEW public.my_cd")
        assert migrate(database_url).sql_reapplied
