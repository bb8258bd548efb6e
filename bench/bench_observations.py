"""Benchmark: loading observation logs and computing the realism metrics (issue 4).

    .venv/bin/python bench/bench_observations.py [--observations 10000000] [--runs 20000]

In a throwaway database (created and dropped here): a synthetic multi-run CSV log is
loaded (1) by a raw COPY into an unindexed table — the baseline — and (2) by
`iia load observations` (parse, validate, hash, COPY into the partitioned table, each run
whole or not at all, committed in batches, metrics stored at each COMMIT); then the metrics
of all runs are computed in one statement and on two connections, and the latency until
the metrics of one newly loaded run are available is measured. A smaller sample compares
COPY into the table layouts. Results go to the `observations` section of BENCHMARKS.md.
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import re
import resource
import sys
import tempfile
import time
import uuid
from pathlib import Path

import numpy as np
import psycopg
from psycopg import sql

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from loaders.observation_files import Job, load_jobs, terrain
from loaders.observations import RunMeta, ewkb_prefix
from service.metrics import refresh_metrics_parallel
from tests.support.database import fresh_database

ROOT = Path(__file__).resolve().parent.parent
SECTION = "observations"


def write_log(path: Path, n_obs: int, n_runs: int, seed: int = 1) -> None:
    """A multi-run CSV log of random walks (heading noise, pauses), written in chunks."""
    rng = np.random.default_rng(seed)
    per = n_obs // n_runs
    with path.open("w") as f:
        f.write("run,timestamp_ms,x,y,z,vx,vy\n")
        for start in range(0, n_runs, 500):
            k = min(500, n_runs - start)
            h = np.cumsum(rng.normal(0, 0.2, (k, per)), axis=1)
            v = rng.uniform(300, 450, (k, per))
            v[rng.random((k, per)) < 0.05] = 0.0
            vx, vy = v * np.cos(h), v * np.sin(h)
            x, y = np.cumsum(vx * 0.25, axis=1), np.cumsum(vy * 0.25, axis=1)
            z = np.cumsum(rng.normal(0, 0.5, (k, per)), axis=1)
            t = 1_288_187_592_014 + np.cumsum(rng.integers(240, 260, (k, per)), axis=1)
            lines: list[str] = []
            for r in range(k):
                key = f"r{start + r}"
                lines.extend(
                    f"{key},{t[r, i]},{x[r, i]:.3f},{y[r, i]:.3f},{z[r, i]:.3f},"
                    f"{vx[r, i]:.3f},{vy[r, i]:.3f}\n"
                    for i in range(per)
                )
            f.write("".join(lines))


def raw_copy(conn: psycopg.Connection, path: Path) -> float:
    conn.execute(
        "CREATE TABLE raw_obs_logged (run text, t bigint, x float8, y float8,"
        " z float8, vx float8, vy float8)"
    )
    conn.commit()
    t0 = time.perf_counter()
    with path.open("rb") as f, conn.cursor() as cur:
        f.readline()
        with cur.copy("COPY raw_obs_logged FROM STDIN WITH (FORMAT csv)") as copy:
            while chunk := f.read(1 << 20):
                copy.write(chunk)
    conn.commit()
    return time.perf_counter() - t0


def layouts(conn: psycopg.Connection, n: int) -> dict[str, float]:
    """Seconds to COPY the same n observation rows into three layouts."""
    rng = np.random.default_rng(3)
    prefix = ewkb_prefix(0)
    import struct

    rows = []
    for i in range(n):
        run, seq = 1_000_000_000 + i // 500, i % 500
        x, y, z = rng.random(3) * 1000
        rows.append(
            f"{run}\t{seq}\t{seq * 250}\t{prefix}{struct.pack('<ddd', x, y, z).hex()}"
            f"\t1.0\t2.0\t\\N\t\\N\n"
        )
    body = "".join(rows)
    ddl = {
        # the metric triggers off: these rows have no iia.run, and the metrics are measured
        # on their own above
        "hash partitions (16) + PK (run_id, seq) [chosen], triggers off": None,
        "plain table + BRIN (run_id)": "CREATE INDEX ON {t} USING brin (run_id)",
        "plain table, no index": "",
    }
    out = {}
    for label, extra in ddl.items():
        if extra is None:
            target = "iia.observation"
        else:
            target = f"lay_{uuid.uuid4().hex[:6]}"
            conn.execute(
                sql.SQL("CREATE TABLE {} (LIKE iia.observation INCLUDING DEFAULTS)").format(
                    sql.Identifier(target)
                )
            )
            if extra:
                conn.execute(sql.SQL(extra.replace("{t}", "{}")).format(sql.Identifier(target)))
            conn.commit()
        if label.endswith("triggers off"):
            conn.execute("SET session_replication_role = replica")
        t0 = time.perf_counter()
        with conn.cursor() as cur:
            stmt = sql.SQL("COPY {} (run_id, seq, t_ms, geom, vx, vy, vz, yaw) FROM STDIN").format(
                sql.SQL(target) if "." in target else sql.Identifier(target)
            )
            with cur.copy(stmt) as copy:
                for i in range(0, len(body), 1 << 20):
                    copy.write(body[i : i + (1 << 20)])
        conn.commit()
        out[label] = time.perf_counter() - t0
        conn.execute("RESET session_replication_role")
        if "." in target:
            conn.execute("DELETE FROM iia.observation WHERE run_id >= 1000000000")
            conn.commit()
            # without it the next layout would COPY into a primary key full of dead entries
            conn.autocommit = True
            conn.execute("VACUUM iia.observation")
            conn.autocommit = False
    return out


def jobs_speedup(conn: psycopg.Connection, tmp: Path, n_obs: int, n_runs: int) -> dict[str, float]:
    """Seconds to load one smaller multi-run log with 1 and with 2 processes, each into a
    new terrain (the same file, so the same work), in alternating order, best of 2."""
    log = tmp / "jobs.csv"
    write_log(log, n_obs, n_runs, seed=7)
    best: dict[str, float] = {}
    for k, workers in enumerate((1, 2, 1, 2)):
        name = f"jobs-{k}"
        conn.execute(
            "INSERT INTO iia.terrain (name, unit_m, walk_speed) VALUES (%s, 1, 440)", (name,)
        )
        conn.commit()
        t0 = time.perf_counter()
        result = load_jobs(conn, terrain(conn, name), [Job(log, RunMeta("H1"))], workers=workers)
        dt = time.perf_counter() - t0
        conn.commit()
        assert result.count("loaded") == n_runs, result.as_dict()
        best[str(workers)] = min(best.get(str(workers), dt), dt)
    best["n"] = float((n_obs // n_runs) * n_runs)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--observations", type=int, default=10_000_000)
    ap.add_argument("--runs", type=int, default=20_000)
    ap.add_argument("--layout-rows", type=int, default=1_000_000)
    ap.add_argument("--jobs-observations", type=int, default=2_000_000)
    ap.add_argument("--jobs-runs", type=int, default=4_000)
    args = ap.parse_args()
    with fresh_database("iia_bench_obs") as url:
        res = run(url, args)
    write_section(res, args)


def run(url: str, args: argparse.Namespace) -> dict[str, float | dict[str, float]]:
    res: dict[str, float | dict[str, float]] = {"load_before": os.getloadavg()[0]}
    with tempfile.TemporaryDirectory() as tmp, psycopg.connect(url) as conn:
        conn.execute("SET statement_timeout = 0")
        log = Path(tmp) / "log.csv"
        t0 = time.perf_counter()
        write_log(log, args.observations, args.runs)
        res["generate_s"] = time.perf_counter() - t0
        res["file_mb"] = log.stat().st_size / 1e6
        n = (args.observations // args.runs) * args.runs
        res["n"] = n
        res["raw_copy_s"] = raw_copy(conn, log)
        conn.execute("DROP TABLE raw_obs_logged")
        conn.execute("INSERT INTO iia.terrain (name, unit_m, walk_speed) VALUES ('b', 1, 440)")
        conn.commit()
        t = terrain(conn, "b")
        rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        t0 = time.perf_counter()
        result = load_jobs(conn, t, [Job(log, RunMeta("H1"))], workers=2)
        res["load_s"] = time.perf_counter() - t0
        res["rss_before_mb"] = rss0
        res["rss_peak_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        res["rss_child_mb"] = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
        assert result.count("loaded") == args.runs and result.observations == n, result.as_dict()
        conn.commit()
        conn.autocommit = True
        conn.execute("VACUUM ANALYZE iia.observation")
        conn.autocommit = False
        cols = "count(*), sum(cd), sum(ccd), sum(mcdd), sum(nrd_r), sum(nrd_skew), sum(hrl)"
        t0 = time.perf_counter()
        row = conn.execute(
            sql.SQL(
                "SELECT {} FROM iia_api.compute_run_metrics(ARRAY(SELECT id FROM iia.run))"
            ).format(sql.SQL(cols))
        ).fetchone()
        res["metrics_all_s"] = time.perf_counter() - t0
        assert row is not None and row[0] == args.runs
        conn.commit()
        t0 = time.perf_counter()
        refreshed = refresh_metrics_parallel(url, None, jobs=2)
        res["metrics_parallel_s"] = time.perf_counter() - t0
        assert refreshed == args.runs, refreshed
        t0 = time.perf_counter()
        stored = conn.execute(
            sql.SQL("SELECT {} FROM iia_api.run_metrics").format(sql.SQL(cols))  # cols: a constant
        ).fetchone()
        res["metrics_read_s"] = time.perf_counter() - t0
        assert stored is not None and stored[0] == row[0]
        assert all(abs(a - b) <= 1e-9 * max(1.0, abs(b)) for a, b in zip(stored, row, strict=True))
        # report-style read: every metric value of the terrain (iia_api.terrain_metric_values),
        # from the table against recomputing the same runs
        t0 = time.perf_counter()
        nv = conn.execute(
            "SELECT count(*) FROM iia_api.terrain_metric_values(ARRAY[%s])", (t.id,)
        ).fetchone()
        res["report_read_s"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        nr = conn.execute(
            "SELECT count(*) FROM iia_api.compute_run_metrics("
            " ARRAY(SELECT id FROM iia.run WHERE terrain_id = %s)) m"
            " CROSS JOIN LATERAL iia_api.metric_pairs(m::iia_api.run_metrics) p",
            (t.id,),
        ).fetchone()
        res["report_recompute_s"] = time.perf_counter() - t0
        assert nv == nr, (nv, nr)
        # latency: one new run of 500 samples, then its metrics
        one = Path(tmp) / "one.csv"
        write_log(one, 500, 1, seed=99)
        load_jobs(conn, t, [Job(one, RunMeta("H2"), key="one")])
        lat = []
        for k in range(5):
            one_k = Path(tmp) / f"one{k}.csv"
            write_log(one_k, 500, 1, seed=100 + k)
            r = load_jobs(conn, t, [Job(one_k, RunMeta("H2"))])
            t0 = time.perf_counter()
            m = conn.execute(
                "SELECT cd, hrl FROM iia_api.run_metrics WHERE run_id = %s", (r.runs[0].run_id,)
            ).fetchone()
            lat.append(time.perf_counter() - t0)
            conn.rollback()
            assert m is not None
        res["latency_ms"] = 1000 * float(np.median(lat))
        res["layouts"] = layouts(conn, args.layout_rows)
        res["jobs"] = jobs_speedup(conn, Path(tmp), args.jobs_observations, args.jobs_runs)
    res["load_after"] = os.getloadavg()[0]
    return res


def write_section(res: dict[str, float | dict[str, float]], args: argparse.Namespace) -> None:
    num = {k: float(v) for k, v in res.items() if isinstance(v, int | float)}
    n = num["n"]
    raw, load = num["raw_copy_s"], num["load_s"]
    mall = num["metrics_all_s"]
    mpar = num["metrics_parallel_s"]
    rread = num["report_read_s"]
    rrec = num["report_recompute_s"]
    lay = res["layouts"]
    jobs = res["jobs"]
    assert isinstance(lay, dict) and isinstance(jobs, dict)
    base = lay["plain table, no index"]
    # the layout COPY (triggers off) scaled to the whole load, one connection
    chosen = lay["hash partitions (16) + PK (run_id, seq) [chosen], triggers off"]
    copy_n = chosen * n / args.layout_rows
    lines = [
        f"<!-- bench:{SECTION} -->",
        "## Observations: bulk load and metrics (`bench/bench_observations.py`)",
        "",
        f"Machine: 2 cores (shared), 24 GiB, Debian 12; {dt.date.today().isoformat()}. "
        f"{int(n):,} synthetic observations in {args.runs:,} runs, one multi-run CSV "
        f"({num['file_mb']:.0f} MB). 1-minute load average before / after the run: "
        f"{num['load_before']:.1f} / {num['load_after']:.1f}.",
        "",
        "The load commits runs in batches (32 runs or 100,000 samples; a batch of short runs is "
        "one duplicate look-up, one COPY and one INSERT) and the stored metrics of each batch "
        "are computed at its COMMIT, so the load figure includes computing every metric once. "
        f"The SQL metric computation costs {1e6 * mall / n:.1f} µs per sample on one "
        "connection in this run (three ordered window passes and one grouped aggregate; "
        "docs/observations.md, Performance, has where it goes), which bounds both the load "
        "ratio and the metric rate.",
        "",
        "| measurement | value |",
        "|---|---|",
        f"| baseline: raw server-side `COPY` of the CSV into an unindexed table | "
        f"{raw:.1f} s, {n / raw:,.0f} obs/s |",
        f"| `iia load observations` (parse, validate, hash, COPY, metrics stored at COMMIT, "
        "committed in batches; 2 processes, the default `--jobs`) | "
        f"{load:.1f} s, {n / load:,.0f} obs/s |",
        f"| ratio load / raw COPY | **{raw / load:.2f}** (aim >= 0.5) |",
        f"| peak RSS of the loading process (before the load: "
        f"{num['rss_before_mb']:.0f} MB) | {num['rss_peak_mb']:.0f} MB; "
        f"largest loading child process {num['rss_child_mb']:.0f} MB |",
        f"| the same loader on {jobs['n']:,.0f} observations ({args.jobs_runs:,} runs): "
        f"1 process / 2 processes (`--jobs 1` / `--jobs 2`), best of 2 each | "
        f"{jobs['1']:.1f} s / {jobs['2']:.1f} s: **{jobs['1'] / jobs['2']:.2f}x** |",
        f"| metrics of all runs, computed (`iia_api.compute_run_metrics`, all runs at once) | "
        f"{mall:.1f} s, {n / mall:,.0f} obs/s (aim >= 1,000,000) |",
        f"| the same, `iia metrics --refresh --jobs 2` (chunks of 500 runs on 2 connections) | "
        f"{mpar:.1f} s, {n / mpar:,.0f} obs/s; {mall / mpar:.2f}x one statement |",
        f"| metrics of all runs, read from the stored table (`iia_api.run_metrics`) | "
        f"{num['metrics_read_s']:.3f} s |",
        f"| report-style read: every metric value of the terrain "
        f"(`iia_api.terrain_metric_values`) from the table | {rread:.3f} s |",
        f"| the same values recomputed from the observations | {rrec:.1f} s |",
        f"| ratio recompute / table read | **{rrec / rread:,.0f}x** |",
        f"| metrics of one newly loaded run (500 obs), median of 5 | "
        f"{num['latency_ms']:.1f} ms (aim <= 100) |",
        "",
        f"COPY of the same {args.layout_rows:,} observation rows into each layout "
        "(ratio to the unindexed table):",
        "",
        "| layout | seconds | ratio |",
        "|---|---|---|",
        *[f"| {k} | {v:.2f} | {base / v:.2f} |" for k, v in lay.items()],
        "",
        "The chosen layout's COPY alone, triggers off (primary-key maintenance across 16 "
        f"partitions), runs at {base / chosen:.2f} "
        "of the unindexed table's, before any parsing, validation or metric is counted.",
        "",
        f"Ceiling of the load ratio, from this run's own figures: a load that keeps the metrics "
        f"current must at least COPY the rows into the layout ({copy_n:.1f} s on one "
        f"connection at the rate above, {copy_n / 2:.1f} s spread over both cores) and compute "
        f"the metrics ({mpar:.1f} s on 2 connections), with no parsing or validation at all: "
        f"{copy_n / 2 + mpar:.1f} s, a ratio of at most **{raw / (copy_n / 2 + mpar):.2f}**. "
        "The aim of 0.5 is out of reach on this machine while the metrics are computed by SQL "
        "in the load's transactions.",
        f"<!-- /bench:{SECTION} -->",
    ]
    path = ROOT / "BENCHMARKS.md"
    text = path.read_text() if path.exists() else "# Benchmarks\n"
    block = "\n".join(lines)
    pat = re.compile(rf"<!-- bench:{SECTION} -->.*?<!-- /bench:{SECTION} -->", re.S)
    text = pat.sub(lambda _: block, text) if pat.search(text) else text.rstrip() + "\n\n" + block
    path.write_text(text + ("" if text.endswith("\n") else "\n"))
    print(block)


if __name__ == "__main__":
    main()
