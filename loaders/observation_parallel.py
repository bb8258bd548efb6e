"""Load one big multi-run CSV log with several processes, so parsing and the server's work
(COPY, the metrics at each COMMIT) use every core.

Process k of n loads the runs whose position in the file is k modulo n (`csv_rows(share=…)`
splits the other lines for their run key only), on its own connection, with the same
`load_rows` as a serial load: each run is stored whole or not at all, duplicates (also
between the processes, through the unique content hash) are reported, and the outcomes are
merged back into file order. A log without a run column is one run and loads serially.
"""

from __future__ import annotations

import csv
import multiprocessing as mp
import queue
from collections.abc import Callable
from multiprocessing.sharedctypes import Synchronized
from typing import Any

import psycopg
from psycopg.conninfo import make_conninfo

from loaders.observation_batches import load_rows
from loaders.observation_formats import ALIASES, csv_rows
from loaders.observations import LoadResult, RunOutcome
from service.errors import LoadError

#: Smallest CSV file loaded by several processes (below, starting them costs more).
PARALLEL_BYTES = 32 << 20


def has_run_column(path: str, run_column: str) -> bool:
    """Whether the CSV header of `path` names the run key column (many runs per file)."""
    with open(path, "rb") as f:
        head = f.readline().decode("utf-8-sig", "replace")
    try:
        names = next(csv.reader([head]))
    except (csv.Error, StopIteration):
        return False
    cols = {ALIASES.get(n.strip().lower(), n.strip().lower()) for n in names}
    return run_column.lower() in cols


def child_url(conn: psycopg.Connection) -> str:
    """A connection string for another process, to the same database as `conn`."""
    return make_conninfo(conn.info.dsn, password=conn.info.password or None)


def load_shared(
    conn: psycopg.Connection,
    terrain: Any,
    job: Any,
    *,
    workers: int,
    run_column: str = "run",
    on_bytes: Callable[[int], None] | None = None,
) -> LoadResult:
    """Load the CSV log of `job` into `terrain` with `workers` processes; outcomes in file
    order. A process that fails adds one rejected outcome saying so; the outcomes of every
    process, the failed ones' included, are what each committed (loading the file again
    stores the rest)."""
    name = str(job.path)
    ctx = mp.get_context("spawn")
    results: mp.Queue[tuple[int, str, Any]] = ctx.Queue()
    progress = ctx.Value("q", 0)
    procs = [
        ctx.Process(
            target=_load_share,
            args=(child_url(conn), terrain, job, run_column, (k, workers), progress, results),
            name=f"iia-load-{k}",
            daemon=True,
        )
        for k in range(workers)
    ]
    for p in procs:
        p.start()
    got: dict[int, tuple[str, Any]] = {}
    reported = 0
    try:
        while len(got) < workers:
            try:
                k, kind, value = results.get(timeout=0.2)
                got[k] = (kind, value)
            except queue.Empty:
                dead = [
                    i for i, p in enumerate(procs) if i not in got and p.exitcode not in (None, 0)
                ]
                if dead:
                    code = procs[dead[0]].exitcode
                    got[dead[0]] = ("error", (f"process exited with code {code}", None))
            if on_bytes is not None and progress.value > reported:
                on_bytes(progress.value - reported)
                reported = progress.value
    finally:
        for p in procs:
            p.join(timeout=10)
            if p.is_alive():
                p.terminate()
    bad = [v for kind, v in got.values() if kind == "load_error"]
    if bad:  # the file itself (its header): every process finds the same
        file, reason, line = bad[0]
        raise LoadError(file, reason, line=line)
    merged = LoadResult()
    failed: list[str] = []
    for kind, value in got.values():
        if kind == "error":
            failed.append(value[0])
            value = value[1]
        if value is not None:
            merged.runs.extend(value.runs)
    merged.runs.sort(key=lambda r: r.first_line or 0)
    if failed:
        stored = merged.count("loaded")
        merged.runs.append(RunOutcome(
            file=name, key=job.key, status="rejected",
            error=f"{name}: a loading process failed ({failed[0]}); {stored} run(s) of the file"
            " are stored, load it again to store the rest",
        ))  # fmt: skip
    return merged


def _load_share(
    url: str,
    terrain: Any,
    job: Any,
    run_column: str,
    share: tuple[int, int],
    progress: Synchronized[int],
    results: mp.Queue[tuple[int, str, Any]],
) -> None:
    """One process's part: its share of the log's runs, on its own connection."""
    k = share[0]
    name = str(job.path)

    def advance(n: int) -> None:
        with progress.get_lock():
            progress.value += n

    res = LoadResult()
    conn: psycopg.Connection | None = None
    try:
        with psycopg.connect(url) as conn, job.path.open("rb") as f:
            conn.execute("SET statement_timeout = 0")
            conn.commit()
            rows = csv_rows(
                f, name, run_column=run_column, on_bytes=advance if k == 0 else None, share=share
            )
            load_rows(
                conn, terrain.id, terrain.srid, name, rows, job.meta,
                ext_key=job.key or job.path.stem, result=res,
            )  # fmt: skip
        results.put((k, "ok", res))
    except LoadError as exc:
        results.put((k, "load_error", (exc.file, exc.reason, exc.line)))
    except BaseException as exc:  # reported to the parent with what was committed
        text = str(exc).splitlines()[0] if str(exc) else ""
        if conn is not None:
            from loaders.observation_files import _confirm

            _confirm(conn, res.runs)
        results.put((k, "error", (f"{type(exc).__name__}: {text}", res)))
