"""Measurement preprocessing: Trace in, Trace out (numpy and scipy only).

`apply_profile(spec, trace, unit_m)` runs a profile's steps in their fixed order — remove
stops, smooth positions, resample — with thresholds given in metres and seconds and
converted by the terrain's `unit_m`. Any step that moves or drops samples recomputes the
velocities from positions (central differences, as the GPX loader derives them) and drops
the yaw, so the headings are the velocity's. docs/measurement.md explains each step.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from scipy.signal import savgol_filter

from service.measure.kalman import rts_smooth, rts_smooth_batch
from service.measure.spec import MeasurementSpec, ResampleSpec, SmoothSpec, StopsSpec
from service.measure.trace import Trace

#: The most samples a step may produce from one trace (a too small resampling step).
MAX_SAMPLES = 2_000_000


#: Traces smoothed together by the batch RTS smoother (fewer: one by one).
BATCH_MIN, BATCH_MAX = 8, 256


def apply_profile(spec: MeasurementSpec, trace: Trace, unit_m: float) -> Trace:
    """The trace as profile `spec` measures it (`unit_m`: metres per terrain unit)."""
    return apply_profile_batch(spec, [trace], [unit_m])[0]


def apply_profile_batch(
    spec: MeasurementSpec, traces: Sequence[Trace], unit_m: Sequence[float]
) -> list[Trace]:
    """`apply_profile` of many traces (each with its terrain's unit); the RTS smoothing runs
    vectorised across them, the other steps trace by trace."""
    out = list(traces)
    if spec.identity:
        return out
    if spec.stops is not None:
        st = spec.stops
        out = [
            remove_stops(tr, find_stops(tr, st, u), st.keep_time) if len(tr) else tr
            for tr, u in zip(out, unit_m, strict=True)
        ]
    if spec.smooth is not None:
        out = smooth_batch(out, spec.smooth, unit_m)
    if spec.resample is not None:
        out = [resample(tr, spec.resample, u) for tr, u in zip(out, unit_m, strict=True)]
    return out


def velocities(t_ms: np.ndarray, xyz: np.ndarray) -> np.ndarray:
    """Velocities (units/s) by central differences, one-sided at the ends (the GPX loader's)."""
    n = len(t_ms)
    v = np.zeros((n, 3))
    if n < 2:
        return v
    lo = np.concatenate([[0], np.arange(n - 2), [n - 2]])
    hi = np.concatenate([[1], np.arange(2, n), [n - 1]])
    dt = (t_ms[hi] - t_ms[lo]).astype(float) / 1000.0
    v[:] = (xyz[hi] - xyz[lo]) / dt[:, None]
    return v


def _moved(t_ms: np.ndarray, xyz: np.ndarray) -> Trace:
    t = np.ascontiguousarray(t_ms, dtype=np.int64)
    p = np.ascontiguousarray(xyz, dtype=float)
    return Trace(t, p, velocities(t, p), None)


# --- stops --------------------------------------------------------------------------------


def find_stops(trace: Trace, spec: StopsSpec, unit_m: float) -> list[tuple[int, int]]:
    """Staypoints by trackintel's sliding method: from an anchor sample, the first later
    sample at least `dist_threshold_m` away (horizontally) closes a window; the samples
    before it are a staypoint when that sample comes `time_threshold_s` or more after the
    anchor; either way it becomes the next anchor. The samples after the last anchor count
    when they span the time threshold (trackintel's `include_last`). One addition: adjacent
    staypoints (one starting where the other ended) whose centroids lie within the distance
    threshold are one stop, which a window anchored a few metres before it splits in two.
    Index ranges, inclusive."""
    n = len(trace)
    d = spec.dist_threshold_m / unit_m
    tmin = spec.time_threshold_s * 1000.0
    xy, t = trace.xyz[:, :2], trace.t_ms
    if n < 2 or not _may_stop(xy, t, d, tmin):
        return []
    stops: list[tuple[int, int]] = []
    start = 0
    while start < n - 1:
        far = _first_far(xy, start, d)
        if far >= n:
            if t[n - 1] - t[start] >= tmin:
                stops.append((start, n - 1))
            break
        if t[far] - t[start] >= tmin and far - 1 > start:
            stops.append((start, far - 1))
        start = far
    return _merge_adjacent(stops, xy, d)


def _merge_adjacent(
    stops: list[tuple[int, int]], xy: np.ndarray, d: float
) -> list[tuple[int, int]]:
    out: list[tuple[int, int]] = []
    for s, e in stops:
        if out and out[-1][1] + 1 == s:
            ps, pe = out[-1]
            gap = xy[ps : pe + 1].mean(axis=0) - xy[s : e + 1].mean(axis=0)
            if float(np.hypot(gap[0], gap[1])) < d:
                out[-1] = (ps, e)
                continue
        out.append((s, e))
    return out


def _may_stop(xy: np.ndarray, t: np.ndarray, d: float, tmin: float) -> bool:
    """A quick necessary condition: a staypoint anchored at i keeps every sample before the
    closing one (which comes tmin or more after i) within d of i, so also the last sample
    before t_i + tmin; and i is at least tmin before the last sample. A walk with no such
    i has no stop (most generated runs)."""
    i = np.flatnonzero(t + tmin <= t[-1])
    k = np.searchsorted(t, t[i] + tmin, side="left") - 1
    dd = xy[k] - xy[i]
    return bool(np.any(dd[:, 0] * dd[:, 0] + dd[:, 1] * dd[:, 1] < d * d))


def _first_far(xy: np.ndarray, i: int, d: float) -> int:
    """The first index after `i` at least `d` from sample i (len(xy) if none), searched in
    growing blocks."""
    n, k, block = len(xy), i + 1, 16
    while k < n:
        e = min(k + block, n)
        diff = xy[k:e] - xy[i]
        far = np.flatnonzero(diff[:, 0] * diff[:, 0] + diff[:, 1] * diff[:, 1] >= d * d)
        if len(far):
            return k + int(far[0])
        k, block = e, block * 4
    return n


def remove_stops(trace: Trace, stops: list[tuple[int, int]], keep_time: bool) -> Trace:
    """Each staypoint's samples replaced by one at their centroid, at the stop's first time;
    unless `keep_time`, the later samples are shifted back by the stop's duration."""
    if not stops:
        return trace
    keep = np.ones(len(trace), dtype=bool)
    xyz = trace.xyz.copy()
    t = trace.t_ms.astype(np.int64).copy()
    shift = np.zeros(len(trace), dtype=np.int64)
    for s, e in stops:
        xyz[s] = trace.xyz[s : e + 1].mean(axis=0)
        keep[s + 1 : e + 1] = False
        shift[e + 1 :] += int(t[e] - t[s])
    if not keep_time:
        t = t - shift
    return _moved(t[keep], xyz[keep])


# --- smoothing ------------------------------------------------------------------------------


def smooth_batch(traces: list[Trace], spec: SmoothSpec, unit_m: Sequence[float]) -> list[Trace]:
    """Positions smoothed by the profile's method (velocities from the smoothed positions);
    traces of fewer than 3 samples stay as they are."""
    out = list(traces)
    todo = [k for k, tr in enumerate(traces) if len(tr) >= 3]
    if spec.method == "savgol":
        for k in todo:
            tr = traces[k]
            out[k] = _moved(tr.t_ms, savgol_smooth(tr.t_ms, tr.xyz, spec.window_s, spec.polyorder))
        return out
    r = np.array([spec.position_noise_m / u for u in unit_m])
    q = np.array([spec.accel_noise_mps2 / u for u in unit_m])
    if len(todo) < BATCH_MIN:
        for k in todo:
            tr = traces[k]
            out[k] = _moved(tr.t_ms, rts_smooth(tr.t_ms, tr.xyz, float(r[k]), float(q[k])))
        return out
    todo.sort(key=lambda k: len(traces[k]))  # similar lengths together: little padding
    for i in range(0, len(todo), BATCH_MAX):
        part = todo[i : i + BATCH_MAX]
        xyz = rts_smooth_batch(
            [traces[k].t_ms for k in part], [traces[k].xyz for k in part], r[part], q[part]
        )
        for k, p in zip(part, xyz, strict=True):
            out[k] = _moved(traces[k].t_ms, p)
    return out


def savgol_smooth(t_ms: np.ndarray, xyz: np.ndarray, window_s: float, polyorder: int) -> np.ndarray:
    """Savitzky-Golay smoothed positions over about `window_s` (in samples at the median
    interval; the filter assumes about even sampling, as 1 s GPS is)."""
    n = len(t_ms)
    dt = float(np.median(np.diff(t_ms))) / 1000.0
    w = int(round(window_s / dt)) if dt > 0 else n
    w = min(w if w % 2 else w + 1, n if n % 2 else n - 1)
    if w <= polyorder:
        return xyz.copy()
    out: np.ndarray = savgol_filter(xyz, w, polyorder, axis=0, mode="interp")
    return out


# --- resampling -------------------------------------------------------------------------------


def resample(trace: Trace, spec: ResampleSpec, unit_m: float) -> Trace:
    """Linear interpolation to a fixed time step or a fixed horizontal distance step; the
    first and last samples are kept, so the trace starts and ends where it did."""
    t = trace.t_ms.astype(float)
    if len(trace) < 2:
        return trace
    if spec.by == "time":
        axis, step = t, spec.step * 1000.0
    else:
        seg = np.hypot(*np.diff(trace.xyz[:, :2], axis=0).T)
        axis, step = np.r_[0.0, np.cumsum(seg)], spec.step / unit_m
    total = axis[-1] - axis[0]
    count = int(math.floor(total / step)) + 2 if total > 0 else 1
    if count > MAX_SAMPLES:
        raise ValueError(
            f"resampling at {spec.step:g} {'s' if spec.by == 'time' else 'm'} would make "
            f"{count:,} samples (at most {MAX_SAMPLES:,}): choose a larger step"
        )
    targets = axis[0] + np.arange(count - 1) * step
    targets = np.r_[targets[targets < axis[-1]], axis[-1]]
    # a strictly increasing axis for np.interp: where the axis stands still (no distance
    # covered), the first sample of the stretch represents it
    keep = np.r_[True, np.diff(axis) > 0]
    ax = axis[keep]
    nt = np.interp(targets, ax, t[keep])
    xyz = np.column_stack([np.interp(targets, ax, trace.xyz[keep, k]) for k in range(3)])
    t_ms = np.rint(nt).astype(np.int64)
    inc = np.r_[True, np.diff(t_ms) > 0]  # two targets in the same millisecond: keep one
    return _moved(t_ms[inc], xyz[inc])
