"""Prototype benchmark: would list-partitioning the graph tables by terrain_id bring the
navgraph bulk load (1,000,000 navpoints, ~4,000,000 reachspecs) to 0.3 of a raw COPY?

Schema `p` here mirrors iia.navpoint and iia.reachspec (same columns, checks, generated end
coordinates, keys and foreign keys), list-partitioned by terrain_id. A load creates the
terrain's two partitions as plain tables with a `CHECK (terrain_id = …)`, COPYs the rows
(binary, FREEZE: the table is new in the transaction), builds that terrain's indexes, keys
and foreign keys, and ATTACHes them (the CHECK spares the attach its scan; the indexes and
foreign keys built are taken over, not re-built). The rows are parsed, checked and encoded
by loaders.graph_direct's own functions, as the loader does.

In one run, each on a fresh database with its raw COPY just before it:
- `current`: load_navgraph as it is (direct path, unpartitioned tables, bulk re-builds);
- `partition`: the partitioned load above, one transaction;
- `partition_2conn`: the same with the independent builds on two connections (the navpoint
  builds beside the reachspec COPY, the reachspec GiST beside its btrees), which needs the
  plain tables committed before they are attached: not one transaction (a crash leaves
  unattached tables behind), measured only to bound what parallel builds could give;
- the client's part alone (parse, check, encode every row; nothing sent);
- the server's part of the reachspec COPY alone (rows encoded beforehand), into a table
  like iia.reachspec, the same with FREEZE, and one without the generated end coordinates.

Writes the section `navgraph_partition` of BENCHMARKS.md.
Usage: .venv/bin/python bench/bench_navgraph_partition.py [--side 1000] [--rounds 3]
(the last line it prints is the whole result as JSON; `--render FILE` writes the section from it)
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import psycopg
from psycopg import sql

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench.bench_load_navgraph import RAW_TABLES, raw_copy, write_graph
from bench.benchlib import machine, write_section
from loaders import graph_direct as gd
from loaders.navgraph import load_navgraph
from tests.support.database import fresh_database

MARK = "navgraph_partition"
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
        base = gd._NAVPOINT_COPY if table == "nav" else gd._REACHSPEC_COPY
        parent = "iia.navpoint" if table == "nav" else "iia.reachspec"
        statement = _freeze(
            base.replace(parent, "{}"), sql.Identifier("p", self.tables[table]), conn
        )
        start = time.perf_counter()
        gd._copy(conn, statement, blocks)
        self.seconds[f"copy_{table}"] = time.perf_counter() - start

    def copy_navpoints(self, conn: psycopg.Connection) -> None:
        with open(self.nav, "rb") as stream:
            cols = _columns(stream)
            n = gd._lines(self.nav, stream.tell())
            self.ids = gd._reserve(conn, "p.navpoint", n)
            self._copy(conn, "nav", navpoint_blocks(stream, cols, self.ids, self.tid, self.seen))

    def copy_reachspecs(self, conn: psycopg.Connection) -> None:
        with open(self.reach, "rb") as stream:
            cols = _columns(stream)
            m = gd._lines(self.reach, stream.tell())
            rids = gd._reserve(conn, "p.reachspec", m)
            blocks = reachspec_blocks(stream, cols, self.seen, self.ids, rids, self.tid)
            self._copy(conn, "reach", blocks)


def _freeze(statement: str, table: sql.Identifier, conn: psycopg.Connection) -> str:
    """A COPY statement of graph_direct (its table as `{}`) into `table`, with FREEZE."""
    with_freeze = statement.replace("(FORMAT binary)", "(FORMAT binary, FREEZE)")
    return sql.SQL(with_freeze).format(table).as_string(conn)


def _columns(stream: Any) -> list[str]:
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


def current(url: str, nav: Path) -> tuple[float, dict[str, float]]:
    with psycopg.connect(url) as conn:
        start = time.perf_counter()
        report = load_navgraph(conn, "bench", nav)
        return time.perf_counter() - start, report.seconds


def server_copy(url: str, nav: Path) -> dict[str, float]:
    """The server's part of the reachspec COPY alone: the rows encoded first, then COPYed
    (best of 2) into a table like iia.reachspec (`generated`), the same created in the
    transaction with FREEZE (`freeze`), and one whose end coordinates are plain columns
    left NULL (`plain`)."""
    seen = gd._Navpoints()
    with open(nav, "rb") as stream:
        cols = _columns(stream)
        ids = np.arange(1, gd._lines(nav, stream.tell()) + 1, dtype=np.int64)
        for _ in navpoint_blocks(stream, cols, ids, 1, seen):
            pass
    reach = nav.with_name("bench.reachspecs.csv")
    with open(reach, "rb") as stream:
        cols = _columns(stream)
        rids = np.arange(1, gd._lines(reach, stream.tell()) + 1, dtype=np.int64)
        blocks = list(reachspec_blocks(stream, cols, seen, ids, rids, 1))
    like = {
        "generated": "INCLUDING DEFAULTS INCLUDING CONSTRAINTS INCLUDING GENERATED",
        "freeze": "INCLUDING DEFAULTS INCLUDING CONSTRAINTS INCLUDING GENERATED",
        "plain": "INCLUDING DEFAULTS INCLUDING CONSTRAINTS",
    }
    out: dict[str, float] = {}
    with psycopg.connect(url, autocommit=True) as conn:
        for i in range(2):
            for kind, including in like.items():
                table = f"copy_{kind}_{i}"
                ident = sql.Identifier(table)
                create = sql.SQL("CREATE TABLE {} (LIKE iia.reachspec {})").format(
                    ident,
                    sql.SQL(including),
                )
                statement = gd._REACHSPEC_COPY.replace("iia.reachspec", "{}")
                if kind == "freeze":
                    statement = _freeze(statement, ident, conn)
                else:
                    statement = sql.SQL(statement).format(ident).as_string(conn)
                    conn.execute(create)
                with conn.transaction():
                    if kind == "freeze":
                        conn.execute(create)
                    start = time.perf_counter()
                    gd._copy(conn, statement, iter(blocks))
                    seconds = time.perf_counter() - start
                out[kind] = min(out.get(kind, seconds), seconds)
                conn.execute(sql.SQL("DROP TABLE {}").format(ident))
    return out


def encode_only(nav: Path) -> dict[str, float]:
    """The client's part of the COPY alone: parse, check and encode every row, send nothing."""
    out: dict[str, float] = {}
    seen = gd._Navpoints()
    with open(nav, "rb") as stream:
        cols = _columns(stream)
        ids = np.arange(1, gd._lines(nav, stream.tell()) + 1, dtype=np.int64)
        start = time.perf_counter()
        for _ in navpoint_blocks(stream, cols, ids, 1, seen):
            pass
        out["navpoints"] = time.perf_counter() - start
    reach = nav.with_name("bench.reachspecs.csv")
    with open(reach, "rb") as stream:
        cols = _columns(stream)
        rids = np.arange(1, gd._lines(reach, stream.tell()) + 1, dtype=np.int64)
        start = time.perf_counter()
        for _ in reachspec_blocks(stream, cols, seen, ids, rids, 1):
            pass
        out["reachspecs"] = time.perf_counter() - start
    return out


MODES: dict[str, Callable[[str, Path], tuple[float, dict[str, float]]]] = {
    "current": current,
    "partition": one_transaction,
    "partition_2conn": two_connections,
}


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--side", type=int, default=1000, help="grid side (1000: 1M navpoints)")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--render", type=Path, help="write the section from a saved result")
    args = parser.parse_args()
    if args.render:
        write(json.loads(args.render.read_text()))
        return
    r: dict[str, Any] = {"load": os.getloadavg(), "rounds": [], "encode": []}
    with tempfile.TemporaryDirectory() as tmp:
        nav, r["n"], r["m"] = write_graph(Path(tmp), args.side)
        with fresh_database("iia_bench") as url:
            r["server_copy"] = server_copy(url, nav)
        print(json.dumps(r["server_copy"]), flush=True)
        for _ in range(args.rounds):
            r["encode"].append(encode_only(nav))
            for mode, fn in MODES.items():
                with fresh_database("iia_bench") as url:
                    with psycopg.connect(url) as conn:
                        conn.execute(RAW_TABLES)
                        conn.execute(SCHEMA)
                        conn.commit()
                    raw = raw_copy(url, nav, "raw_navpoint")
                    raw += raw_copy(url, nav.with_name("bench.reachspecs.csv"), "raw_reachspec")
                    total, seconds = fn(url, nav)
                run = {"mode": mode, "raw": raw, "total": total, "seconds": seconds}
                print(json.dumps(run), flush=True)
                r["rounds"].append(run)
    r["load_end"] = os.getloadavg()
    print(json.dumps(r), flush=True)
    write(r)


def _least(runs: list[dict[str, Any]], key: str) -> dict[str, Any]:
    return min(runs, key=lambda x: float(x[key]))


def _split(run: dict[str, Any]) -> tuple[float, float]:
    """(the rows' COPY, the rest of the load) in s."""
    s = run["seconds"]
    if run["mode"] == "current":
        copy = s["insert_navpoints"] + s["insert_reachspecs"]
    else:
        copy = s["copy_nav"] + s["copy_reach"]
    return copy, float(run["total"]) - copy


GROUPS = {
    "GiST (geom) of both": ("nav_gist", "reach_gist"),
    "primary keys": ("nav_pkey", "reach_pkey"),
    "(terrain_id, ext_id) key": ("nav_ext_key",),
    "reachspec source, target btrees": ("reach_source", "reach_target"),
    "foreign keys' validating joins": ("nav_fk_terrain", "reach_fk_source", "reach_fk_target"),
    "ANALYZE": ("nav_analyze", "reach_analyze"),
    "CREATE, key constraints from the indexes, ATTACH": (
        "create_nav", "create_reach", "nav_keys", "reach_keys", "nav_attach", "reach_attach",
    ),
}  # fmt: skip


def write(r: dict[str, Any]) -> None:
    rows, least, ratio = [], {}, {}
    raw = _least(r["rounds"], "raw")["raw"]
    for mode in MODES:
        run = _least([x for x in r["rounds"] if x["mode"] == mode], "total")
        least[mode] = run
        ratio[mode] = raw / run["total"]
        copy, rest = _split(run)
        rows.append(
            f"| {mode} | {raw:.1f} | {run['total']:.1f} | {copy:.1f} | {rest:.1f} | "
            f"**{raw / run['total']:.2f}** | {raw / copy:.2f} |"
        )
    enc = {k: min(e[k] for e in r["encode"]) for k in ("navpoints", "reachspecs")}
    ps = least["partition"]["seconds"]
    groups = {g: sum(ps[k] for k in keys) for g, keys in GROUPS.items()}
    sc = r["server_copy"]
    lines = [
        "## Partitioned graph tables: prototype (bench/bench_navgraph_partition.py)",
        "",
        f"{machine()}; PostgreSQL 15 + PostGIS 3, local cluster shared with other work; a "
        "fresh database for each load, its raw COPY of the same files (into unindexed tables, "
        "as in bench:load_navgraph) just before it. The synthetic grid of bench:load_navgraph: "
        f"{r['n']:,} navpoints, {r['m']:,} reachspecs. `current`: load_navgraph as it is (direct "
        "path, unpartitioned tables, bulk re-builds). `partition`: schema `p`, the graph tables "
        "with the same columns, checks, generated end coordinates, keys and foreign keys, "
        "list-partitioned by terrain_id; the load creates the terrain's partitions as plain "
        "tables with a `CHECK (terrain_id = …)`, COPYs its rows (binary, FREEZE; parsed, "
        "checked and encoded by loaders/graph_direct.py's functions), builds their indexes, "
        "keys and foreign keys, and ATTACHes them (no scan; the indexes and the validated "
        "foreign keys are taken over), in one transaction. `partition_2conn`: the same with the "
        "independent builds on a second connection (the navpoint builds during the reachspec "
        "COPY, the reachspec btrees beside its GiST); it commits the unattached tables first, "
        "so it is **not** one transaction (a failure or a crash leaves tables behind): measured "
        "only as the bound of parallel builds.",
        "",
        "| load | raw COPY s | load s | rows' COPY s | rest of the load s | ratio | "
        "ratio if the rest cost nothing |",
        "|---|---|---|---|---|---|---|",
        *rows,
        "",
        f"{len(r['rounds']) // len(MODES)} rounds of the three, interleaved; each row takes the "
        "shortest load of its mode, against the shortest raw COPY of all rounds (the same "
        "files and statement each time: the least disturbed). Every round "
        "(mode, raw s, load s): "
        + ", ".join(f"{x['mode']} {x['raw']:.1f}, {x['total']:.1f}" for x in r["rounds"])
        + ". Load average (1, 5, 15 min) at the start: "
        + ", ".join(f"{x:.2f}" for x in r["load"])
        + "; at the end: "
        + ", ".join(f"{x:.2f}" for x in r["load_end"])
        + " (the 2 cores are shared with other engineers' work).",
        "",
        "Where the shortest `partition` load's time goes (s): the rows' COPY "
        f"{ps['copy_nav']:.1f} (navpoints) + {ps['copy_reach']:.1f} (reachspecs); "
        + ", ".join(f"{g} {v:.1f}" for g, v in groups.items())
        + ". The client's part of the COPY alone (parse, check and encode every row, nothing "
        f"sent; shortest of the rounds): navpoints {enc['navpoints']:.1f} s, reachspecs "
        f"{enc['reachspecs']:.1f} s, one core. The server's part of the reachspec COPY alone "
        "(the rows encoded beforehand, best of 2): "
        f"{sc['generated']:.1f} s into a table like iia.reachspec, {sc['freeze']:.1f} s with "
        f"FREEZE into one created in the transaction, {sc['plain']:.1f} s with the four end "
        "coordinates (x1, y1, x2, y2, generated from geom since migration 0023) as plain "
        "columns left NULL.",
        "",
        f"**Result: the layout does not reach 0.3** (best {ratio['partition']:.2f}, one "
        f"transaction) **and does not beat the present load** ({least['partition']['total']:.1f} "
        f"s against {least['current']['total']:.1f} s, shortest of each). Per terrain the "
        "builds are the same work as the bulk re-builds of the unpartitioned tables, less one "
        "btree (terrain_id) and one of the two navpoint id keys: the GiSTs, the primary keys, "
        "the external-id key, the source and target btrees and the validating joins of the "
        f"foreign keys ({sum(groups.values()):.1f} s with ANALYZE) all stay; ATTACH takes over only "
        "a validated foreign key, so a partition's keys are validated as the table's were. COPY "
        f"FREEZE saves only the first reader's hint-bit pass (the COPY itself is no faster: "
        f"{sc['freeze']:.1f} against {sc['generated']:.1f} s). The rows' COPY alone (last "
        "column) caps any layout that keeps the present COPY: the client's encoding "
        f"({enc['navpoints'] + enc['reachspecs']:.1f} s, one core) overlaps the server's part, "
        f"of which the generated end coordinates take {sc['generated'] - sc['plain']:.1f} s of "
        f"the reachspecs' {sc['generated']:.1f} s. Builds on a second connection "
        f"({ratio['partition_2conn']:.2f}) overlap the navpoint builds with the reachspec COPY "
        "and the reachspec btrees with its GiST, at the price of the one-transaction guarantee, "
        "and still stay below 0.3 on 2 shared cores. A load at 0.3 needs a cheaper COPY (the "
        "end coordinates sent by the client instead of generated, the client's encoding spread "
        "over processes) and fewer or cheaper builds, whatever the layout.",
        "",
    ]
    write_section(MARK, lines)


if __name__ == "__main__":
    main()
