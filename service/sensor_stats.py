"""Statistics of sensor-recorded traces that `iia fit locomotion` measures
(docs/locomotion.md#fitting): the sampling (interval, outages) and the position noise, from
the second differences of the fixes."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from service.measure.trace import Trace

#: Lags (in fixes) of the noise estimate from second differences.
NOISE_LAGS = (1, 2, 3, 4)


def _robust_sd(x: np.ndarray) -> float:
    """SD of a zero-centred Gaussian sample from its median absolute value."""
    return float(np.median(np.abs(x)) / 0.6744897501960817) if len(x) else math.nan


def noise_fit(traces: Sequence[Trace], vertical: bool = False) -> tuple[float, float]:
    """(SD per axis, correlation time in s) of an AR(1) position noise: `noise_of` the
    `lag_variances`. A walker's own motion (straight at a slowly varying speed) nearly
    cancels in second differences at such short lags, and corners and stops are outliers the
    median ignores; what is left of it the fit removes by simulation."""
    dt, v = lag_variances(traces, vertical)
    return noise_of(v, dt)


def noise_variances(sd: float, tau: float, dt: float) -> np.ndarray:
    """Variances of the second differences at NOISE_LAGS of AR(1) noise (SD sd, time tau)."""
    rho = math.exp(-dt / tau) ** np.asarray(NOISE_LAGS, dtype=float)
    return np.asarray(2 * sd * sd * (1 - rho) * (3 - rho))


def lag_variances(traces: Sequence[Trace], vertical: bool = False) -> tuple[float, np.ndarray]:
    """(the sampling interval dt in s, the robust variances of the second differences
    x[k+m] − 2x[k] + x[k−m] at lags m = NOISE_LAGS fixes over complete triples of fixes;
    x and y pooled, or z when `vertical`)."""
    dts = [float(np.median(np.diff(t.t_ms))) / 1000.0 for t in traces if len(t) > 2]
    if not dts:
        return math.nan, np.full(len(NOISE_LAGS), np.nan)
    dt = float(np.median(dts))
    grids = []
    for tr in traces:
        slot = np.round((tr.t_ms - tr.t_ms[0]) / 1000.0 / dt).astype(int)
        grid = np.full((int(slot[-1]) + 1, 3), np.nan)
        grid[slot] = tr.xyz
        grids.append(grid[:, 2:] if vertical else grid[:, :2])
    sds = []
    for m in NOISE_LAGS:
        parts = [(g[2 * m :] - 2 * g[m:-m] + g[: -2 * m]).ravel() for g in grids if len(g) > 2 * m]
        vals = np.concatenate(parts) if parts else np.zeros(0)
        sds.append(_robust_sd(vals[~np.isnan(vals)]))
    return dt, np.asarray(sds) ** 2


def noise_of(v: np.ndarray, dt: float) -> tuple[float, float]:
    """(σ, τ) whose second-difference variances 2σ²(1 − ρ^m)(3 − ρ^m), ρ = exp(−dt/τ), fit
    `v` best in logs; along the ridge of long τ (where only σ²/τ is determined) the
    shortest τ that fits about as well as the best."""
    if np.all(v == 0):
        return 0.0, math.nan
    if not np.all(np.isfinite(v)) or np.any(v <= 0):
        return math.nan, math.nan
    lags = np.asarray(NOISE_LAGS, dtype=float)
    taus = np.geomspace(0.05 * dt, 500.0 * dt, 400)
    rho = np.exp(-dt / taus)[:, None] ** lags
    logf = np.log(2 * (1 - rho) * (3 - rho))
    c = np.mean(np.log(v) - logf, axis=1)
    err = np.sum((np.log(v) - logf - c[:, None]) ** 2, axis=1)
    k = int(np.flatnonzero(err <= err.min() * 1.1 + 1e-4)[0])
    return math.sqrt(math.exp(float(c[k]))), float(taus[k])


def sampling_stats(traces: Sequence[Trace]) -> dict[str, float]:
    """Interval (ms, the median), the share of missing fixes and the mean outage (s)."""
    gaps = np.concatenate([np.diff(t.t_ms) for t in traces if len(t) > 1])
    interval = float(np.median(gaps))
    missing = np.round(gaps / interval).astype(int) - 1
    fixes = sum(len(t) for t in traces)
    slots = float(fixes + missing.clip(0).sum())
    out = missing[missing > 0]
    return {
        "interval_ms": interval,
        "dropout_rate": float(missing.clip(0).sum()) / slots,
        "dropout_mean_s": float(out.mean()) * interval / 1000.0 if len(out) else math.nan,
    }
