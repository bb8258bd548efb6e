"""Benchmark: the observation load with the stored metrics computed in memory from the parsed
samples (loaders/observation_metrics.py) against the same load with the SQL window pipeline
at each COMMIT (the previous way), both against a raw COPY of the same file.

    .venv/bin/python bench/bench_load_metrics.py [--observations 1000000] [--runs 2000]

In a throwaway database: one synthetic multi-run CSV (bench_observations.write_log), a raw
COPY into an unindexed table (the baseline), then `load_jobs` with one process into two new
terrains in alternating order, best of 2 each: "numpy" as shipped, "sql" with the in-memory
step switched off (the trigger computes every run at COMMIT). The stored metrics of both
loads are compared run by run (to 1e-9). Results go to the `load_metrics` section of
BENCHMARKS.md.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import psycopg
from psycopg import sql

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import loaders.observation_metrics as om
from bench.bench_observations import raw_copy, write_log
from bench.benchlib import machine, write_section
from loaders.observation_files import Job, load_jobs, terrain
from loaders.observations import RunMeta
from service.measure.metrics import METRIC_KEYS
from tests.support.database import fresh_database

SHIPPED = om.store_loaded_metrics
PATCH = vars(om)  # the loader calls om.store_loaded_metrics: switched off for "sql"


def load_once(conn: psycopg.Connection, log: Path, name: str, in_memory: bool, runs: int) -> float:
    conn.execute("INSERT INTO iia.terrain (name, unit_m, walk_speed) VALUES (%s, 1, 440)", (name,))
    conn.commit()
    PATCH["store_loaded_metrics"] = SHIPPED if in_memory else (lambda conn, runs: None)
    try:
        t0 = time.perf_counter()
        result = load_jobs(conn, terrain(conn, name), [Job(log, RunMeta("H1"))], workers=1)
        dt = time.perf_counter() - t0
    finally:
        PATCH["store_loaded_metrics"] = SHIPPED
    assert result.count("loaded") == runs, result.as_dict()
    return dt


def metrics_of(conn: psycopg.Connection, name: str) -> list[tuple[Any, ...]]:
    query = sql.SQL(
        "SELECT r.ext_key, {} FROM iia.run_metric_store m JOIN iia.run r ON r.id = m.run_id"
        " JOIN iia.terrain t ON t.id = r.terrain_id WHERE t.name = %s ORDER BY r.ext_key"
    ).format(sql.SQL(", ").join(sql.Identifier("m", k) for k in METRIC_KEYS))
    return conn.execute(query, (name,)).fetchall()


def close(a: Any, b: Any) -> bool:
    if a is None or b is None:
        return a is b
    return bool(abs(a - b) <= 1e-9 * max(1.0, abs(b)))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--observations", type=int, default=1_000_000)
    ap.add_argument("--runs", type=int, default=2_000)
    args = ap.parse_args()
    with (
        fresh_database("iia_bench") as url,
        tempfile.TemporaryDirectory() as tmp,
        psycopg.connect(url) as conn,
    ):
        conn.execute("SET statement_timeout = 0")
        log = Path(tmp) / "log.csv"
        write_log(log, args.observations, args.runs)
        n = (args.observations // args.runs) * args.runs
        raw = raw_copy(conn, log)
        best: dict[str, float] = {}
        for k, mode in enumerate(("sql", "numpy", "sql", "numpy")):
            dt = load_once(conn, log, f"{mode}-{k}", mode == "numpy", args.runs)
            best[mode] = min(best.get(mode, dt), dt)
        a, b = metrics_of(conn, "numpy-1"), metrics_of(conn, "sql-0")
        equal = len(a) == len(b) == args.runs and all(
            x[0] == y[0] and all(close(p, q) for p, q in zip(x[1:], y[1:], strict=True))
            for x, y in zip(a, b, strict=True)
        )
    lines = [
        "## Observation load: metrics in memory against the SQL at COMMIT (bench/bench_load_metrics.py)",
        "",
        f"{machine()}; PostgreSQL 15; throwaway database; {n:,} synthetic observations in"
        f" {args.runs:,} runs, one multi-run CSV; one loading process; best of 2 alternating"
        " loads each. Other engineers' work shared the 2 cores.",
        "",
        "| load | seconds | observations/s | / raw COPY |",
        "|---|---|---|---|",
        f"| raw COPY into an unindexed table (baseline) | {raw:.1f} | {n / raw:,.0f} | 1 |",
        f"| `load_jobs`, metrics by the SQL pipeline at COMMIT (before) | {best['sql']:.1f} |"
        f" {n / best['sql']:,.0f} | {raw / best['sql']:.2f} |",
        f"| `load_jobs`, metrics from the parsed samples in memory (now) | {best['numpy']:.1f} |"
        f" {n / best['numpy']:,.0f} | {raw / best['numpy']:.2f} |",
        "",
        f"Speed-up of the load: **{best['sql'] / best['numpy']:.2f}×**. Stored metrics of the"
        f" two loads equal run by run (1e-9): **{equal}**. Both loads send the rows by binary"
        " COPY (loaders/observation_copy.py); bench_observations has the load with 2 processes"
        " and the COPY into the table's layout by binary and text.",
    ]
    write_section("load_metrics", lines)
    print("\n".join(lines))


if __name__ == "__main__":
    main()
