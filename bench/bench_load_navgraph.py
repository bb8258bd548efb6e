"""Navgraph loader benchmark: a synthetic CSV navgraph of 1,000,000 navpoints and ~4,000,000
reachspecs, loaded with `load_navgraph`, beside a raw COPY of the same files into unindexed
tables in the same run (the ratio is the score; aim ≥ 0.5). Also, at a tenth of the size, the
loader with row-by-row index maintenance against the bulk path (indexes and foreign keys
re-built after the insert).

Runs on a throwaway database (created and dropped here); writes its section of BENCHMARKS.md.
Usage: .venv/bin/python bench/bench_load_navgraph.py [--side 1000]
"""

from __future__ import annotations

import argparse
import os
import random
import sys
import tempfile
import time
from pathlib import Path
from typing import Any
from unittest import mock

import psycopg

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench.benchlib import machine, write_section
from loaders.copy import CHUNK
from loaders.navgraph import load_navgraph
from tests.support.database import fresh_database

MARK = "load_navgraph"
SPACING = 200.0  # uu between grid neighbours
#: The previous measurement of this benchmark (before migration 0008 and the faster merge).
BEFORE: dict[str, Any] = {
    "date": "2026-12-13", "total": 297.6, "raw": 12.4, "ratio": 0.04,
    "phases": {"copy_navpoints": 3.9, "copy_reachspecs": 14.1, "check_navpoints": 3.9,
               "check_reachspecs": 2.7, "insert_navpoints": 22.3, "index_navpoints": 35.9,
               "insert_reachspecs": 56.9, "index_reachspecs": 156.9},
}  # fmt: skip
NAV_PHASES = ("copy_navpoints", "check_navpoints", "insert_navpoints", "index_navpoints")
REACH_PHASES = ("copy_reachspecs", "check_reachspecs", "insert_reachspecs", "index_reachspecs")


def write_graph(folder: Path, side: int) -> tuple[Path, int, int]:
    """A side × side grid with right, up and both diagonal reachspecs (~4 per navpoint)."""
    rnd = random.Random(2013)
    nav = folder / "bench.navpoints.csv"
    with open(nav, "w") as f:
        f.write("id,kind,x,y,z,flags\n")
        for j in range(side):
            f.writelines(
                f"Bench.PathNode{j * side + i},pathnode,{i * SPACING},{j * SPACING},"
                f"{rnd.uniform(0, 50):.2f},\n"
                for i in range(side)
            )
    reach = folder / "bench.reachspecs.csv"
    m = 0
    with open(reach, "w") as f:
        f.write("from,to,cost_factor,collision_radius,flags,one_way\n")
        for j in range(side):
            rows = []
            for i in range(side):
                a = j * side + i
                for di, dj in ((1, 0), (0, 1), (1, 1), (-1, 1)):
                    ii, jj = i + di, j + dj
                    if 0 <= ii < side and jj < side:
                        rows.append(f"Bench.PathNode{a},Bench.PathNode{jj * side + ii},1,72,,\n")
            m += len(rows)
            f.writelines(rows)
    return nav, side * side, m


RAW_TABLES = """
CREATE TABLE raw_navpoint (id text, kind text, x float8, y float8, z float8, flags text);
CREATE TABLE raw_reachspec (from_id text, to_id text, cost_factor float8,
                            collision_radius float8, flags text, one_way boolean);
"""


def raw_copy(url: str, path: Path, table: str) -> float:
    """COPY the CSV file (header skipped) into an unindexed table, in one transaction."""
    with psycopg.connect(url) as conn, open(path, "rb") as stream:
        stream.readline()
        start = time.perf_counter()
        with conn.cursor() as cur, cur.copy(f"COPY {table} FROM STDIN WITH (FORMAT csv)") as copy:
            while chunk := stream.read(CHUNK):
                copy.write(chunk)
        conn.commit()
        return time.perf_counter() - start


def run_loader(url: str, terrain: str, nav: Path) -> tuple[float, dict[str, float]]:
    with psycopg.connect(url) as conn:
        start = time.perf_counter()
        report = load_navgraph(conn, terrain, nav)
        return time.perf_counter() - start, report.seconds


def index_builds(url: str) -> dict[str, float]:
    """Seconds to re-build each non-unique index of the graph tables, one at a time."""
    out = {}
    with psycopg.connect(url, autocommit=True) as conn:
        conn.execute("SET maintenance_work_mem = '512MB'")
        for table in ("iia.navpoint", "iia.reachspec"):
            rows = conn.execute(
                "SELECT indexrelid::regclass::text, pg_get_indexdef(indexrelid) FROM pg_index"
                " WHERE indrelid = %s::regclass AND NOT indisunique",
                (table,),
            ).fetchall()
            for name, definition in rows:
                conn.execute(
                    psycopg.sql.SQL("DROP INDEX {}").format(
                        psycopg.sql.Identifier(*name.split("."))
                    )
                )
                start = time.perf_counter()
                conn.execute(definition)
                out[definition.split(" USING ")[1]] = time.perf_counter() - start
    return out


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--side", type=int, default=1000, help="grid side (1000: 1M navpoints)")
    args = parser.parse_args()
    results: dict[str, Any] = {"load": os.getloadavg()}
    with tempfile.TemporaryDirectory() as tmp, fresh_database("iia_bench") as url:
        start = time.perf_counter()
        nav, n, m = write_graph(Path(tmp), args.side)
        results.update(n=n, m=m, generate=time.perf_counter() - start)
        with psycopg.connect(url) as conn:
            conn.execute(RAW_TABLES)
            conn.commit()
        results["raw_nav"] = raw_copy(url, nav, "raw_navpoint")
        results["raw_reach"] = raw_copy(url, nav.with_name("bench.reachspecs.csv"), "raw_reachspec")
        results["total"], results["seconds"] = run_loader(url, "bench", nav)
        print(results, flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        small, sn, sm = write_graph(Path(tmp), args.side // 10 * 3 + 1)  # ~1/10 of the navpoints
        results["small"] = {"n": sn, "m": sm}
        for mode, bulk in (("rowwise", False), ("bulk", True)):
            # force the loader's choice between the row-wise and the bulk path
            with (
                mock.patch("loaders.graph.is_bulk", return_value=bulk),
                fresh_database("iia_bench") as url,
            ):
                results["small"][mode] = run_loader(url, "small", small)
                if bulk:
                    results["small"]["index_builds"] = index_builds(url)
        print(results["small"], flush=True)
    write(results)


def _phase(seconds: dict[str, float], phases: tuple[str, ...]) -> float:
    return sum(seconds.get(p, 0.0) for p in phases)


def write(r: dict[str, Any]) -> None:
    s = r["seconds"]
    nav_t, reach_t = _phase(s, NAV_PHASES), _phase(s, REACH_PHASES)
    small = r["small"]
    raw_t = r["raw_nav"] + r["raw_reach"]
    copy_t = _phase(s, ("copy_navpoints", "copy_reachspecs"))
    check_t = _phase(s, ("check_navpoints", "check_reachspecs"))
    insert_t = _phase(s, ("insert_navpoints", "insert_reachspecs"))
    index_t = _phase(s, ("index_navpoints", "index_reachspecs"))
    lines = [
        "## Navgraph loader (bench/bench_load_navgraph.py)",
        "",
        f"{machine()}; PostgreSQL 15 + PostGIS 3, local cluster shared with other work; "
        "throwaway database. Synthetic CSV navgraph: a grid of "
        f"{r['n']:,} navpoints and {r['m']:,} reachspecs (right, up, both diagonals), "
        f"generated in {r['generate']:.0f} s. Baseline: raw `COPY` of the same two files into "
        "unindexed tables without constraints, same connection type, same run.",
        "",
        "| rows | raw COPY s | raw rows/s | loader s | loader rows/s | ratio (raw time / loader) |",
        "|---|---|---|---|---|---|",
        f"| {r['n']:,} navpoints | {r['raw_nav']:.1f} | {r['n'] / r['raw_nav']:,.0f} | "
        f"{nav_t:.1f} | {r['n'] / nav_t:,.0f} | **{r['raw_nav'] / nav_t:.2f}** |",
        f"| {r['m']:,} reachspecs | {r['raw_reach']:.1f} | {r['m'] / r['raw_reach']:,.0f} | "
        f"{reach_t:.1f} | {r['m'] / reach_t:,.0f} | **{r['raw_reach'] / reach_t:.2f}** |",
        f"| whole load (one transaction) | {r['raw_nav'] + r['raw_reach']:.1f} | | "
        f"{r['total']:.1f} | | **{(r['raw_nav'] + r['raw_reach']) / r['total']:.2f}** |",
        "",
        f"Load average at the start (1, 5, 15 min): {', '.join(f'{x:.2f}' for x in r['load'])}.",
        "",
        "Loader phases (s): " + ", ".join(f"{k} {v:.1f}" for k, v in s.items()) + ". "
        "`copy_*` streams the file into a TEMP staging table; `check_*` are the set-wise "
        "validations (missing/duplicate ids, ranges, unknown navpoints); `insert_*` the "
        "INSERT … SELECT into the real tables (3-D length and LineStringZ computed there); "
        "`index_*` the bulk path's re-builds after the insert: the plain indexes, the primary "
        "keys and the `(terrain_id, ext_id)` unique key, the foreign keys (one validating join each), the "
        "reachspec insert trigger (dropped so that it does not capture every new row), and "
        "ANALYZE.",
        "",
        f"Before (same machine and size, {BEFORE['date']}; schema with the btree_gist "
        "`gist (terrain_id, geom)` indexes of migration 0002, dropped by 0008; the primary and "
        "unique keys maintained row by row, the insert trigger capturing every row, hash "
        f"joins in 32 MB): {BEFORE['total']:.1f} s against a raw COPY of "
        f"{BEFORE['raw']:.1f} s (a busier machine), ratio **{BEFORE['ratio']:.2f}**; phases "
        "(s): "
        + ", ".join(f"{k} {v:.1f}" for k, v in BEFORE["phases"].items())
        + ". Measured then at 90,601 navpoints and 360,600 reachspecs, the two composite "
        "indexes took 8.9 s of the 10.7 s of index builds (plain `gist (geom)`: 0.9 s "
        "reachspec, 0.2 s navpoint): PostgreSQL 15 cannot sort-build btree_gist columns."
        + f" Now {BEFORE['total'] / r['total']:.1f}× less wall time, the ratio "
        f"{(r['raw_nav'] + r['raw_reach']) / r['total'] / BEFORE['ratio']:.1f}× higher.",
        "",
        f"Why not 0.5: the staging COPY alone takes {copy_t:.1f} s (it is as fast as the raw "
        f"COPY, ratio {raw_t / copy_t:.2f}), with the set-wise checks {copy_t + check_t:.1f} s "
        f"(ratio {raw_t / (copy_t + check_t):.2f}); the INSERT … SELECTs into the logged, "
        f"keyed tables ({insert_t:.1f} s: the joins by external id, the geometries, "
        "row-at-a-time heap inserts and their WAL, which COPY batches) and the index, key "
        f"and foreign-key builds ({index_t:.1f} s) "
        "come on top. Each is needed for a guarantee (checked input, precise errors, "
        "constraints and indexes in the database); 0.5 would leave about "
        f"{2 * raw_t - copy_t - check_t:.1f} s for all of them.",
        "",
        f"Row-by-row index maintenance against the bulk path, {small['n']:,} navpoints and "
        f"{small['m']:,} reachspecs (a fresh database each): row-by-row "
        f"{small['rowwise'][0]:.1f} s, bulk {small['bulk'][0]:.1f} s "
        f"(**{small['rowwise'][0] / small['bulk'][0]:.2f}×**): the INSERTs "
        f"{small['rowwise'][1]['insert_navpoints'] + small['rowwise'][1]['insert_reachspecs']:.1f}"
        f" s → {small['bulk'][1]['insert_navpoints'] + small['bulk'][1]['insert_reachspecs']:.1f}"
        " s, plus the re-builds. Re-building each index once at that size (s): "
        + ", ".join(f"`{k}` {v:.2f}" for k, v in small["index_builds"].items())
        + ".",
        "",
    ]
    write_section(MARK, lines)


if __name__ == "__main__":
    main()
