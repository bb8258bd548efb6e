"""The in-memory metrics (`service.measure.metrics`) equal the SQL (`iia_api.compute_run_metrics`)
to 1e-9 on random traces: random walks with repeated positions, stops, exactly repeated and
slowly drifting headings (the sequential part of the heading runs), yaw present, absent or
partly present, vz present or absent, both kinds of terrain unit and several jitters.

Only the mean direction of NRD (and skew and kurtosis, which use it) is compared where it is
defined well: when the resultant of the headings is shorter than 1e-6 (e.g. two opposite
headings) its direction is rounding noise in either implementation; angles compare modulo
360 degrees.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import psycopg
import pytest
from hypothesis import HealthCheck, given, note, settings
from hypothesis import strategies as st
from psycopg.rows import dict_row

from service.measure.metrics import METRIC_KEYS, batch_metrics, row_of, trace_metrics
from service.measure.trace import Trace, load_traces
from tests.test_metrics import new_terrain, store_trace

UT2004 = 0.01905


def store(
    conn: psycopg.Connection,
    tid: int,
    tr: Trace,
    vz_known: bool,
    yaw_rows: list[float | None] | None,
    sl: tuple[np.ndarray, np.ndarray] | None,
) -> int:
    """A run with these samples (vz NULL unless known; start/destination navpoints for `sl`)."""
    vel = tr.v if vz_known else tr.v[:, :2]
    return store_trace(conn, tid, tr.t_ms, tr.xyz, vel, yaw_rows, start_dest=sl)


def sql_rows(conn: psycopg.Connection, rids: list[int], params: tuple[float, ...]) -> list[Any]:
    with conn.cursor(row_factory=dict_row) as cur:
        cur.execute(
            "SELECT * FROM iia_api.compute_run_metrics(%s, %s, %s, %s) ORDER BY run_id",
            (rids, *params),
        )
        return cur.fetchall()


def assert_same(got: dict[str, Any], want: dict[str, Any]) -> None:
    """Column by column to 1e-9 (relative or absolute), None for NULL."""
    resultant = (want["nrd_r"] or 0.0) * want["nrd_n"]
    for key in METRIC_KEYS:
        a, b = got[key], want[key]
        if b is None:
            assert a is None, (key, a)
            continue
        assert a is not None, key
        if key in ("nrd_mean", "nrd_skew", "nrd_kurtosis") and resultant < 1e-6:
            continue
        if key == "nrd_mean":
            diff = abs(a - b) % 360.0
            assert min(diff, 360.0 - diff) <= 1e-9 * 180, (key, a, b)
        else:
            assert a == pytest.approx(float(b), rel=1e-9, abs=1e-9), (key, a, b)


def _pick(draw: st.DrawFn, values: list[float], n: int) -> np.ndarray:
    return np.array(draw(st.lists(st.sampled_from(values), min_size=n, max_size=n)), dtype=float)


@st.composite
def traces(draw: st.DrawFn) -> dict[str, Any]:
    """A random walk: steps that repeat positions, stops (zero speed), exactly repeated
    headings and headings drifting by fractions of the HRL jitter."""
    n = draw(st.integers(1, 60))
    hrl_jitter = draw(st.sampled_from([0.0, 0.005, 2.0, 10.0]))
    unit_m = draw(st.sampled_from([UT2004, 1.0]))
    v_min_mps = draw(st.sampled_from([0.0, UT2004, 0.5, 3.0]))
    j = math.radians(hrl_jitter) if hrl_jitter else math.radians(1.0)
    # x sqrt 2: no short sum of these turns comes within rounding of 1 or 2 jitters, where
    # the last bit of atan2 (numpy's and the server's differ) would decide a heading run
    turns = _pick(draw, [0.0, 0.3, -0.3, 0.9, -0.9, 1.5, 2.5, -2.5, 40.0, 120.0], n)
    heading = np.cumsum(turns * math.sqrt(2) * j)
    speed = _pick(draw, [0.0, 0.01, 0.7, 2.0, 60.0], n) / unit_m
    step_len = _pick(draw, [0.0, 0.0, 0.4, 1.0, 7.5], n)
    dz = _pick(draw, [0.0, 0.0, 0.5], n)
    # positions follow the heading, with a little lateral wobble so ChD varies
    ph = heading + _pick(draw, [0.0, 0.05, -0.2], n)
    steps = np.column_stack([step_len * np.cos(ph), step_len * np.sin(ph), dz])
    steps[0] = 0
    xyz = np.cumsum(steps, axis=0) + np.array([draw(st.floats(-1e4, 1e4)), 50.0, 0.0])
    vz_known = draw(st.booleans())
    v = np.column_stack(
        [speed * np.cos(heading), speed * np.sin(heading), dz if vz_known else np.zeros(n)]
    )
    t = 1000 + np.cumsum(_pick(draw, [1, 250, 1000, 1700], n)).astype(np.int64)
    yaw_mode = draw(st.sampled_from(["none", "all", "some"]))
    yaw_rows: list[float | None] | None = None
    if yaw_mode != "none":
        # rounded: a yaw of 1e-200 makes the SQL raise an underflow error (yaw * 45 / 8192,
        # or the square of a sum of sines)
        yaw_vals = draw(
            st.lists(st.floats(-70000, 70000).map(lambda y: round(y, 3)), min_size=n, max_size=n)
        )
        keep = draw(st.lists(st.booleans(), min_size=n, max_size=n))
        yaw_rows = [
            y if (yaw_mode == "all" or k) else None for y, k in zip(yaw_vals, keep, strict=True)
        ]
    sl = None
    if draw(st.booleans()):
        sl = (xyz[0] + np.array([3.0, -1.0, 0.0]), xyz[-1] + np.array([-2.0, 4.0, 1.0]))
    return {
        "trace": Trace(t, xyz, v, None),
        "vz_known": vz_known,
        "yaw_rows": yaw_rows,
        "sl": sl,
        "unit_m": unit_m,
        "params": (v_min_mps, draw(st.sampled_from([0.0, 0.5, 20.0])), hrl_jitter),
    }


def with_yaw(tr: Trace, yaw_rows: list[float | None] | None) -> Trace:
    if yaw_rows is None:
        return tr
    yaw = np.array([np.nan if y is None else y for y in yaw_rows], dtype=float)
    return Trace(tr.t_ms, tr.xyz, tr.v, yaw)


@settings(
    max_examples=80, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(case=traces())
def test_numpy_equals_sql(conn: psycopg.Connection, case: dict[str, Any]) -> None:
    conn.rollback()  # each example in a transaction of its own
    tr0 = case["trace"]
    note(repr({**case, "trace": (tr0.t_ms.tolist(), tr0.xyz.tolist(), tr0.v.tolist())}))
    tid = new_terrain(conn, case["unit_m"])
    rid = store(conn, tid, case["trace"], case["vz_known"], case["yaw_rows"], case["sl"])
    (want,) = sql_rows(conn, [rid], case["params"])
    v_mps, ccd_j, hrl_j = case["params"]
    kw = {"v_min": v_mps / case["unit_m"], "ccd_jitter_deg": ccd_j, "hrl_jitter_deg": hrl_j}
    got = trace_metrics(with_yaw(case["trace"], case["yaw_rows"]), sl_from=case["sl"], **kw)
    assert_same(got, want)
    # the loaded trace measures the same (load_traces keeps a partial yaw, NaN where absent)
    loaded = load_traces(conn, [rid])[rid]
    assert_same(trace_metrics(loaded, sl_from=case["sl"], **kw), want)


def test_batch_equals_one_by_one_and_the_stored_metrics(conn: psycopg.Connection) -> None:
    """Many traces of two terrains in one call (v_min per trace) equal the traces one by one
    and the stored metrics (`iia.run_metric_store`, each terrain's converted default v_min)."""
    rng = np.random.default_rng(11)
    units = (UT2004, 1.0)
    tids = [new_terrain(conn, u) for u in units]
    rids, trs, vmins = [], [], []
    for k in range(40):
        n = int(rng.integers(1, 400))
        h = np.cumsum(rng.normal(0, 0.2, n))
        h[rng.random(n) < 0.3] = 0.0
        sp = rng.choice([0.0, 0.01, 1.4], n) / units[k % 2]
        v = np.column_stack([sp * np.cos(h), sp * np.sin(h), np.zeros(n)])
        steps = v.copy()
        steps[rng.random(n) < 0.2] = 0.0
        tr = Trace(np.arange(n, dtype=np.int64) * 1000, np.cumsum(steps, axis=0), v, None)
        rids.append(store(conn, tids[k % 2], tr, True, None, None))
        trs.append(tr)
        vmins.append(UT2004 / units[k % 2])
    conn.execute("SET CONSTRAINTS ALL IMMEDIATE")
    cols = batch_metrics(trs, v_min=vmins)
    with conn.cursor(row_factory=dict_row) as cur:
        cur.execute(
            "SELECT * FROM iia.run_metric_store WHERE run_id = ANY(%s) ORDER BY run_id", (rids,)
        )
        stored = cur.fetchall()
    assert [r["run_id"] for r in stored] == rids
    for i, (tr, vm) in enumerate(zip(trs, vmins, strict=True)):
        one = trace_metrics(tr, v_min=vm)
        assert row_of(cols, i) == one
        assert_same(one, stored[i])
    conn.rollback()


def test_no_moving_sample_and_one_sample() -> None:
    two = Trace(np.array([0, 1000], dtype=np.int64), np.zeros((2, 3)), np.zeros((2, 3)))
    m = trace_metrics(two, v_min=1.0)
    assert m["n_moving"] == 0 and m["ccd"] == 0 and m["heading_runs"] == 0
    assert m["hrl"] is None and m["nrd_r"] is None and m["mcdd"] is None and m["cd"] is None
    assert m["idle_ms"] == 1000 and m["path_length"] == 0
    one = trace_metrics(
        Trace(np.array([5], dtype=np.int64), np.ones((1, 3)), np.ones((1, 3))), v_min=1.0
    )
    assert one["n_moving"] == 1 and one["elapsed_ms"] == 0 and one["heading_runs"] == 0
    empty = Trace(np.zeros(0, dtype=np.int64), np.zeros((0, 3)), np.zeros((0, 3)))
    with pytest.raises(ValueError, match="without samples"):
        batch_metrics([empty], v_min=1.0)
