"""Prototype benchmark: would list-partitioning the graph tables by terrain_id bring the
navgraph bulk load (1,000,000 navpoints, ~4,000,000 reachspecs) to 0.3 of a raw COPY?

The prototype (bench/partition_prototype.py): schema `p`, iia's graph tables partitioned by
terrain_id; a load creates the terrain's partitions as plain tables, COPYs (FREEZE), builds
their indexes, keys and foreign keys and ATTACHes them.

In one run, each on a fresh database with its raw COPY just before it:
- `current`: load_navgraph as it is (direct path, unpartitioned tables, bulk re-builds);
- `partition`: the prototype's load, one transaction;
- `partition_2conn`: the same with the independent builds on two connections (the navpoint
  builds beside the reachspec COPY, the reachspec GiST beside its btrees), which needs the
  plain tables committed before they are attached: not one transaction (a crash leaves
  unattached tables behind), measured only to bound what parallel builds could give;
- the client's part alone (parse, check, encode every row; nothing sent);
- the server's part of the reachspec COPY alone (rows encoded beforehand), into a table
  like iia.reachspec, the same with FREEZE, and one without the generated end coordinates.

Writes the section `navgraph_partition` of BENCHMARKS.md.
Usage: .venv/bin/python bench/bench_navgraph_partition.py [--side 1000] [--rounds 3]
(the last line it prints is the whole result as JSON; `--render FILE…` writes the section
from such results, the rounds of several runs pooled)
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import psycopg
from psycopg import sql

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench.bench_load_navgraph import RAW_TABLES, raw_copy, write_graph
from bench.benchlib import machine, write_section
from bench.partition_prototype import (
    SCHEMA,
    navpoint_blocks,
    one_transaction,
    reachspec_blocks,
    read_columns,
    two_connections,
)
from loaders import graph_direct as gd
from loaders.navgraph import load_navgraph
from tests.support.database import fresh_database

MARK = "navgraph_partition"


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
        cols = read_columns(stream)
        ids = np.arange(1, gd._lines(nav, stream.tell()) + 1, dtype=np.int64)
        for _ in navpoint_blocks(stream, cols, ids, 1, seen):
            pass
    reach = nav.with_name("bench.reachspecs.csv")
    with open(reach, "rb") as stream:
        cols = read_columns(stream)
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
                statement = gd.copy_statement("reachspec", ident, freeze=kind == "freeze")
                if kind != "freeze":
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
        cols = read_columns(stream)
        ids = np.arange(1, gd._lines(nav, stream.tell()) + 1, dtype=np.int64)
        start = time.perf_counter()
        for _ in navpoint_blocks(stream, cols, ids, 1, seen):
            pass
        out["navpoints"] = time.perf_counter() - start
    reach = nav.with_name("bench.reachspecs.csv")
    with open(reach, "rb") as stream:
        cols = read_columns(stream)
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
    parser.add_argument("--render", type=Path, nargs="+", help="saved results to write up")
    args = parser.parse_args()
    if args.render:
        write(pooled([json.loads(f.read_text()) for f in args.render]))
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


def pooled(results: list[dict[str, Any]]) -> dict[str, Any]:
    """One result from several runs: their rounds and client timings pooled, the server COPY
    timings of the runs that have them, the load averages of the first start and last end."""
    r = dict(results[0], runs=len(results), load_end=results[-1]["load_end"])
    r["rounds"] = [x for res in results for x in res["rounds"]]
    r["encode"] = [x for res in results for x in res["encode"]]
    copies = [res["server_copy"] for res in results if "server_copy" in res]
    r["server_copy"] = {k: min(c[k] for c in copies) for k in copies[0]}
    return r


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
        runs = [x for x in r["rounds"] if x["mode"] == mode]
        run = _least(runs, "total")
        own = max(x["raw"] / x["total"] for x in runs)
        least[mode] = run
        ratio[mode] = raw / run["total"]
        copy, rest = _split(run)
        rows.append(
            f"| {mode} | {raw:.1f} | {run['total']:.1f} | {copy:.1f} | {rest:.1f} | "
            f"**{raw / run['total']:.2f}** | {own:.2f} | {raw / copy:.2f} |"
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
        "path, unpartitioned tables, bulk re-builds). `partition`: schema `p` of "
        "bench/partition_prototype.py, the graph tables with the same columns, checks, "
        "generated end coordinates, keys and foreign keys, list-partitioned by terrain_id; the load creates the terrain's partitions as plain "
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
        "best ratio of a round to its own raw COPY | ratio if the rest cost nothing |",
        "|---|---|---|---|---|---|---|---|",
        *rows,
        "",
        f"{len(r['rounds']) // len(MODES)} rounds of the three, interleaved, in "
        f"{r.get('runs', 1)} run(s); each row takes the "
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
        "(the rows encoded beforehand; the shortest of 2 a run): "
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
