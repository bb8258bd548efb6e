"""Measurement preprocessing: Trace in, Trace out (numpy and scipy only).

`apply_profile(spec, trace, unit_m)` runs a profile's steps in their fixed order — remove
stops, smooth positions, resample — with thresholds given in metres and seconds and
converted by the terrain's `unit_m`. Any step that moves or drops samples recomputes the
velocities from positions (central differences, as the GPX loader derives them) and drops
the yaw, so the headings are the velocity's. docs/measurement.md explains each step.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.signal import savgol_filter

from service.measure.spec import MeasurementSpec, ResampleSpec, SmoothSpec, StopsSpec
from service.measure.trace import Trace

#: The most samples a step may produce from one trace (a too small resampling step).
MAX_SAMPLES = 2_000_000


def apply_profile(spec: MeasurementSpec, trace: Trace, unit_m: float) -> Trace:
    """The trace as profile `spec` measures it (`unit_m`: metres per terrain unit)."""
    if spec.identity or len(trace) == 0:
        return trace
    out = trace
    if spec.stops is not None:
        out = remove_stops(out, find_stops(out, spec.stops, unit_m), spec.stops.keep_time)
    if spec.smooth is not None:
        out = smooth(out, spec.smooth, unit_m)
    if spec.resample is not None:
        out = resample(out, spec.resample, unit_m)
    return out


def velocities(t_ms: np.ndarray, xyz: np.ndarray) -> np.ndarray:
    """Velocities (units/s) by central differences, one-sided at the ends (the GPX loader's)."""
    n = len(t_ms)
    v = np.zeros((n, 3))
    if n < 2:
        return v
    lo = np.r_[0, np.arange(n - 2), n - 2]
    hi = np.r_[1, np.arange(2, n), n - 1]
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


def smooth(trace: Trace, spec: SmoothSpec, unit_m: float) -> Trace:
    """Positions smoothed by the profile's method (velocities from the smoothed positions)."""
    if len(trace) < 3:
        return trace
    if spec.method == "rts":
        xyz = rts_smooth(
            trace.t_ms, trace.xyz, spec.position_noise_m / unit_m, spec.accel_noise_mps2 / unit_m
        )
    else:
        xyz = savgol_smooth(trace.t_ms, trace.xyz, spec.window_s, spec.polyorder)
    return _moved(trace.t_ms, xyz)


def rts_smooth(t_ms: np.ndarray, xyz: np.ndarray, r_std: float, q_std: float) -> np.ndarray:
    """Rauch-Tung-Striebel smoothed positions of a constant-velocity Kalman filter, each axis
    on its own (position measured with std `r_std`; white acceleration noise `q_std`, so the
    process noise of a step dt is q² [[dt³/3, dt²/2], [dt²/2, dt]]). The covariances are the
    same for every axis (same model, same noise), so they are computed once per step."""
    n = len(t_ms)
    dts = (np.diff(t_ms).astype(float) / 1000.0).tolist()
    r, q = r_std * r_std, q_std * q_std
    z = [xyz[:, k].tolist() for k in range(3)]
    # filtered state per axis (p, v), covariance (a, b, c) = [[a, b], [b, c]]; predictions
    fp = [[0.0] * n for _ in range(3)]
    fv = [[0.0] * n for _ in range(3)]
    fa, fb, fc = [0.0] * n, [0.0] * n, [0.0] * n
    pa, pb, pc = [0.0] * n, [0.0] * n, [0.0] * n
    a, b, c = r, 0.0, (100.0 * max(r_std, q_std)) ** 2  # diffuse velocity prior
    p = [z[k][0] for k in range(3)]
    v = [0.0, 0.0, 0.0]
    fa[0], fb[0], fc[0] = a, b, c
    for k in range(3):
        fp[k][0], fv[k][0] = p[k], v[k]
    for i in range(1, n):
        dt = dts[i - 1]
        a2 = a + 2 * dt * b + dt * dt * c + q * dt**3 / 3
        b2 = b + dt * c + q * dt * dt / 2
        c2 = c + q * dt
        pa[i], pb[i], pc[i] = a2, b2, c2
        s = a2 + r
        k0, k1 = a2 / s, b2 / s
        for k in range(3):
            pp = fp[k][i - 1] + dt * fv[k][i - 1]
            innov = z[k][i] - pp
            fp[k][i] = pp + k0 * innov
            fv[k][i] = fv[k][i - 1] + k1 * innov
        a, b, c = a2 - k0 * a2, b2 - k0 * b2, c2 - k1 * b2
        fa[i], fb[i], fc[i] = a, b, c
    out = np.empty((n, 3))
    for k in range(3):
        sp, sv = fp[k][n - 1], fv[k][n - 1]
        out[n - 1, k] = sp
        col_p, col_v = fp[k], fv[k]
        for i in range(n - 2, -1, -1):
            dt = dts[i]
            # gain G = P_i F^T (P^-_{i+1})^-1
            ab, bc = fa[i] + dt * fb[i], fb[i] + dt * fc[i]
            A, B, C = pa[i + 1], pb[i + 1], pc[i + 1]
            det = A * C - B * B
            g00, g01 = (ab * C - fb[i] * B) / det, (fb[i] * A - ab * B) / det
            g10, g11 = (bc * C - fc[i] * B) / det, (fc[i] * A - bc * B) / det
            dp = sp - (col_p[i] + dt * col_v[i])
            dv = sv - col_v[i]
            sp = col_p[i] + g00 * dp + g01 * dv
            sv = col_v[i] + g10 * dp + g11 * dv
            out[i, k] = sp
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
