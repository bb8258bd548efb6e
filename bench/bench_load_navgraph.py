"""Navgraph loader benchmark: a synthetic CSV navgraph of 1,000,000 navpoints and ~4,000,000
reachspecs, loaded with `load_navgraph`, beside a raw COPY of the same files into unindexed
tables in the same run (the ratio is the score; aim ≥ 0.3), for the loader as it is (direct
COPY into the graph tables) and for the staging path it replaced. Also, at a tenth of the size, the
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

from bench.benchlib import load_sentence, machine, write_section
from loaders.bulk import CHUNK
from loaders.graph_direct import load_csv_direct
from loaders.navgraph import load_navgraph
from tests.support.database import fresh_database

MARK = "load_navgraph"
SPACING = 200.0  # uu between grid neighbours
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


MODES = ("direct", "staging")
ROUNDS = 2


def _ratio(run: dict[str, Any]) -> float:
    return float(run["raw_nav"] + run["raw_reach"]) / float(run["total"])


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--side", type=int, default=1000, help="grid side (1000: 1M navpoints)")
    args = parser.parse_args()
    results: dict[str, Any] = {"load": os.getloadavg()}
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        nav, n, m = write_graph(Path(tmp), args.side)
        results.update(n=n, m=m, generate=time.perf_counter() - start)
        for mode in MODES * ROUNDS:  # a fresh database each, its raw COPY just before it
            with (
                fresh_database("iia_bench") as url,
                mock.patch(
                    "loaders.navgraph.load_csv_direct",
                    side_effect=None if mode == "direct" else lambda *_: False,
                    wraps=load_csv_direct if mode == "direct" else None,
                ),
            ):
                with psycopg.connect(url) as conn:
                    conn.execute(RAW_TABLES)
                    conn.commit()
                raw_nav = raw_copy(url, nav, "raw_navpoint")
                raw_reach = raw_copy(url, nav.with_name("bench.reachspecs.csv"), "raw_reachspec")
                total, seconds = run_loader(url, "bench", nav)
                run = {"raw_nav": raw_nav, "raw_reach": raw_reach, "total": total,
                       "seconds": seconds}  # fmt: skip
            print(mode, run, flush=True)
            results.setdefault("rounds", []).append((mode, run["total"], _ratio(run)))
            if mode not in results or _ratio(run) > _ratio(results[mode]):
                results[mode] = run  # the best of the rounds: the least disturbed
    results["load_end"] = os.getloadavg()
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


def _loads(r: dict[str, Any]) -> list[str]:
    rows = []
    for mode in MODES:
        x = r[mode]
        s = x["seconds"]
        raw = x["raw_nav"] + x["raw_reach"]
        nav_t, reach_t = _phase(s, NAV_PHASES), _phase(s, REACH_PHASES)
        rows += [
            f"| {mode} | {r['n']:,} navpoints | {x['raw_nav']:.1f} | {nav_t:.1f} | "
            f"{r['n'] / nav_t:,.0f} | **{x['raw_nav'] / nav_t:.2f}** |",
            f"| {mode} | {r['m']:,} reachspecs | {x['raw_reach']:.1f} | {reach_t:.1f} | "
            f"{r['m'] / reach_t:,.0f} | **{x['raw_reach'] / reach_t:.2f}** |",
            f"| {mode} | whole load (one transaction) | {raw:.1f} | {x['total']:.1f} | | "
            f"**{raw / x['total']:.2f}** |",
        ]
    return rows


def write(r: dict[str, Any]) -> None:
    small = r["small"]
    d, st = r["direct"], r["staging"]
    ds = d["seconds"]
    raw_d = d["raw_nav"] + d["raw_reach"]
    index_t = _phase(ds, ("index_navpoints", "index_reachspecs"))
    insert_t = _phase(ds, ("insert_navpoints", "insert_reachspecs"))
    ratio = {k: (x["raw_nav"] + x["raw_reach"]) / x["total"] for k, x in (("d", d), ("s", st))}
    lines = [
        "## Navgraph loader (bench/bench_load_navgraph.py)",
        "",
        f"{machine()}; PostgreSQL 15 + PostGIS 3, local cluster shared with other work; "
        "a throwaway database for each load. Synthetic CSV navgraph: a grid of "
        f"{r['n']:,} navpoints and {r['m']:,} reachspecs (right, up, both diagonals), "
        f"generated in {r['generate']:.0f} s. Baseline: raw `COPY` of the same two files into "
        "unindexed tables without constraints, in the loader's database just before it "
        "(same run). `direct`: the loader as it is (the client checks the CSV and COPYs "
        "binary rows with EWKB geometry straight into the graph tables, `loaders/graph_direct.py`); "
        "`staging`: the previous path, forced (COPY into staging tables, set-wise checks, "
        "INSERT … SELECT).",
        "",
        "| loader | rows | raw COPY s | loader s | loader rows/s | ratio (raw time / loader) |",
        "|---|---|---|---|---|---|",
        *_loads(r),
        "",
        f"Each loader's best of {ROUNDS} alternating rounds (by its ratio). Whole load, "
        f"staging time / direct time: **{st['total'] / d['total']:.2f}**; ratios "
        f"{ratio['d']:.2f} (direct) against {ratio['s']:.2f} (staging); every round in order "
        "(s, ratio): "
        + ", ".join(f"{m} {t:.1f} ({q:.2f})" for m, t, q in r["rounds"])
        + ". "
        + load_sentence(tuple(r["load"]), tuple(r["load_end"])),
        "",
        "Phases (s), direct: "
        + ", ".join(f"{k} {v:.1f}" for k, v in ds.items())
        + "; staging: "
        + ", ".join(f"{k} {v:.1f}" for k, v in st["seconds"].items())
        + ". `insert_*`: "
        "direct, parsing, checking, encoding and the COPY into the table (the client's work "
        "overlaps the server's: a thread sends while the next block is encoded); staging, the "
        "INSERT … SELECT (`copy_*` and `check_*` are its staging COPY and set-wise checks). "
        "`index_*`: the bulk path's re-builds after the rows are in, the same for both: the "
        "plain indexes (GiST on geom, btrees), the primary keys and the `(terrain_id, ext_id)` "
        "unique key, the foreign keys (one validating join each), the reachspec insert "
        "trigger, and ANALYZE.",
        "",
        f"The floor: the re-builds alone take {index_t:.1f} s of the direct load's "
        f"{d['total']:.1f} s (the rows' COPY {insert_t:.1f} s), so a load that keeps the "
        f"tables' keys, foreign keys and indexes reaches at most {raw_d / index_t:.2f} of the "
        "raw COPY on this machine even if its rows cost nothing. Graph tables partitioned by "
        "terrain (each load building only its own partitions' indexes and keys) do not raise "
        "it: the same builds remain (bench:navgraph_partition).",
        "",
        f"Row-by-row index maintenance against the bulk path, {small['n']:,} navpoints and "
        f"{small['m']:,} reachspecs (direct path, a fresh database each): row-by-row "
        f"{small['rowwise'][0]:.1f} s, bulk {small['bulk'][0]:.1f} s "
        f"(**{small['rowwise'][0] / small['bulk'][0]:.2f}×**). Re-building each index once "
        "at that size (s): "
        + ", ".join(f"`{k}` {v:.2f}" for k, v in small["index_builds"].items())
        + ".",
        "",
    ]
    write_section(MARK, lines)


if __name__ == "__main__":
    main()
