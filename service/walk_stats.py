"""Statistics of walks that `iia fit locomotion` matches (docs/locomotion.md#fitting).

Every statistic has one fixed definition, applied alike to the human traces and to the
synthetic walks the fit simulates, so the fit can correct each one's bias by simulation.
Traces are in metres (`in_metres`). A trace is *sensor-recorded* when it has no yaw and its
median sampling interval is at least 500 ms (a GPS log); its positions are then put on the
sampling grid (missing fixes interpolated) and smoothed with a Gaussian of SD 3 s before
speeds and headings are taken from them; otherwise the reported velocities are used.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.ndimage import gaussian_filter1d

from service.measure.trace import Trace
from service.sensor_stats import lag_variances, noise_fit, noise_of

#: A trace with a median interval of at least this and no yaw is sensor-recorded.
SENSOR_MIN_INTERVAL_MS = 500
#: Smoothing of sensor-recorded positions (Gaussian SD, s).
SMOOTH_S = 3.0
#: Clean traces: a stop is speed below STOP_SPEED (m/s) for at least STOP_MIN_S.
STOP_SPEED = 0.05
STOP_MIN_S = 1.0
#: Sensor-recorded traces: a stop is a net displacement below STAY_RADIUS_M over STAY_WINDOW_S.
STAY_RADIUS_M = 5.0
STAY_WINDOW_S = 10.0
#: Samples this close (s) to a stop or an end are left out of the speed variation.
STOP_MARGIN_S = 5.0
#: Moving samples turning faster than this (deg/s) are at a corner.
CORNER_DEG_S = 12.0
#: The turn rate statistic: this percentile of the heading rate at corners.
TURN_PERCENTILE = 90.0
#: The speed's autocorrelation is taken on a grid of about this step (s).
ACF_STEP_S = 1.0


def in_metres(tr: Trace, unit_m: float) -> Trace:
    """The trace with positions and velocities in metres."""
    return Trace(tr.t_ms, tr.xyz * unit_m, tr.v * unit_m, tr.yaw)


def sensor_recorded(traces: Sequence[Trace]) -> bool:
    """Whether the traces look like GPS logs: no yaw, median interval >= 500 ms."""
    gaps = np.concatenate([np.diff(t.t_ms) for t in traces if len(t) > 1] or [np.zeros(0)])
    return bool(
        len(gaps)
        and all(t.yaw is None for t in traces)
        and np.median(gaps) >= SENSOR_MIN_INTERVAL_MS
    )


@dataclass
class RunSeries:
    """One run on a uniform time grid (s): horizontal positions, speed, heading, masks."""

    dt: float
    xy: np.ndarray
    speed: np.ndarray
    heading: np.ndarray
    present: np.ndarray  # a sample (fix) was recorded in this slot
    length_m: float = 0.0


def series(tr: Trace, sensed: bool) -> RunSeries | None:
    """The run as a RunSeries (None when it has fewer than 5 samples)."""
    if len(tr) < 5:
        return None
    t = (tr.t_ms - tr.t_ms[0]) / 1000.0
    if sensed:
        dt = float(np.median(np.diff(t)))
        slot = np.round(t / dt).astype(int)
        n = int(slot[-1]) + 1
        present = np.zeros(n, dtype=bool)
        present[slot] = True
        grid = np.arange(n) * dt
        xy = np.column_stack([np.interp(grid, t, tr.xyz[:, k]) for k in (0, 1)])
        xy = gaussian_filter1d(xy, SMOOTH_S / dt, axis=0, mode="nearest")
        vel = np.gradient(xy, dt, axis=0)
    else:
        dt = float(np.median(np.diff(t)))
        present = np.ones(len(t), dtype=bool)
        xy = tr.xyz[:, :2]
        vel = tr.v[:, :2]
        if not np.any(vel):
            vel = np.gradient(xy, t, axis=0)
    speed = np.hypot(vel[:, 0], vel[:, 1])
    heading = np.unwrap(np.arctan2(vel[:, 1], vel[:, 0]))
    length = float(np.hypot(*np.diff(xy, axis=0).T).sum())
    return RunSeries(dt, xy, speed, heading, present, length)


def stops(s: RunSeries, sensed: bool) -> list[tuple[int, int]]:
    """(first, last) sample of every stop that is not at the run's start or end."""
    if sensed:
        w = max(1, round(STAY_WINDOW_S / s.dt / 2))
        disp = np.full(len(s.xy), np.inf)
        disp[w:-w] = np.hypot(*(s.xy[2 * w :] - s.xy[: -2 * w]).T)
        still = disp < STAY_RADIUS_M
        min_len = 1
    else:
        still = s.speed < STOP_SPEED
        min_len = max(1, math.ceil(STOP_MIN_S / s.dt))
    d = np.diff(np.concatenate([[0], still.astype(int), [0]]))
    runs = zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1) - 1, strict=True)
    return [
        (int(a), int(b)) for a, b in runs if b - a + 1 >= min_len and a > 0 and b < len(still) - 1
    ]


def _acf_time_scale(devs: Sequence[np.ndarray], dt: float, max_lag: float = 120.0) -> float:
    """The lag (in dt's unit) at which the pooled autocorrelation of the series (steps dt)
    falls to 1/e (linearly interpolated); NaN if it does not within `max_lag`."""
    if not devs:
        return math.nan
    var = float(np.mean(np.concatenate(devs) ** 2))
    if var == 0:
        return math.nan
    prev = 1.0
    for lag in range(1, max(2, int(max_lag / dt))):
        pairs = [d[:-lag] * d[lag:] for d in devs if len(d) > lag]
        if not pairs:
            break
        r = float(np.mean(np.concatenate(pairs))) / var
        if r < math.exp(-1):
            return dt * (lag - 1 + (prev - math.exp(-1)) / max(prev - r, 1e-12))
        prev = r
    return math.nan


@dataclass
class WalkStats:
    """The matched statistics of a set of runs (NaN where there was nothing to measure)."""

    runs: int
    samples: int
    run_speed: np.ndarray  # median moving speed of each run (m/s; NaN: nothing to measure)
    speed_var: float  # SD of the moving speed about the run's median, away from stops
    speed_tau: float  # 1/e time of its autocorrelation (s)
    km: float  # distance walked
    pause_count: int
    durations: np.ndarray  # of the stops (s)
    turn_rate: float  # TURN_PERCENTILE of |heading rate| at corners (deg/s)
    start_speed: float  # median of the first sample's speed / run speed
    sensed: bool
    extra: dict[str, float] = field(default_factory=dict)


def walk_stats(traces: Sequence[Trace], sensed: bool) -> WalkStats:
    """The statistics of traces in metres (`sensed`: treat them as sensor-recorded)."""
    run_speed, devs, rates, durations, starts = [], [], [], [], []
    km, count, samples, step = 0.0, 0, 0, 1.0
    for tr in traces:
        s = series(tr, sensed)
        if s is None:
            run_speed.append(math.nan)
            continue
        samples += len(tr)
        found = stops(s, sensed)
        moving = np.ones(len(s.speed), dtype=bool)
        near = np.zeros(len(s.speed), dtype=bool)
        margin = round(STOP_MARGIN_S / s.dt)
        near[: margin + 1] = near[-margin - 1 :] = True
        for a, b in found:
            moving[a : b + 1] = False
            near[max(0, a - margin) : b + margin + 1] = True
            durations.append((b - a + 1) * s.dt)
        count += len(found)
        km += s.length_m / 1000.0
        v = s.speed[moving & ~near]
        if len(v) < 5:
            run_speed.append(math.nan)
            continue
        med = float(np.median(v))
        run_speed.append(med)
        starts.append(float(s.speed[0]) / med if med > 0 else math.nan)
        dev = np.where(moving & ~near, s.speed - med, np.nan)
        # contiguous stretches of usable deviations
        ok = ~np.isnan(dev)
        edges = np.diff(np.concatenate([[0], ok.astype(int), [0]]))
        every = max(1, int(round(ACF_STEP_S / s.dt)))  # the autocorrelation on a ~1 s grid
        step = every * s.dt
        for lo, hi in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1), strict=True):
            if hi - lo > 3 * every:
                devs.append(dev[lo:hi:every])
        fast = moving & (s.speed > 0.5 * med)
        rate = np.degrees(np.abs(np.diff(s.heading))) / s.dt
        both = fast[1:] & fast[:-1]
        rates.append(rate[both & (rate > CORNER_DEG_S)])
    allrates = np.concatenate(rates) if rates else np.zeros(0)
    pooled = np.concatenate(devs) if devs else np.zeros(0)
    return WalkStats(
        runs=int(np.sum(~np.isnan(run_speed))),
        samples=samples,
        run_speed=np.asarray(run_speed),
        speed_var=float(np.std(pooled)) if len(pooled) > 10 else math.nan,
        speed_tau=_acf_time_scale(devs, step),
        km=km,
        pause_count=count,
        durations=np.asarray(durations),
        turn_rate=float(np.percentile(allrates, TURN_PERCENTILE))
        if len(allrates) > 10
        else math.nan,
        start_speed=float(np.nanmedian(starts)) if starts else math.nan,
        sensed=sensed,
    )


def simplified(xy: np.ndarray, tolerance: float) -> np.ndarray:
    """The Douglas–Peucker simplification of a path (shapely), as an n × 2 array."""
    from shapely import LineString

    line = LineString(xy).simplify(tolerance, preserve_topology=False)
    return np.asarray(line.coords)[:, :2]


#: The interquartile range of a normal distribution in SDs.
IQR_SD = 1.3489795003921634
#: The wander is measured against the trace simplified with this tolerance (m), away from its
#: vertices (corners) by at least CORNER_CLEAR_M.
WANDER_TOLERANCE_M = 2.0
CORNER_CLEAR_M = 4.0
#: (1 + x)·exp(−x) = 1/e: the 1/e lag of the wander's correlation in correlation lengths.
WANDER_E_FOLD = 2.1462


def wander_stats(traces: Sequence[Trace]) -> tuple[float, float]:
    """(RMS sideways offset from the simplified trace (m), 1/e correlation distance (m)) of
    clean traces: the offsets of samples on the simplified legs, resampled every 0.5 m."""
    offsets: list[np.ndarray] = []
    for tr in traces:
        xy = tr.xyz[:, :2]
        keep = np.ones(len(xy), dtype=bool)
        keep[1:] = np.hypot(*np.diff(xy, axis=0).T) > 1e-6
        xy = xy[keep]
        if len(xy) < 5:
            continue
        legs = simplified(xy, WANDER_TOLERANCE_M)
        for a, b in zip(legs[:-1], legs[1:], strict=True):
            u = b - a
            ell = float(np.hypot(*u))
            if ell < 3 * CORNER_CLEAR_M:
                continue
            u = u / ell
            rel = xy - a
            along = rel @ u
            side = rel[:, 0] * u[1] * -1 + rel[:, 1] * u[0]
            on = (
                (along > CORNER_CLEAR_M)
                & (along < ell - CORNER_CLEAR_M)
                & (np.abs(side) < WANDER_TOLERANCE_M)
            )
            if on.sum() < 10:
                continue
            order = np.argsort(along[on])
            s, e = along[on][order], side[on][order]
            grid = np.arange(s[0], s[-1], 0.5)
            if len(grid) > 8:
                offsets.append(np.interp(grid, s, e))
    if not offsets:
        return math.nan, math.nan
    rms = float(np.sqrt(np.mean(np.concatenate(offsets) ** 2)))
    return rms, _acf_time_scale([o - o.mean() for o in offsets], 0.5, max_lag=200.0)


@dataclass
class Statistics:
    """The matched statistics of a set of runs, by name, and the per-run speeds."""

    values: dict[str, float]
    run_speed: np.ndarray
    walk: WalkStats
    lags: np.ndarray | None = None  # second-difference variances (sensor-recorded runs)
    dt: float = math.nan


def _log_spread(d: np.ndarray, robust: bool) -> float:
    """SD of the logs of durations; `robust`: from their interquartile range (a few short
    stops that are the sensor's noise do not count)."""
    if len(d) < 4:
        return math.nan
    if robust:
        return float(np.subtract(*np.percentile(np.log(d), [75, 25]))) / IQR_SD
    return float(np.std(np.log(d)))


def statistics(traces: Sequence[Trace], sensed: bool) -> Statistics:
    """Every matched statistic of traces in metres."""
    w = walk_stats(traces, sensed)
    d = w.durations
    vals: dict[str, float] = {
        "speed_var_m_s": w.speed_var,
        "speed_tau_s": w.speed_tau,
        "pause_per_km": w.pause_count / w.km if w.km > 0 else math.nan,
        "pause_median_s": float(np.median(d)) if len(d) else math.nan,
        "pause_sigma": _log_spread(d, robust=sensed),
        "turn_rate_deg_s": w.turn_rate,
    }
    lags, dt = None, math.nan
    if sensed:
        dt, lags = lag_variances(traces)
        vals["noise_sd_m"], vals["noise_tau_s"] = noise_of(lags, dt)
        vals["noise_z_sd_m"] = noise_fit(traces, vertical=True)[0]
    else:
        rms, dist = wander_stats(traces)
        speed = float(np.nanmean(w.run_speed)) if w.runs else math.nan
        vals["wander_sd_m"] = rms
        vals["wander_tau_s"] = dist / WANDER_E_FOLD / speed if speed > 0 else math.nan
    return Statistics(vals, w.run_speed, w, lags, dt)


def route_of(tr: Trace, sensed: bool, noise_sd: float = 0.0) -> np.ndarray | None:
    """The run's simplified trace (smoothed, for sensor-recorded runs, and simplified with a
    tolerance of at least twice the noise): the route that the simulations walk again (z 0)."""
    s = series(tr, sensed)
    if s is None:
        return None
    legs = simplified(s.xy, max(WANDER_TOLERANCE_M, 2 * noise_sd))
    if len(legs) < 2:
        return None
    return np.column_stack([legs, np.zeros(len(legs))])
