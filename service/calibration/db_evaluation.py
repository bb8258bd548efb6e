"""The database evaluation of a calibration before the in-memory one: every run stored,
followed into `iia.observation` (`service.follow.follow_run`; the commit of each run's
unit computes its metrics by SQL), read back from `iia_api.run_metrics` and deleted again.

Kept as the baseline of bench/bench_calibrate.py (the ratio of the in-memory evaluation to
this one) and as a cross-check: on the same pairs, seeds and constant-speed walker it gives
the same metrics as the in-memory evaluation (tests/test_calibrate.py).
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import psycopg
from psycopg.rows import dict_row

from service.calibration.factory import RunFactory, RunSpec
from service.calibration.inmemory import Measurer, RouteWalker
from service.calibration.objective import comparable
from service.calibration.pairs import Pair, run_seed
from service.db import atomic
from service.planner.params import ResolvedParams

#: Category of the temporary runs of a database evaluation (deleted when it ends).
TEMP_CATEGORY = "CALIBRATION"
_RAW = (
    "SELECT run_id, straight_line_distance, cd, ccd, nrd_r, hrl FROM iia_api.run_metrics"
    " WHERE run_id = ANY(%s)"
)
_MEASURED = (
    "SELECT run_id, straight_line_distance, cd, ccd, nrd_r, hrl FROM iia.measured_run"
    " WHERE run_id = ANY(%s) AND measurement = %s"
)


def db_evaluate(
    factory: RunFactory,
    pairs: Sequence[Pair],
    params: ResolvedParams | None,
    seed: int,
    walker: RouteWalker,
    seconds: dict[str, float] | None = None,
    measurement: Measurer | None = None,
) -> list[dict[str, float]]:
    """The comparable metrics of one run per pair, planned, stored, followed into the
    database, measured there (the SQL metrics of `raw`; another measurement profile as
    `iia measure` stores it) and deleted; `seconds` collects where the time went."""
    from service.follow import follow_run

    conn: psycopg.Connection = factory.conn
    sec = seconds if seconds is not None else {}
    ids: list[int] = []
    try:
        for p in pairs:
            t0 = time.perf_counter()
            plan = factory.plan(p, params, seed)
            spec = RunSpec("evaluated", params, walker)
            with atomic(conn):  # committed: the deferred trigger measures the run
                run_id = factory.store_plan(spec, p, plan, seed, category=TEMP_CATEGORY)
                ids.append(run_id)
                t1 = time.perf_counter()
                follow_run(conn, run_id, walker.params(run_seed(seed, "walk/" + p.key)))
            t2 = time.perf_counter()
            sec["planning"] = sec.get("planning", 0.0) + t1 - t0
            sec["following"] = sec.get("following", 0.0) + t2 - t1
        t0 = time.perf_counter()
        name = "raw" if measurement is None else measurement.name
        if name != "raw":
            from service.measure.store import measure_runs

            with atomic(conn):
                measure_runs(conn, name, ids, measurement.spec if measurement else None)
        with atomic(conn), conn.cursor(row_factory=dict_row) as cur:
            if name == "raw":
                rows = cur.execute(_RAW, (ids,)).fetchall()
            else:
                rows = cur.execute(_MEASURED, (ids, name)).fetchall()
        sec["metrics"] = sec.get("metrics", 0.0) + time.perf_counter() - t0
    finally:
        if ids:
            t0 = time.perf_counter()
            with atomic(conn):  # after rolling back an aborted transaction
                conn.execute("DELETE FROM iia.run WHERE id = ANY(%s)", (ids,))
            sec["cleanup"] = sec.get("cleanup", 0.0) + time.perf_counter() - t0
    by_id = {int(r["run_id"]): r for r in rows}
    unit = factory.units.unit_m
    return [comparable(by_id[i], unit) for i in ids]
