"""The stored metrics of loaded runs, computed from the parsed samples in memory.

A batch of short runs is validated in memory before it is written (loaders.observation_batches),
so its samples are at hand as arrays: `store_loaded_metrics` computes their metrics with
`service.measure.metrics.batch_metrics` (the numpy implementation of `iia_api.compute_run_metrics`
at the stored defaults: v_min 0.01905 m/s, CCD jitter 0°, HRL jitter 0.005°), inserts the
`iia.run_metric_store` rows and deletes the runs' marks from `iia.run_metric_dirty`, so the deferred
trigger (migrations/0005) does not recompute them with the SQL pipeline at COMMIT. Runs whose
mark is set again later in the transaction (another write to them) are recomputed by the SQL
as before. Long, streamed runs are not held in memory and keep the SQL at COMMIT.

Equality with the SQL: `tests/test_load_metrics.py` compares the stored rows of loaded runs
with `iia_api.compute_run_metrics` on the same runs (docs/observations.md, Performance).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import psycopg
from psycopg import sql

from service.measure.metrics import INT_KEYS, METRIC_KEYS, batch_metrics
from service.measure.store import run_contexts
from service.measure.trace import Trace
from service.metric_catalogue import CCD_JITTER_DEG, HRL_JITTER_DEG, V_MIN

_TYPES = ["int8[]", "text[]"] + [f"{'int8' if k in INT_KEYS else 'float8'}[]" for k in METRIC_KEYS]
_INSERT = sql.SQL(
    "INSERT INTO iia.run_metric_store (run_id, terrain_id, category, subject, route_config_id,"
    " source, sl_from, {cols}) SELECT m.run_id, r.terrain_id, r.category, r.subject,"
    " r.route_config_id, r.source, m.sl_from, {mcols} FROM unnest({args})"
    " AS m (run_id, sl_from, {cols}) JOIN iia.run r ON r.id = m.run_id"
).format(
    cols=sql.SQL(", ").join(map(sql.Identifier, METRIC_KEYS)),
    mcols=sql.SQL(", ").join(sql.Identifier("m", k) for k in METRIC_KEYS),
    args=sql.SQL(", ").join(sql.SQL("%s::" + t) for t in _TYPES),
)


def store_loaded_metrics(conn: psycopg.Connection, runs: Sequence[tuple[int, np.ndarray]]) -> None:
    """Compute and insert the metrics of freshly written runs (id, samples in time order as
    the array of `loaders.observation_copy.samples`) and clear their dirty marks; the
    caller's transaction holds their runs and observations."""
    runs = [(rid, a) for rid, a in runs if len(a)]
    if not runs:
        return
    ids = [rid for rid, _ in runs]
    ctx = run_contexts(conn, ids)
    cols = batch_metrics(
        [Trace.from_array(a) for _, a in runs],
        sl_from=[ctx[r].sl_points for r in ids],
        v_min=np.array([V_MIN / ctx[r].unit_m for r in ids]),
        ccd_jitter_deg=CCD_JITTER_DEG,
        hrl_jitter_deg=HRL_JITTER_DEG,
    )
    values: list[Any] = [ids, [ctx[r].sl_from for r in ids]]
    for k in METRIC_KEYS:
        col = cols[k]
        if k in INT_KEYS:
            values.append([int(x) for x in col])
        else:
            values.append([None if np.isnan(x) else float(x) for x in col])
    conn.execute(_INSERT, values)
    conn.execute("DELETE FROM iia.run_metric_dirty WHERE run_id = ANY(%s)", (ids,))
