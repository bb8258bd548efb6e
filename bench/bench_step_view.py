"""The per-sample view `iia_api.observation_step` filtered to one run, against the form it had
before: `iia_api.trace_steps(ARRAY(SELECT id FROM iia.run), 1.0)`, whose sub-select argument
keeps the planner from inlining the function, so a `WHERE run_id = …` filtered the steps of
every run after computing them (the report's heading histograms queried it that way).

A synthetic multi-run log (bench_observations' generator) is loaded into a throwaway
database; the same runs are read both ways. Writes its section of BENCHMARKS.md.

Usage: .venv/bin/python bench/bench_step_view.py [--observations 2000000] [--runs 4000]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import psycopg

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench.bench_observations import write_log
from bench.benchlib import machine, write_section
from loaders.observation_files import Job, load_jobs, terrain
from loaders.observations import RunMeta
from tests.support.database import fresh_database

MARK = "step_view"
NEW = """SELECT count(*), sum(step_length), sum(heading_rad) FILTER (WHERE moving)
FROM iia_api.observation_step WHERE run_id = %s"""
OLD = """SELECT count(*), sum(step_length), sum(heading_rad) FILTER (WHERE moving)
FROM iia_api.trace_steps(ARRAY(SELECT r.id FROM iia.run r), 1.0) WHERE run_id = %s"""


def timed(conn: psycopg.Connection, query: str, runs: list[int]) -> tuple[list[float], list[Any]]:
    ms, rows = [], []
    for rid in runs:
        t0 = time.perf_counter()
        rows.append(conn.execute(query, (rid,)).fetchone())
        ms.append((time.perf_counter() - t0) * 1000.0)
    return ms, rows


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--observations", type=int, default=2_000_000)
    parser.add_argument("--runs", type=int, default=4000)
    parser.add_argument("--sample", type=int, default=5, help="runs read each way")
    args = parser.parse_args()
    r: dict[str, Any] = {"load": os.getloadavg()}
    with tempfile.TemporaryDirectory() as tmp, fresh_database("iia_bench") as url:
        log = Path(tmp) / "log.csv"
        write_log(log, args.observations, args.runs)
        with psycopg.connect(url) as conn:
            conn.execute("INSERT INTO iia.terrain (name, unit_m, walk_speed) VALUES ('s', 1, 440)")
            conn.commit()
            res = load_jobs(conn, terrain(conn, "s"), [Job(log, RunMeta("H1"))], workers=2)
            conn.commit()
            r["n"] = res.observations
            conn.autocommit = True
            conn.execute("VACUUM ANALYZE iia.observation")
            ids = [int(x[0]) for x in conn.execute("SELECT id FROM iia.run ORDER BY id")]
            step = max(1, len(ids) // args.sample)
            runs = ids[::step][: args.sample]
            r["new_ms"], new_rows = timed(conn, NEW, runs)
            r["old_ms"], old_rows = timed(conn, OLD, runs)
            r["same"] = new_rows == old_rows
    write(r, args)


def write(r: dict[str, Any], args: argparse.Namespace) -> None:
    new, old = statistics.median(r["new_ms"]), statistics.median(r["old_ms"])
    lines = [
        "## The per-sample view filtered to one run (bench/bench_step_view.py)",
        "",
        f"{machine()}; local cluster; throwaway database. {r['n']:,} synthetic observations "
        f"in {args.runs:,} runs (one multi-run CSV, loaded with 2 processes); the count, "
        "the path length and a heading sum of one run from `iia_api.observation_step` filtered "
        f"by run_id, for {args.sample} runs spread over the table, median ms. Baseline, "
        "same run: the view's previous body, `iia_api.trace_steps` called with the array of "
        "every run id (a sub-select), with the same condition.",
        "",
        "| form | median ms |",
        "|---|---|",
        f"| `iia_api.observation_step` (inlined; the run_id condition reaches the scan) | {new:.2f} |",
        f"| previous form (every run computed, then filtered) | {old:.1f} |",
        "",
        f"Ratio previous / now: **{old / new:,.0f}×**; the same values both ways: "
        f"{r['same']}. The previous cost grows with the whole table, the new one with the "
        "run. Load average at the start (1, 5, 15 min): "
        f"{', '.join(f'{x:.2f}' for x in r['load'])}.",
        "",
    ]
    write_section(MARK, lines)


if __name__ == "__main__":
    main()
