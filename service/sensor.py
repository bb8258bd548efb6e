"""An optional sensor model: a walk as a GPS receiver would record it (docs/locomotion.md).

`sense(trace, params, *, unit_m, seed)` takes a fix every `interval_ms` (optionally
jittered) at the walker's true position (linear between its samples), adds position noise
that is correlated in time (a Gauss–Markov / OU process per axis: SD `noise_sd_m`,
correlation time `noise_tau_s`; the vertical axis its own SD), drops fixes in outages (a
two-state Markov chain: a share `dropout_rate` of the fixes missing in outages of mean
length `dropout_mean_s`; the first and last fix are always kept), and reports velocities
either from successive fixes (``fixes``: central differences, one-sided at the ends, as
`loaders/gpx.py` derives them for loaded GPX walks, so generated and loaded traces are
computed alike) or Doppler-like (``doppler``: the true velocity plus white noise of SD
`doppler_sd_m_s`). A receiver reports no yaw.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from service.errors import InvalidInput
from service.locomotion import MAX_SAMPLES
from service.measure.trace import Trace
from service.walker import ar1


class SensorParams(BaseModel):
    """How a walk is recorded; physical units."""

    model_config = ConfigDict(extra="forbid")

    interval_ms: int = Field(default=1000, ge=1, le=3_600_000, description="Time between fixes.")
    interval_jitter_ms: float = Field(
        default=0.0, ge=0, le=60_000, description="SD of a fix's time around its slot."
    )
    noise_sd_m: float = Field(
        default=3.0, ge=0, le=1000, description="SD of the horizontal position error per axis."
    )
    noise_tau_s: float = Field(
        default=10.0, gt=0, le=86_400, description="Correlation time of the position error."
    )
    noise_z_sd_m: float = Field(
        default=0.0, ge=0, le=1000, description="SD of the vertical position error."
    )
    dropout_rate: float = Field(
        default=0.0, ge=0, lt=1, description="Long-run share of fixes missing."
    )
    dropout_mean_s: float = Field(
        default=1.0, gt=0, le=86_400, description="Mean length of an outage (s)."
    )
    velocity: Literal["fixes", "doppler"] = Field(
        default="fixes", description="fixes: from successive fixes; doppler: true + noise."
    )
    doppler_sd_m_s: float = Field(
        default=0.1, ge=0, le=100, description="[doppler] SD of the velocity error per axis."
    )


def fix_velocities(t_ms: np.ndarray, xyz: np.ndarray) -> np.ndarray:
    """Velocities from successive fixes: central differences, one-sided at the ends."""
    if len(t_ms) < 2:
        return np.zeros_like(xyz)
    prev = np.concatenate([[0], np.arange(len(t_ms) - 1)])
    nxt = np.concatenate([np.arange(1, len(t_ms)), [len(t_ms) - 1]])
    dt = (t_ms[nxt] - t_ms[prev]) / 1000.0
    return np.asarray((xyz[nxt] - xyz[prev]) / dt[:, None])


def _kept(n: int, interval_s: float, p: SensorParams, rng: np.random.Generator) -> np.ndarray:
    """Which of n fixes survive the outages (first and last always): alternating runs of
    present and missing fixes, geometric in length (a two-state Markov chain started in its
    stationary state)."""
    keep = np.ones(n, dtype=bool)
    if p.dropout_rate == 0 or n < 3:
        return keep
    back = min(1.0, interval_s / p.dropout_mean_s)  # P(missing -> present) per fix
    into = min(1.0, p.dropout_rate * back / (1 - p.dropout_rate))  # P(present -> missing)
    state = bool(rng.random() < p.dropout_rate)  # True: missing
    runs: list[np.ndarray] = []
    states: list[np.ndarray] = []
    total = 0
    while total < n:
        k = max(16, math.ceil((n - total) * min(into, back)) + 16)
        pres = rng.geometric(into, k)
        miss = rng.geometric(back, k)
        pair = np.column_stack([miss, pres] if state else [pres, miss]).ravel()
        runs.append(pair)
        states.append(np.tile([state, not state], k))
        total += int(pair.sum())
    missing = np.repeat(np.concatenate(states), np.concatenate(runs))[:n]
    keep = ~missing
    keep[0] = keep[-1] = True
    return keep


def sense(trace: Trace, params: SensorParams, *, unit_m: float, seed: int) -> Trace:
    """The trace as the sensor records it (terrain units in and out); same seed, same fixes."""
    if len(trace) == 0:
        return trace
    # children 5-8 of the seed: the walker's streams are children 0-4 (service.walker)
    g_time, g_noise, g_drop, g_vel = (
        np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(9)[5:]
    )
    t0, t1 = int(trace.t_ms[0]), int(trace.t_ms[-1])
    n = (t1 - t0) // params.interval_ms + 1
    if n > MAX_SAMPLES:
        raise InvalidInput(
            f"sensing this walk every {params.interval_ms} ms would record more than"
            f" {MAX_SAMPLES:,} fixes; raise interval_ms",
            field="interval_ms",
        )
    slots = t0 + params.interval_ms * np.arange(n, dtype=float)
    if params.interval_jitter_ms > 0:
        slots = slots + np.round(g_time.normal(0.0, params.interval_jitter_ms, n))
    t = np.unique(np.clip(slots, t0, t1).astype(np.int64))
    tf = t.astype(float)
    src = trace.t_ms.astype(float)
    true = np.column_stack([np.interp(tf, src, trace.xyz[:, k]) for k in range(3)])
    phi = math.exp(-params.interval_ms / 1000.0 / params.noise_tau_s)
    noise = np.column_stack(
        [
            ar1(n, phi, params.noise_sd_m, g_noise),
            ar1(n, phi, params.noise_sd_m, g_noise),
            ar1(n, phi, params.noise_z_sd_m, g_noise),
        ]
    )
    # each fix takes the error of its slot (jitter moves its time, not its error)
    slot = np.clip(np.round((tf - t0) / params.interval_ms).astype(int), 0, n - 1)
    xyz = true + noise[slot] / unit_m
    keep = _kept(len(t), params.interval_ms / 1000.0, params, g_drop)
    t, xyz = t[keep], xyz[keep]
    if params.velocity == "fixes":
        v = fix_velocities(t, xyz)
    else:
        tv = np.column_stack([np.interp(tf[keep], src, trace.v[:, k]) for k in range(3)])
        err = g_vel.normal(0.0, params.doppler_sd_m_s, (len(t), 3)) / unit_m
        if params.noise_z_sd_m == 0:
            err[:, 2] = 0.0  # no vertical error at all
        v = tv + err
    return Trace(t, xyz, v, None)
