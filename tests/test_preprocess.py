"""Measurement preprocessing (service/measure/preprocess.py) on traces built here: smoothing
recovers a clean polyline's metrics from temporally correlated noise, inserted stops are
found and removed, resampling keeps the path length, the RTS smoother equals a plain matrix
implementation, and the bounds hold.

Tolerances (docs/measurement.md states the same): a 1.4 m/s walk sampled at 1 s along a
polyline with corners and an arc (about 440 m), AR(1) noise of 3 m with coefficient 0.9 per
second on x and y, measured through the gps profile (without its stop step): CD within 5 %,
CCD within 30 % (the raw noisy CCD is more than 20 times the clean one), NRD R within 0.03,
HRL within 30 % of the clean polyline measured the same way (12 seeds measured: CD within
2.2 %, CCD +4 to +19 %, NRD R within 0.017, HRL -26 to 0 %).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from service.measure.kalman import rts_smooth, rts_smooth_batch
from service.measure.metrics import trace_metrics
from service.measure.preprocess import (
    MAX_SAMPLES,
    apply_profile,
    apply_profile_batch,
    find_stops,
    remove_stops,
    resample,
    velocities,
)
from service.measure.profiles import BUILTIN
from service.measure.spec import MeasurementSpec, ResampleSpec, StopsSpec
from service.measure.trace import Trace

V_MIN = 0.01905  # m/s on a metre terrain
GPS = BUILTIN["gps"]
GPS_NO_STOPS = MeasurementSpec.model_validate({**GPS.model_dump(), "stops": None})


def walk(points: list[tuple[float, float]], speed: float = 1.4, dt_s: float = 1.0) -> Trace:
    """A walk along the polyline through `points` at `speed`, one sample every `dt_s`."""
    p = np.array(points, dtype=float)
    d = np.r_[0.0, np.cumsum(np.hypot(*np.diff(p, axis=0).T))]
    s = np.arange(0.0, d[-1], speed * dt_s)
    xyz = np.column_stack([np.interp(s, d, p[:, 0]), np.interp(s, d, p[:, 1]), np.zeros(len(s))])
    t = np.rint(np.arange(len(s)) * dt_s * 1000).astype(np.int64)
    return Trace(t, xyz, velocities(t, xyz))


def polyline() -> Trace:
    arc = [
        (200 + 60 * math.cos(a), 100 + 60 * math.sin(a)) for a in np.linspace(math.pi / 2, 0, 40)
    ]
    return walk([(0, 0), (120, 0), (120, 80), (200, 160), *arc[1:]])


def noisy(tr: Trace, sigma: float, phi: float, seed: int) -> Trace:
    rng = np.random.default_rng(seed)
    e = np.zeros((len(tr), 2))
    e[0] = rng.normal(0, sigma, 2)
    w = rng.normal(0, sigma * math.sqrt(1 - phi * phi), (len(tr), 2))
    for i in range(1, len(tr)):
        e[i] = phi * e[i - 1] + w[i]
    xyz = tr.xyz.copy()
    xyz[:, :2] += e
    return Trace(tr.t_ms, xyz, velocities(tr.t_ms, xyz))


def measured(spec: MeasurementSpec, tr: Trace) -> dict[str, float]:
    m = spec.metrics
    return trace_metrics(
        apply_profile(spec, tr, 1.0),
        v_min=m.v_min_mps,
        ccd_jitter_deg=m.ccd_jitter_deg,
        hrl_jitter_deg=m.hrl_jitter_deg,
    )


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_smoothing_recovers_the_clean_polyline(seed: int) -> None:
    clean = polyline()
    dirty = noisy(clean, 3.0, 0.9, seed)
    want, got = measured(GPS_NO_STOPS, clean), measured(GPS_NO_STOPS, dirty)
    assert got["cd"] == pytest.approx(want["cd"], rel=0.05)
    assert got["ccd"] == pytest.approx(want["ccd"], rel=0.30)
    assert got["nrd_r"] == pytest.approx(want["nrd_r"], abs=0.03)
    assert got["hrl"] == pytest.approx(want["hrl"], rel=0.30)
    raw_ccd = trace_metrics(dirty, v_min=V_MIN)["ccd"]
    assert raw_ccd > 20 * trace_metrics(clean, v_min=V_MIN)["ccd"]


def with_stops(tr: Trace, at: list[int], seconds: int, seed: int) -> tuple[Trace, list[int]]:
    """`tr` with a stop of `seconds` (1 s samples jittering within 1.5 m of the spot) inserted
    before each sample index in `at`; the stops' first indices in the new trace."""
    rng = np.random.default_rng(seed)
    t, xyz, starts = [], [], []
    shift, n = 0, 0
    for i in range(len(tr)):
        if i in at:
            starts.append(n)
            for k in range(seconds):
                t.append(tr.t_ms[i] + shift + 1000 * k)
                xyz.append(tr.xyz[i] + np.r_[rng.uniform(-1.0, 1.0, 2), 0.0])
                n += 1
            shift += 1000 * seconds
        t.append(tr.t_ms[i] + shift)
        xyz.append(tr.xyz[i])
        n += 1
    ta, pa = np.array(t, dtype=np.int64), np.array(xyz)
    return Trace(ta, pa, velocities(ta, pa)), starts


@pytest.mark.parametrize("seed", [0, 3, 7])
def test_inserted_stops_are_found_and_removed(seed: int) -> None:
    clean = polyline()
    tr, starts = with_stops(clean, [60, 200], 40, seed=seed)
    spec = StopsSpec(dist_threshold_m=8.0, time_threshold_s=15.0)
    stops = find_stops(tr, spec, 1.0)
    assert len(stops) == 2
    for (s, e), first in zip(stops, starts, strict=True):
        # the extent is the stop's within the 8 m window (6 samples at 1.4 m/s) either side
        assert first - 6 <= s <= first + 6 and first + 38 <= e <= first + 39 + 8
    out = remove_stops(tr, stops, keep_time=False)
    assert len(out) == len(tr) - sum(e - s for s, e in stops)
    stopped = sum(int(tr.t_ms[e] - tr.t_ms[s]) for s, e in stops)
    assert out.t_ms[-1] - out.t_ms[0] == tr.t_ms[-1] - tr.t_ms[0] - stopped
    assert np.all(np.diff(out.t_ms) > 0)
    kept = remove_stops(tr, stops, keep_time=True)
    assert kept.t_ms[-1] == tr.t_ms[-1] and len(kept) == len(out)
    # no stop in the clean walk; a trace standing still is one stop: one sample left
    assert find_stops(clean, spec, 1.0) == []
    still = Trace(np.arange(30, dtype=np.int64) * 1000, np.zeros((30, 3)), np.zeros((30, 3)), None)
    assert len(apply_profile(MeasurementSpec(stops=spec), still, 1.0)) == 1


def test_stop_thresholds_are_metres_on_any_terrain() -> None:
    """The same walk in UT2004 units (1 uu = 0.01905 m) has the same stops."""
    tr, _ = with_stops(polyline(), [100], 30, seed=4)
    k = 1 / 0.01905
    ut = Trace(tr.t_ms, tr.xyz * k, tr.v * k)
    spec = StopsSpec()
    assert find_stops(ut, spec, 0.01905) == find_stops(tr, spec, 1.0)


def test_resampling_keeps_the_path_length() -> None:
    """A circle of 50 m radius walked at 1 s: by distance every 1 m within 0.1 %, every 5 m
    within 0.5 %; by time every 2 s within 0.5 %; endpoints kept; velocities from positions."""
    ang = np.linspace(0, 2 * math.pi, 200)
    tr = walk([(50 * math.cos(a), 50 * math.sin(a)) for a in ang])
    length = trace_metrics(tr, v_min=V_MIN)["path_length"]
    for spec, rel in (
        (ResampleSpec(by="distance", step=1.0), 0.001),
        (ResampleSpec(by="distance", step=5.0), 0.005),
        (ResampleSpec(by="time", step=2.0), 0.005),
    ):
        out = resample(tr, spec, 1.0)
        assert trace_metrics(out, v_min=V_MIN)["path_length"] == pytest.approx(length, rel=rel)
        assert np.array_equal(out.xyz[0], tr.xyz[0]) and np.allclose(out.xyz[-1], tr.xyz[-1])
        assert np.all(np.diff(out.t_ms) > 0) and out.yaw is None
        assert np.allclose(out.v, velocities(out.t_ms, out.xyz))
    steps = np.hypot(*np.diff(resample(tr, ResampleSpec(by="distance", step=5.0), 1.0).xyz[:, :2], axis=0).T)  # fmt: skip
    assert np.all(steps[:-1] == pytest.approx(5.0, rel=0.01))  # chords of a 5 m arc
    with pytest.raises(ValueError, match="choose a larger step"):
        resample(tr, ResampleSpec(by="distance", step=1e-4), 1.0)
    assert MAX_SAMPLES >= 1_000_000


def test_rts_equals_a_matrix_implementation() -> None:
    """The scalar RTS smoother against the textbook matrix form, on uneven time steps."""
    rng = np.random.default_rng(1)
    n = 60
    t = np.r_[0, np.cumsum(rng.integers(500, 1500, n - 1))].astype(np.int64)
    xyz = rng.normal(size=(n, 3)) * 5 + np.arange(n)[:, None]
    r_std, q_std = 4.0, 0.5
    got = rts_smooth(t, xyz, r_std, q_std)
    r, q = r_std**2, q_std**2
    h = np.array([[1.0, 0.0]])
    for ax in range(3):
        x = np.array([xyz[0, ax], 0.0])
        p = np.diag([r, (100 * max(r_std, q_std)) ** 2])
        xs, ps, xp, pp, fs = [x], [p], [x], [p], [np.eye(2)]
        for i in range(1, n):
            dt = (t[i] - t[i - 1]) / 1000
            f = np.array([[1, dt], [0, 1]])
            qm = q * np.array([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]])
            x_, p_ = f @ x, f @ p @ f.T + qm
            k = p_ @ h.T / (h @ p_ @ h.T + r)
            x = x_ + (k * (xyz[i, ax] - x_[0])).ravel()
            p = (np.eye(2) - k @ h) @ p_
            for lst, item in ((xs, x), (ps, p), (xp, x_), (pp, p_), (fs, f)):
                lst.append(item)
        sm = xs[-1]
        ref = [sm[0]]
        for i in range(n - 2, -1, -1):
            g = ps[i] @ fs[i + 1].T @ np.linalg.inv(pp[i + 1])
            sm = xs[i] + g @ (sm - xp[i + 1])
            ref.append(sm[0])
        assert np.allclose(got[:, ax], ref[::-1], rtol=0, atol=1e-9)


def test_identity_and_savgol() -> None:
    tr = noisy(polyline(), 3.0, 0.9, 5)
    assert apply_profile(BUILTIN["raw"], tr, 1.0) is tr
    sg = MeasurementSpec.model_validate({"smooth": {"method": "savgol", "window_s": 9}})
    out = apply_profile(sg, tr, 1.0)
    assert len(out) == len(tr) and np.array_equal(out.t_ms, tr.t_ms)
    assert trace_metrics(out, v_min=V_MIN)["ccd"] < 0.5 * trace_metrics(tr, v_min=V_MIN)["ccd"]


def test_batch_smoothing_equals_one_by_one() -> None:
    """The vectorised smoother (traces of different lengths, steps and noise padded
    together) equals the scalar one trace by trace; apply_profile_batch equals
    apply_profile."""
    rng = np.random.default_rng(2)
    ts, ps = [], []
    for k in range(12):
        n = int(rng.integers(3, 80))
        ts.append(np.r_[0, np.cumsum(rng.integers(200, 1500, n - 1))].astype(np.int64))
        ps.append(rng.normal(size=(n, 3)) * 4 + np.arange(n)[:, None] * (k + 1))
    r, q = rng.uniform(1, 5, 12), rng.uniform(0.05, 1, 12)
    for got, t, p, rk, qk in zip(rts_smooth_batch(ts, ps, r, q), ts, ps, r, q, strict=True):
        assert np.allclose(got, rts_smooth(t, p, float(rk), float(qk)), rtol=0, atol=1e-9)
    traces = [noisy(polyline(), 3.0, 0.9, s) for s in range(10)]
    units = [1.0] * 10
    for a, b in zip(apply_profile_batch(GPS, traces, units), traces, strict=True):
        one = apply_profile(GPS, b, 1.0)
        assert np.array_equal(a.t_ms, one.t_ms) and np.allclose(a.xyz, one.xyz, atol=1e-9)
