"""The in-memory metrics (`service.measure.metrics`, numpy) against the SQL computation
(`iia_api.compute_run_metrics`) on the same runs, in the same run of the benchmark.

A synthetic multi-run log (bench_observations' generator: random walks with heading noise
and pauses, 4 samples/s) is loaded into a throwaway database on a UT2004 terrain. Then, on
the same runs: the SQL metrics of every run fetched to the client; the numpy metrics of the
same runs from arrays already in memory; the numpy metrics including reading the samples
(`load_traces`, one binary COPY). The columns are compared (largest relative difference).
Also the whole gps measurement profile in memory on the same traces (preprocessing and
metrics), against the same baseline.
Writes its section of BENCHMARKS.md.

Usage: .venv/bin/python bench/bench_metrics_numpy.py [--observations 1000000] [--runs 2000]
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import psycopg
from psycopg.rows import dict_row

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench.bench_observations import write_log
from bench.benchlib import machine, write_section
from loaders.observation_files import Job, load_jobs, terrain
from loaders.observations import RunMeta
from service.measure.metrics import METRIC_KEYS, batch_metrics
from service.measure.profiles import BUILTIN
from service.measure.store import measure_traces, run_contexts
from service.measure.trace import Trace, load_traces
from service.metric_catalogue import V_MIN
from service.terrains import UT2004_UNIT_M
from tests.support.database import fresh_database

MARK = "metrics_numpy"
#: Runs per load_traces call (bounds the client's memory).
LOAD_RUNS = 500


def best_of(k: int, f: Any) -> tuple[float, Any]:
    """The fastest of k timed calls of f, and its result."""
    best, out = math.inf, None
    for _ in range(k):
        t0 = time.perf_counter()
        out = f()
        best = min(best, time.perf_counter() - t0)
    return best, out


def max_rel_diff(sql_rows: list[dict[str, Any]], cols: dict[str, np.ndarray]) -> float:
    worst = 0.0
    for i, row in enumerate(sql_rows):
        for k in METRIC_KEYS:
            a, b = row[k], float(cols[k][i])
            if a is None:
                assert math.isnan(b), (row["run_id"], k)
                continue
            worst = max(worst, abs(float(a) - b) / max(1.0, abs(float(a))))
    return worst


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--observations", type=int, default=1_000_000)
    parser.add_argument("--runs", type=int, default=2000)
    parser.add_argument("--repeat", type=int, default=3, help="timed calls of each; best")
    args = parser.parse_args()
    r: dict[str, Any] = {"load": os.getloadavg()}
    with tempfile.TemporaryDirectory() as tmp, fresh_database("iia_bench") as url:
        log = Path(tmp) / "log.csv"
        write_log(log, args.observations, args.runs)
        with psycopg.connect(url) as conn:
            conn.execute(
                "INSERT INTO iia.terrain (name, unit_m, walk_speed) VALUES ('n', %s, 440)",
                (UT2004_UNIT_M,),
            )
            conn.commit()
            res = load_jobs(conn, terrain(conn, "n"), [Job(log, RunMeta("H1"))], workers=2)
            conn.commit()
            conn.autocommit = True
            conn.execute("VACUUM ANALYZE iia.observation")
            ids = [int(x[0]) for x in conn.execute("SELECT id FROM iia.run ORDER BY id")]
            r["n"], r["runs"] = res.observations, len(ids)

            def sql_all() -> list[dict[str, Any]]:
                with conn.cursor(row_factory=dict_row) as cur:
                    cur.execute(
                        "SELECT * FROM iia_api.compute_run_metrics(%s) ORDER BY run_id", (ids,)
                    )
                    return cur.fetchall()

            def load_all() -> list[Trace]:
                out: list[Trace] = []
                for i in range(0, len(ids), LOAD_RUNS):
                    part = load_traces(conn, ids[i : i + LOAD_RUNS])
                    out.extend(part[k] for k in ids[i : i + LOAD_RUNS])
                return out

            v_min = V_MIN / UT2004_UNIT_M
            r["sql_s"], sql_rows = best_of(args.repeat, sql_all)
            r["read_s"], traces = best_of(args.repeat, load_all)
            r["numpy_s"], cols = best_of(args.repeat, lambda: batch_metrics(traces, v_min=v_min))
            r["end_to_end_s"], _ = best_of(
                args.repeat, lambda: batch_metrics(load_all(), v_min=v_min)
            )
            r["max_rel_diff"] = max_rel_diff(sql_rows, cols)
            ctx = run_contexts(conn, ids)
            contexts = [ctx[i] for i in ids]
            r["gps_s"], _ = best_of(
                args.repeat, lambda: measure_traces(BUILTIN["gps"], traces, contexts)
            )
    r["load_end"] = os.getloadavg()
    write(r, args)


def write(r: dict[str, Any], args: argparse.Namespace) -> None:
    n = r["n"]

    def rate(s: float) -> str:
        return f"{n / s:,.0f}"

    lines = [
        "## In-memory metrics (numpy) vs the SQL computation (bench/bench_metrics_numpy.py)",
        "",
        f"{machine()}; local cluster; throwaway database. {n:,} synthetic observations in "
        f"{r['runs']:,} runs (bench_observations' random walks, UT2004 terrain, default "
        f"thresholds); best of {args.repeat} calls each, same runs, same process. Baseline: "
        "`iia_api.compute_run_metrics` of every run, rows fetched.",
        "",
        "| computation | s | samples/s | vs SQL |",
        "|---|---|---|---|",
        f"| SQL `iia_api.compute_run_metrics` (baseline) | {r['sql_s']:.2f} | {rate(r['sql_s'])} "
        "| 1.0x |",
        f"| numpy `batch_metrics`, samples in memory | {r['numpy_s']:.2f} | "
        f"{rate(r['numpy_s'])} | {r['sql_s'] / r['numpy_s']:.1f}x |",
        f"| reading the samples (`load_traces`, binary COPY) | {r['read_s']:.2f} | "
        f"{rate(r['read_s'])} | |",
        f"| numpy including the read | {r['end_to_end_s']:.2f} | {rate(r['end_to_end_s'])} | "
        f"{r['sql_s'] / r['end_to_end_s']:.1f}x |",
        f"| the gps measurement profile in memory (stops, RTS, 5 m resampling, metrics) | "
        f"{r['gps_s']:.2f} | {rate(r['gps_s'])} | {r['sql_s'] / r['gps_s']:.1f}x |",
        "",
        f"Largest relative difference of a metric between the two: {r['max_rel_diff']:.1e}. "
        "Load average at the start and at the end (1, 5, 15 min): "
        f"{', '.join(f'{x:.2f}' for x in r['load'])}; "
        f"{', '.join(f'{x:.2f}' for x in r['load_end'])} (a busy machine measures both "
        "sides slower; the ratio is what compares).",
        "",
    ]
    write_section(MARK, lines)


if __name__ == "__main__":
    main()
