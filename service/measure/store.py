"""Stored measurements: a run's preprocessed trace and its metrics per measurement profile
(table `iia.measured_run`, migrations/0009), computed in memory and written with COPY.

`measure_runs` computes and stores; `ensure_measured` computes what a statistic needs and
is missing (bounded: beyond `MAX_ON_DEMAND_SAMPLES` it asks for `iia measure`);
`load_measured` reads preprocessed traces back. The raw profile is `iia.run_metric_store` and is
never stored here. Rows are deleted by triggers when their run changes (0009), and rows of
another digest than the profile's current one are treated as missing.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import psycopg
from psycopg import sql

from service.db import atomic
from service.errors import Conflict, InvalidInput
from service.measure.metrics import INT_KEYS, METRIC_KEYS, SlPoints, batch_metrics
from service.measure.preprocess import apply_profile_batch
from service.measure.profiles import RAW, get_measurement
from service.measure.spec import MeasurementSpec
from service.measure.trace import Trace, load_traces

#: Runs preprocessed and written per batch.
BATCH_RUNS = 200
#: The most samples a request may make the service measure on demand.
MAX_ON_DEMAND_SAMPLES = 2_000_000

_TRACE_COLS = ("t_ms", "x", "y", "z", "vx", "vy", "vz")
_COLS = ("run_id", "measurement", "spec_digest", *_TRACE_COLS, *METRIC_KEYS, "sl_from")
_TYPES = (
    ["int8", "text", "text", "int8[]"]
    + ["float8[]"] * 6
    + ["int8" if k in INT_KEYS else "float8" for k in METRIC_KEYS]
    + ["text"]
)

_COPY = sql.SQL("COPY iia.measured_run ({}) FROM STDIN (FORMAT BINARY)").format(
    sql.SQL(", ").join(map(sql.Identifier, _COLS))
)


@dataclass(frozen=True)
class RunContext:
    """What measuring a run needs besides its samples: its terrain's unit and the SL points
    (the route configuration's, else the run's start/destination navpoints; as the SQL)."""

    terrain_id: int
    unit_m: float
    sl_points: SlPoints
    sl_from: str


def run_contexts(conn: psycopg.Connection, run_ids: Sequence[int]) -> dict[int, RunContext]:
    rows = conn.execute(
        "SELECT r.id, r.terrain_id, t.unit_m, rc.id IS NOT NULL,"
        " ST_X(ns.geom), ST_Y(ns.geom), ST_Z(ns.geom), ST_X(nd.geom), ST_Y(nd.geom),"
        " ST_Z(nd.geom)"
        " FROM iia.run r JOIN iia.terrain t ON t.id = r.terrain_id"
        " LEFT JOIN iia.route_config rc ON rc.id = r.route_config_id"
        " LEFT JOIN iia.navpoint ns ON ns.id = coalesce(rc.start_id, r.start_id)"
        " LEFT JOIN iia.navpoint nd ON nd.id = coalesce(rc.dest_id, r.dest_id)"
        " WHERE r.id = ANY(%s)",
        (list(run_ids),),
    ).fetchall()
    out: dict[int, RunContext] = {}
    for rid, tid, unit_m, has_rc, *pts in rows:
        if pts[0] is not None and pts[3] is not None:
            sl: SlPoints = (np.array(pts[:3], dtype=float), np.array(pts[3:], dtype=float))
            src = "route_config" if has_rc else "run"
        else:
            sl, src = None, "observations"
        out[int(rid)] = RunContext(int(tid), float(unit_m), sl, src)
    return out


def measure_traces(
    spec: MeasurementSpec, traces: Sequence[Trace], contexts: Sequence[RunContext]
) -> tuple[list[Trace], dict[str, np.ndarray]]:
    """Preprocess the traces with `spec` and compute their metrics (with the profile's
    thresholds in each trace's terrain units): the preprocessed traces and metric columns."""
    pre = apply_profile_batch(spec, traces, [c.unit_m for c in contexts])
    m = spec.metrics
    cols = batch_metrics(
        pre,
        sl_from=[c.sl_points for c in contexts],
        v_min=np.array([m.v_min_mps / c.unit_m for c in contexts]),
        ccd_jitter_deg=m.ccd_jitter_deg,
        hrl_jitter_deg=m.hrl_jitter_deg,
    )
    return pre, cols


def _value(cols: dict[str, np.ndarray], k: str, i: int) -> Any:
    x = cols[k][i]
    if k in INT_KEYS:
        return int(x)
    return None if np.isnan(x) else float(x)


def measure_runs(
    conn: psycopg.Connection, name: str, run_ids: Sequence[int], spec: MeasurementSpec | None = None
) -> int:
    """Compute and store profile `name`'s measurements of `run_ids` (replacing theirs; runs
    without observations are skipped). The caller commits. Returns the runs written."""
    if name == RAW:
        raise InvalidInput(
            "the raw profile is iia.run_metric_store; nothing to store", field="measurement"
        )
    spec = spec or get_measurement(conn, name)
    digest = spec.digest()
    done = 0
    for i in range(0, len(run_ids), BATCH_RUNS):
        chunk = list(run_ids[i : i + BATCH_RUNS])
        traces = load_traces(conn, chunk)
        ids = [r for r in chunk if r in traces]
        ctx = run_contexts(conn, ids)
        ids = [r for r in ids if r in ctx]
        try:
            pre, cols = measure_traces(spec, [traces[r] for r in ids], [ctx[r] for r in ids])
        except ValueError as exc:
            raise InvalidInput(f"measurement profile {name!r}: {exc}", field="measurement") from exc
        conn.execute(
            "DELETE FROM iia.measured_run WHERE measurement = %s AND run_id = ANY(%s)",
            (name, chunk),
        )
        with conn.cursor() as cur, cur.copy(_COPY) as cp:
            cp.set_types(_TYPES)
            for k, (rid, tr) in enumerate(zip(ids, pre, strict=True)):
                cp.write_row(
                    (
                        rid,
                        name,
                        digest,
                        tr.t_ms.tolist(),
                        *(tr.xyz[:, j].tolist() for j in range(3)),
                        *(tr.v[:, j].tolist() for j in range(3)),
                        *(_value(cols, key, k) for key in METRIC_KEYS),
                        ctx[rid].sl_from,
                    )
                )
        done += len(ids)
    return done


def missing_runs(
    conn: psycopg.Connection,
    name: str,
    digest: str,
    *,
    terrain_ids: Sequence[int] | None = None,
    run_ids: Sequence[int] | None = None,
    category: str | None = None,
) -> tuple[list[int], int]:
    """Runs with observations (of the terrains, or the given runs; of `category`) that lack a
    current measurement of `name`, and their number of samples."""
    rows = conn.execute(
        "SELECT m.run_id, m.n_observations FROM iia.run_metric_store m"
        " WHERE (%(tids)s::int[] IS NULL OR m.terrain_id = ANY(%(tids)s::int[]))"
        " AND (%(rids)s::bigint[] IS NULL OR m.run_id = ANY(%(rids)s::bigint[]))"
        " AND (%(cat)s::text IS NULL OR m.category = %(cat)s::text)"
        " AND NOT EXISTS (SELECT 1 FROM iia.measured_run x WHERE x.run_id = m.run_id"
        " AND x.measurement = %(name)s AND x.spec_digest = %(digest)s)"
        " ORDER BY m.run_id",
        {
            "tids": None if terrain_ids is None else list(terrain_ids),
            "rids": None if run_ids is None else list(run_ids),
            "cat": category,
            "name": name,
            "digest": digest,
        },
    ).fetchall()
    return [int(r[0]) for r in rows], sum(int(r[1]) for r in rows)


def ensure_measured(
    conn: psycopg.Connection,
    name: str,
    *,
    terrain_ids: Sequence[int] | None = None,
    run_ids: Sequence[int] | None = None,
) -> str:
    """Make profile `name`'s measurements of the runs current before a statistic reads them:
    compute the missing ones (at most MAX_ON_DEMAND_SAMPLES samples; more is a Conflict that
    names the `iia measure` command), in a unit of their own (`service.db.atomic`). `raw` needs nothing. Returns `name`."""
    if name == RAW:
        return name
    spec = get_measurement(conn, name)
    todo, samples = missing_runs(
        conn, name, spec.digest(), terrain_ids=terrain_ids, run_ids=run_ids
    )
    if not todo:
        return name
    hint = f"run `iia measure --profile {name}` first"
    if samples > MAX_ON_DEMAND_SAMPLES:
        raise Conflict(
            f"measurement {name!r} is missing for {len(todo)} runs ({samples:,} samples, more"
            f" than {MAX_ON_DEMAND_SAMPLES:,} measured on demand): {hint}",
            field="measurement",
        )
    read_only = conn.execute("SHOW transaction_read_only").fetchone()
    if read_only is not None and read_only[0] == "on":
        raise Conflict(
            f"measurement {name!r} is missing for {len(todo)} runs and this service only"
            f" reads: {hint}",
            field="measurement",
        )
    with atomic(conn):
        conn.execute("SELECT pg_advisory_xact_lock(hashtext('iia.measure'), hashtext(%s))", (name,))
        todo, _ = missing_runs(conn, name, spec.digest(), run_ids=todo)  # another did them?
        measure_runs(conn, name, todo, spec)
    return name


def ensure_for_run(
    conn: psycopg.Connection, name: str, run_id: int, terrain_ids: Sequence[int] | None
) -> str:
    """`ensure_measured` for assessing one run: the run itself and its reference terrains
    (default: the run's own terrain)."""
    ensure_measured(conn, name, run_ids=[run_id])
    if terrain_ids is None:
        row = conn.execute("SELECT terrain_id FROM iia.run WHERE id = %s", (run_id,)).fetchone()
        terrain_ids = [int(row[0])] if row else []
    return ensure_measured(conn, name, terrain_ids=terrain_ids)


def load_measured(conn: psycopg.Connection, name: str, run_ids: Sequence[int]) -> dict[int, Trace]:
    """The stored preprocessed traces of profile `name` (runs without one are absent)."""
    rows = conn.execute(
        "SELECT run_id, t_ms, x, y, z, vx, vy, vz FROM iia.measured_run"
        " WHERE measurement = %s AND run_id = ANY(%s)",
        (name, list(run_ids)),
    ).fetchall()
    out: dict[int, Trace] = {}
    for rid, t, *cols in rows:
        a = [np.asarray(c, dtype=float) for c in cols]
        out[int(rid)] = Trace(
            np.asarray(t, dtype=np.int64), np.column_stack(a[:3]), np.column_stack(a[3:]), None
        )
    return out
