"""Benchmark: loading observation logs and computing the realism metrics (issue 4).

    .venv/bin/python bench/bench_observations.py [--observations 10000000] [--runs 20000]

In a throwaway database (created and dropped here): a synthetic multi-run CSV log is
loaded (1) by a raw COPY into an unindexed table — the baseline — and (2) by
`iia load observations` (parse, validate, hash, binary COPY into the partitioned table,
each run whole or not at all, committed in batches, metrics computed in memory and stored with the
runs); then the metrics of all runs are computed by SQL (one statement, two connections)
and in memory (numpy), and the latency until the metrics of one newly loaded run are
available is measured. A smaller sample compares binary COPY into table layouts. Results
go to the `observations` section of BENCHMARKS.md.
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import re
import resource
import struct
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import psycopg
from psycopg import sql

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from loaders import observation_copy as oc
from loaders import pg_binary as oc_bin
from loaders.observation_files import Job, load_jobs, terrain
from loaders.observations import RunMeta
from service.measure.metrics import batch_metrics
from service.measure.trace import load_traces
from service.metric_catalogue import CCD_JITTER_DEG, HRL_JITTER_DEG, V_MIN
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


#: The layouts compared (the loader's own rows COPYed into each); {t} is the table's name.
_PK = "CREATE TABLE {t} (LIKE iia.observation INCLUDING DEFAULTS INCLUDING CONSTRAINTS"
LAYOUTS = {
    "16 hash partitions + PK (run_id, seq) [chosen]": _PK
    + ", PRIMARY KEY (run_id, seq)) PARTITION BY HASH (run_id)",
    "4 hash partitions + PK (run_id, seq)": _PK
    + ", PRIMARY KEY (run_id, seq)) PARTITION BY HASH (run_id)",
    "plain table + PK (run_id, seq)": _PK + ", PRIMARY KEY (run_id, seq))",
    "plain table + BRIN (run_id), no key": _PK + "); CREATE INDEX ON {t} USING brin (run_id)",
    "plain table, no index": _PK + ")",
}
#: The iia.observation table itself (16 partitions, PK, the metric-marking insert trigger).
TABLE = "iia.observation (16 partitions + PK + insert trigger)"
#: The same as the loader writes it: the trigger's function skipped (migration 0025).
LOADED = "iia.observation as the loader writes it (the trigger's function skipped, 0025)"


def layout_rows(n: int) -> tuple[bytes, str]:
    """n observation rows in runs of 500, sorted by (run_id, seq) as the loader sends them:
    the loader's binary COPY stream and the previous loader's text COPY of the same rows."""
    rng = np.random.default_rng(3)
    per = 500
    body: list[bytes] = [oc_bin.SIGNATURE]
    text: list[str] = []
    for k in range(n // per):
        a = np.zeros((per, 8))
        a[:, 0] = 1_288_187_592_014 + 250 * np.arange(per)
        a[:, 1:6] = np.round(rng.random((per, 5)) * 1000, 3)
        a[:, 6:] = np.nan
        body.append(oc.copy_rows([1_000_000_000 + k], [a], 0))
        head = struct.pack("<BI", 1, 0x80000001).hex()
        text.extend(
            f"{1_000_000_000 + k}\t{i}\t{int(r[0])}\t{head}{struct.pack('<ddd', *r[1:4]).hex()}"
            f"\t{r[4]!r}\t{r[5]!r}\t\\N\t\\N\n"
            for i, r in enumerate(a.tolist())
        )
    body.append(oc_bin.TRAILER)
    return b"".join(body), "".join(text)


def _copy(
    conn: psycopg.Connection, target: str, data: bytes | str, *, as_loader: bool = False
) -> float:
    """Seconds to COPY `data` into `target` and commit; into iia.observation with the marks of
    its insert trigger deleted before the COMMIT, as the loader does (it stores the metrics);
    `as_loader`: in a transaction that skips the trigger's function, as the loader's do."""
    binary = isinstance(data, bytes)
    stmt = sql.SQL("COPY {} (run_id, seq, t_ms, geom, vx, vy, vz, yaw) FROM STDIN{}").format(
        sql.SQL(target) if "." in target else sql.Identifier(target),
        sql.SQL(" (FORMAT BINARY)" if binary else ""),
    )
    t0 = time.perf_counter()
    if as_loader:
        conn.execute("SELECT set_config('iia.load_new_runs', 'on', true)")
    with conn.cursor() as cur, cur.copy(stmt) as copy:
        for i in range(0, len(data), 1 << 20):
            copy.write(data[i : i + (1 << 20)])
    if target == "iia.observation":
        conn.execute("DELETE FROM iia.run_metric_dirty WHERE run_id >= 1000000000")
    conn.commit()
    return time.perf_counter() - t0


def layouts(conn: psycopg.Connection, n: int, rounds: int = 3) -> dict[str, float]:
    """Seconds (best of `rounds`, interleaved) to COPY the same n rows into each layout
    (binary), and into iia.observation itself by binary and by text COPY."""
    data, text = layout_rows(n)
    best: dict[str, float] = {}
    for _ in range(rounds):
        for label, ddl in LAYOUTS.items():
            conn.execute(sql.SQL(ddl.replace("{t}", "lay")))  # a constant of this file
            parts = 16 if label.startswith("16") else 4 if label.startswith("4") else 0
            for i in range(parts):
                conn.execute(
                    sql.SQL(
                        "CREATE TABLE {} PARTITION OF lay FOR VALUES WITH (MODULUS {}, REMAINDER {})"
                    ).format(sql.Identifier(f"lay_{i}"), sql.Literal(parts), sql.Literal(i))
                )
            conn.commit()
            dt = _copy(conn, "lay", data)
            best[label] = min(best.get(label, dt), dt)
            conn.execute("DROP TABLE lay")
            conn.commit()
        for label, body in ((LOADED, data), (TABLE, data), (TABLE + ", text COPY", text)):
            dt = _copy(conn, "iia.observation", body, as_loader=label == LOADED)
            best[label] = min(best.get(label, dt), dt)
            conn.execute("DELETE FROM iia.observation WHERE run_id >= 1000000000")
            conn.commit()
            conn.autocommit = True  # else the next COPY meets a key full of dead entries
            conn.execute("VACUUM iia.observation")
            conn.autocommit = False
    return best


def numpy_metrics(conn: psycopg.Connection, unit_m: float) -> tuple[float, float, list[float]]:
    """The in-memory metrics of every run (`batch_metrics`, the stored defaults) in chunks of
    500 runs: seconds reading the samples (`load_traces`), seconds computing, and the sums of
    cd, ccd, mcdd, nrd_r, nrd_skew, hrl (to compare with the SQL's)."""
    ids = [int(r[0]) for r in conn.execute("SELECT id FROM iia.run ORDER BY id")]
    conn.commit()
    read = compute = 0.0
    sums = np.zeros(6)
    for i in range(0, len(ids), 500):
        part = ids[i : i + 500]
        t0 = time.perf_counter()
        traces = load_traces(conn, part)
        t1 = time.perf_counter()
        cols = batch_metrics([traces[r] for r in part], v_min=V_MIN / unit_m,
                             ccd_jitter_deg=CCD_JITTER_DEG, hrl_jitter_deg=HRL_JITTER_DEG)  # fmt: skip
        compute += time.perf_counter() - t1
        read += t1 - t0
        sums += [np.nansum(cols[k]) for k in ("cd", "ccd", "mcdd", "nrd_r", "nrd_skew", "hrl")]
    conn.commit()
    return read, compute, [float(x) for x in sums]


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


def _cpu() -> float:
    """CPU seconds of this process and its finished children."""
    me, kids = (
        resource.getrusage(resource.RUSAGE_SELF),
        resource.getrusage(resource.RUSAGE_CHILDREN),
    )
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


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
        conn.commit()
        res["layouts"] = layouts(conn, args.layout_rows)  # into the empty table
        conn.execute("INSERT INTO iia.terrain (name, unit_m, walk_speed) VALUES ('b', 1, 440)")
        conn.commit()
        t = terrain(conn, "b")
        rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        cpu0 = _cpu()
        t0 = time.perf_counter()
        result = load_jobs(conn, t, [Job(log, RunMeta("H1"))], workers=2)
        res["load_s"] = time.perf_counter() - t0
        res["load_cpu_s"] = _cpu() - cpu0  # the loading processes' own CPU (not the server's)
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
        res["numpy_read_s"], res["numpy_s"], sums = numpy_metrics(conn, t.unit_m)
        assert all(
            abs(a - b) <= 1e-9 * max(1.0, abs(b)) for a, b in zip(sums, row[1:], strict=True)
        )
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
        res["jobs"] = jobs_speedup(conn, Path(tmp), args.jobs_observations, args.jobs_runs)
    res["load_after"] = os.getloadavg()[0]
    return res


def write_section(res: dict[str, float | dict[str, float]], args: argparse.Namespace) -> None:
    num = {k: float(v) for k, v in res.items() if isinstance(v, int | float)}
    n = num["n"]
    raw, load = num["raw_copy_s"], num["load_s"]
    mall, mpar = num["metrics_all_s"], num["metrics_parallel_s"]
    npy, npy_read = num["numpy_s"], num["numpy_read_s"]
    rread, rrec = num["report_read_s"], num["report_recompute_s"]
    lay, jobs = res["layouts"], res["jobs"]
    assert isinstance(lay, dict) and isinstance(jobs, dict)
    base = lay["plain table, no index"]
    # the server's COPY into iia.observation as the loader does it, scaled to the whole load
    copy_n = lay[LOADED] * n / args.layout_rows
    client = num["load_cpu_s"]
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
        "one duplicate look-up, one binary COPY and one INSERT) and stores each run's metrics, "
        "computed in memory from the parsed samples (numpy), in the same transaction, so the "
        "load figure includes computing every metric once.",
        "",
        "| measurement | value |",
        "|---|---|",
        f"| baseline: raw server-side `COPY` of the CSV into an unindexed table | "
        f"{raw:.1f} s, {n / raw:,.0f} obs/s |",
        f"| `iia load observations` (parse, validate, hash, binary COPY, metrics in memory, "
        "committed in batches; 2 processes, the default `--jobs`) | "
        f"{load:.1f} s, {n / load:,.0f} obs/s |",
        f"| ratio load / raw COPY | **{raw / load:.2f}** (aim >= 0.35) |",
        f"| CPU of the loading processes (Python: parse, validate, hash, encode, metrics) | "
        f"{client:.1f} s, {1e6 * client / n:.2f} µs per observation |",
        f"| peak RSS of the loading process (before the load: "
        f"{num['rss_before_mb']:.0f} MB) | {num['rss_peak_mb']:.0f} MB; "
        f"largest loading child process {num['rss_child_mb']:.0f} MB |",
        f"| the same loader on {jobs['n']:,.0f} observations ({args.jobs_runs:,} runs): "
        f"1 process / 2 processes (`--jobs 1` / `--jobs 2`), best of 2 each | "
        f"{jobs['1']:.1f} s / {jobs['2']:.1f} s: **{jobs['1'] / jobs['2']:.2f}x** |",
        f"| metrics of all runs by SQL (`iia_api.compute_run_metrics`, all runs at once) | "
        f"{mall:.1f} s, {n / mall:,.0f} obs/s |",
        f"| the same by SQL, `iia metrics --refresh --jobs 2` (chunks of 500 runs on 2 "
        f"connections) | {mpar:.1f} s, {n / mpar:,.0f} obs/s |",
        f"| metrics of all runs in memory (numpy `batch_metrics`, one process, chunks of 500 "
        f"runs), computing | {npy:.1f} s, **{n / npy:,.0f} obs/s** (aim >= 1,000,000); "
        f"{mall / npy:.1f}x the SQL |",
        f"| the same including reading the samples (`load_traces`, binary COPY) | "
        f"{npy + npy_read:.1f} s, {n / (npy + npy_read):,.0f} obs/s; "
        f"{mall / (npy + npy_read):.1f}x the SQL; sums of the metrics equal the SQL's (1e-9) |",
        f"| metrics of all runs, read from the stored table (`iia_api.run_metrics`) | "
        f"{num['metrics_read_s']:.3f} s |",
        f"| report-style read: every metric value of the terrain "
        f"(`iia_api.terrain_metric_values`) from the table | {rread:.3f} s |",
        f"| the same values recomputed from the observations | {rrec:.1f} s |",
        f"| ratio recompute / table read | **{rrec / rread:,.0f}x** |",
        f"| metrics of one newly loaded run (500 obs), median of 5 | "
        f"{num['latency_ms']:.1f} ms (aim <= 100) |",
        "",
        f"COPY of the same {args.layout_rows:,} rows (runs of 500, sorted by run_id, seq as the "
        "loader sends them; binary unless said) into each layout, empty, best of 3 interleaved "
        "rounds (ratio to the unindexed table):",
        "",
        "| layout | seconds | ratio |",
        "|---|---|---|",
        *[f"| {k} | {v:.2f} | {base / v:.2f} |" for k, v in lay.items()],
        "",
        f"Ceiling of the load ratio, from this run's own figures: the server's binary COPY into "
        f"the table as the loader does it costs {copy_n:.1f} s of CPU for the {int(n):,} rows "
        f"(a ratio of {raw / copy_n:.2f} to the raw COPY on one connection), and the loading "
        f"processes' Python {client:.1f} s; on 2 cores the load takes at least "
        f"({copy_n:.1f} + {client:.1f}) / 2 = {(copy_n + client) / 2:.1f} s, a ratio of at most "
        f"**{2 * raw / (copy_n + client):.2f}** (measured: {raw / load:.2f}). The Python part is "
        "parsing the CSV in blocks, the in-memory metrics and the binary COPY encoding, the "
        "server's part the keyed partitions (docs/observations.md, Performance).",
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
