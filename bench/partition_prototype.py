"""The prototype of bench_navgraph_partition.py: iia's graph tables list-partitioned by
terrain_id (schema `p`), and a navgraph bulk load into them.

A load creates the terrain's two partitions as plain tables with a `CHECK (terrain_id = …)`,
COPYs the rows (binary, FREEZE: the tables are new in the transaction; parsed, checked and
encoded by loaders.graph_direct's functions, as the loader does), builds that terrain's
indexes, keys and foreign keys and ATTACHes the tables (the CHECK spares the attach its scan;
the indexes and validated foreign keys built are taken over). `one_transaction` does it all
in one transaction; `two_connections` runs the independent builds on a second connection,
which needs the plain tables committed first (not one transaction: measured only as the
bound of parallel builds).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import psycopg
from psycopg import sql

from loaders import graph_direct as gd

# iia's graph tables as they are (columns, defaults, identity, checks, generated end
# coordinates), with keys and foreign keys on (terrain_id, id), partitioned by terrain_id
SCHEMA = """
CREATE SCHEMA p;
CREATE TABLE p.navpoint (
    LIKE iia.navpoint INCLUDING DEFAULTS INCLUDING CONSTRAINTS INCLUDING IDENTITY,
    PRIMARY KEY (terrain_id, id),
    UNIQUE (terrain_id, ext_id),
    FOREIGN KEY (terrain_id) REFERENCES iia.terrain (id) ON DELETE CASCADE
) PARTITION BY LIST (terrain_id);
CREATE INDEX navpoint_geom_gix ON p.navpoint USING gist (geom);
CREATE TABLE p.reachspec (
    LIKE iia.reachspec
        INCLUDING DEFAULTS INCLUDING CONSTRAINTS INCLUDING IDENTITY INCLUDING GENERATED,
    PRIMARY KEY (terrain_id, id),
    FOREIGN KEY (terrain_id, source) REFERENCES p.navpoint (terrain_id, id) ON DELETE CASCADE,
    FOREIGN KEY (terrain_id, target) REFERENCES p.navpoint (terrain_id, id) ON DELETE CASCADE
) PARTITION BY LIST (terrain_id);
CREATE INDEX reachspec_geom_gix ON p.reachspec USING gist (geom);
CREATE INDEX reachspec_source_idx ON p.reachspec (source);
CREATE INDEX reachspec_target_idx ON p.reachspec (target);
"""
# (phase, statement); {t}: the partition, {k}: the index the phase builds, {nav_pkey} …:
# an index built by that phase, {tid}: the terrain id
NAV_BUILDS = [
    ("nav_pkey", "CREATE UNIQUE INDEX {k} ON {t} (terrain_id, id)"),
    ("nav_ext_key", "CREATE UNIQUE INDEX {k} ON {t} (terrain_id, ext_id)"),
    ("nav_gist", "CREATE INDEX {k} ON {t} USING gist (geom)"),
]
REACH_GIST = [("reach_gist", "CREATE INDEX {k} ON {t} USING gist (geom)")]
REACH_BTREES = [
    ("reach_pkey", "CREATE UNIQUE INDEX {k} ON {t} (terrain_id, id)"),
    ("reach_source", "CREATE INDEX {k} ON {t} (source)"),
    ("reach_target", "CREATE INDEX {k} ON {t} (target)"),
]
NAV_KEYS = [
    ("nav_keys", "ALTER TABLE {t} ADD PRIMARY KEY USING INDEX {nav_pkey},"
     " ADD UNIQUE USING INDEX {nav_ext_key}"),
    ("nav_fk_terrain", "ALTER TABLE {t} ADD FOREIGN KEY (terrain_id) REFERENCES iia.terrain (id)"
     " ON DELETE CASCADE"),
    ("nav_attach", "ALTER TABLE p.navpoint ATTACH PARTITION {t} FOR VALUES IN ({tid})"),
    ("nav_analyze", "ANALYZE {t}"),
]  # fmt: skip
REACH_KEYS = [
    ("reach_keys", "ALTER TABLE {t} ADD PRIMARY KEY USING INDEX {reach_pkey}"),
    ("reach_fk_source", "ALTER TABLE {t} ADD FOREIGN KEY (terrain_id, source)"
     " REFERENCES p.navpoint (terrain_id, id) ON DELETE CASCADE"),
    ("reach_fk_target", "ALTER TABLE {t} ADD FOREIGN KEY (terrain_id, target)"
     " REFERENCES p.navpoint (terrain_id, id) ON DELETE CASCADE"),
    ("reach_attach", "ALTER TABLE p.reachspec ATTACH PARTITION {t} FOR VALUES IN ({tid})"),
    ("reach_analyze", "ANALYZE {t}"),
]  # fmt: skip
CREATE = {
    "nav": "CREATE TABLE {t} (LIKE p.navpoint INCLUDING DEFAULTS INCLUDING CONSTRAINTS,"
    " CHECK (terrain_id = {tid}))",
    "reach": "CREATE TABLE {t} (LIKE p.reachspec INCLUDING DEFAULTS INCLUDING CONSTRAINTS"
    " INCLUDING GENERATED, CHECK (terrain_id = {tid}))",
}
Steps = list[tuple[str, str]]


class Load:
    """One partitioned load of the bench files as terrain `tid`, its phases timed."""

    def __init__(self, nav: Path, tid: int) -> None:
        self.nav, self.reach = nav, nav.with_name("bench.reachspecs.csv")
        self.tid = tid
        self.tables = {"nav": f"navpoint_{tid}", "reach": f"reachspec_{tid}"}
        self.seconds: dict[str, float] = {}
        self.seen = gd._Navpoints()
        self.ids = np.zeros(0, dtype=np.int64)

    def run(self, conn: psycopg.Connection, table: str, steps: Steps) -> None:
        t = self.tables[table]
        for phase, template in steps:
            names = {
                k: sql.Identifier(f"{t}_{k}") for k in ("nav_pkey", "nav_ext_key", "reach_pkey")
            }
            statement = sql.SQL(template).format(
                t=sql.Identifier("p", t), k=sql.Identifier(f"{t}_{phase}"),
                tid=sql.Literal(self.tid), **names,
            )  # fmt: skip
            start = time.perf_counter()
            conn.execute(statement)
            self.seconds[phase] = time.perf_counter() - start

    def create(self, conn: psycopg.Connection, table: str) -> None:
        self.run(conn, table, [(f"create_{table}", CREATE[table])])

    def _copy(self, conn: psycopg.Connection, table: str, blocks: Iterator[bytes]) -> None:
        kind = "navpoint" if table == "nav" else "reachspec"
        statement = gd.copy_statement(kind, sql.Identifier("p", self.tables[table]), freeze=True)
        start = time.perf_counter()
        gd._copy(conn, statement, blocks)
        self.seconds[f"copy_{table}"] = time.perf_counter() - start

    def copy_navpoints(self, conn: psycopg.Connection) -> None:
        with open(self.nav, "rb") as stream:
            cols = read_columns(stream)
            n = gd._lines(self.nav, stream.tell())
            self.ids = gd._reserve(conn, "p.navpoint", n)
            self._copy(conn, "nav", navpoint_blocks(stream, cols, self.ids, self.tid, self.seen))

    def copy_reachspecs(self, conn: psycopg.Connection) -> None:
        with open(self.reach, "rb") as stream:
            cols = read_columns(stream)
            m = gd._lines(self.reach, stream.tell())
            rids = gd._reserve(conn, "p.reachspec", m)
            blocks = reachspec_blocks(stream, cols, self.seen, self.ids, rids, self.tid)
            self._copy(conn, "reach", blocks)


def read_columns(stream: Any) -> list[str]:
    names = {"id": "ext_id", "from": "from_id", "to": "to_id"}
    return [names.get(c, c) for c in stream.readline().decode().strip().split(",")]


def navpoint_blocks(stream: Any, cols: list[str], ids: np.ndarray, tid: int,
                    seen: gd._Navpoints) -> Iterator[bytes]:  # fmt: skip
    done = 0
    for block in gd._blocks(stream):
        c = dict(zip(cols, gd._fields(block, len(cols)), strict=True))
        yield gd._navpoint_rows(c, done, ids, tid, 0, seen)
        done += len(c["ext_id"])


def reachspec_blocks(stream: Any, cols: list[str], seen: gd._Navpoints, ids: np.ndarray,
                     rids: np.ndarray, tid: int) -> Iterator[bytes]:  # fmt: skip
    nav = seen.arrays()
    done = 0
    for block in gd._blocks(stream):
        c = dict(zip(cols, gd._fields(block, len(cols)), strict=True))
        yield gd._reachspec_rows(c, nav, ids, rids[done:], seen.row, tid, 0)
        done += len(c["from_id"])


def _session(conn: psycopg.Connection) -> None:
    conn.execute("SET maintenance_work_mem = '512MB'")
    conn.execute("SET work_mem = '256MB'")


def _terrain(conn: psycopg.Connection, tid: int | None = None) -> int:
    row = conn.execute(
        "INSERT INTO iia.terrain (id, name, srid, unit_m, walk_speed) OVERRIDING SYSTEM VALUE"
        " VALUES (coalesce(%s, nextval(pg_get_serial_sequence('iia.terrain', 'id'))),"
        " 'bench', 0, 0.01905, 440) RETURNING id",
        (tid,),
    ).fetchone()
    assert row is not None
    return int(row[0])


def one_transaction(url: str, nav: Path) -> tuple[float, dict[str, float]]:
    with psycopg.connect(url) as conn:
        _session(conn)
        start = time.perf_counter()
        with conn.transaction():
            load = Load(nav, _terrain(conn))
            load.create(conn, "nav")
            load.copy_navpoints(conn)
            load.run(conn, "nav", NAV_BUILDS + NAV_KEYS)
            load.create(conn, "reach")
            load.copy_reachspecs(conn)
            load.run(conn, "reach", REACH_GIST + REACH_BTREES + REACH_KEYS)
        total = time.perf_counter() - start
        load.seconds["foreign_keys"] = _merged_fks(conn, "p." + load.tables["reach"])
    return total, load.seconds


def _merged_fks(conn: psycopg.Connection, table: str) -> float:
    """The partition's validated foreign keys (2: the attach took the built ones over)."""
    row = conn.execute(
        "SELECT count(*) FROM pg_constraint WHERE conrelid = %s::regclass AND contype = 'f'"
        " AND convalidated AND conparentid <> 0",
        (table,),
    ).fetchone()
    return float(row[0]) if row else 0.0


def two_connections(url: str, nav: Path) -> tuple[float, dict[str, float]]:
    with psycopg.connect(url, autocommit=True) as a, psycopg.connect(url, autocommit=True) as b:
        _session(a)
        _session(b)
        start = time.perf_counter()
        row = a.execute("SELECT nextval(pg_get_serial_sequence('iia.terrain', 'id'))").fetchone()
        assert row is not None
        load = Load(nav, int(row[0]))
        with a.transaction():
            load.create(a, "nav")
            load.copy_navpoints(a)
        side = _thread(lambda: load.run(b, "nav", NAV_BUILDS))
        with a.transaction():
            load.create(a, "reach")
            load.copy_reachspecs(a)
        side.join()
        side = _thread(lambda: load.run(b, "reach", REACH_BTREES))
        load.run(a, "reach", REACH_GIST)
        side.join()
        with a.transaction():
            _terrain(a, load.tid)
            load.run(a, "nav", NAV_KEYS)
            load.run(a, "reach", REACH_KEYS)
        total = time.perf_counter() - start
        load.seconds["foreign_keys"] = _merged_fks(a, "p." + load.tables["reach"])
    return total, load.seconds


def _thread(work: Callable[[], None]) -> threading.Thread:
    t = threading.Thread(target=work)
    t.start()
    return t
