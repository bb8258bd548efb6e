"""Locomotion: how a walker moves along a planned route (docs/locomotion.md).

`walk(polyline, params, …)` turns a polyline (terrain units) into a `Trace` sampled every
`dt_ms` (optionally jittered). Three models:

* ``constant`` — the dissertation's bot: constant speed along the polyline (optionally with
  corner arcs of a fixed radius), velocity along the current segment, yaw from its heading
  (instantly, or turning at `yaw_rate_deg_s`). Its output equals the follower of earlier
  versions sample for sample.
* ``ut2004`` — the dissertation's Pogamut bot in the Unreal engine, simulated per engine tick
  (acceleration, ground friction, GroundSpeed, the pawn's yaw rate, Pogamut's switching
  distance, the logger's batches): `service.ut2004_walker`.
* ``human`` — a walker whose speed is drawn per run and varies along the way (an
  Ornstein–Uhlenbeck process around the run's speed), who pauses (a Poisson process in the
  distance walked, log-normal durations), takes every corner as an arc (radius
  speed / turn rate) and never turns faster than `turn_rate_deg_s`, accelerates and
  decelerates at most at `accel_m_s2`, and wanders a little sideways (a smooth, bounded
  lateral deviation from the route). Pure numpy/scipy; cost proportional to the route length.

All parameters are physical (m, m/s, s, deg/s) and converted with the terrain's `unit_m`.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from service.errors import InvalidInput
from service.measure.trace import Trace
from service.route_geometry import smooth_corners
from service.units import is_ut2004_unit

#: The most samples one walk may record (a 100 km walk at 1.4 m/s every 250 ms is about
#: 286,000); a walk beyond it is refused instead of tying up the service.
MAX_SAMPLES = 5_000_000
#: Default mean speed of the human model when neither the parameters nor the terrain give one.
HUMAN_SPEED_M_S = 1.35
YAW_UNITS_PER_DEG = 8192.0 / 45.0


class LocomotionParams(BaseModel):
    """How a route is walked; physical units. Fields marked [human] or [constant] apply to
    that model only."""

    model_config = ConfigDict(extra="forbid")

    model: Literal["constant", "human", "ut2004"] = Field(
        default="human",
        description="constant: a constant-speed follower; human: a human walker; ut2004: the"
        " dissertation's Pogamut bot in the Unreal engine (service/ut2004_walker.py). Not"
        " given: the terrain's walker (human on real-world terrains, ut2004 on UT2004 maps,"
        " constant on other game frames).",
    )
    speed_m_s: float | None = Field(
        default=None,
        gt=0,
        le=50,
        description="The (mean) walking speed in m/s; none: the terrain's walking speed.",
    )
    speed_sd_m_s: float = Field(
        default=0.12, ge=0, le=5, description="[human] SD of the speed between runs."
    )
    speed_var_m_s: float = Field(
        default=0.08, ge=0, le=5, description="[human] SD of the speed along a run (OU)."
    )
    speed_tau_s: float = Field(
        default=10.0, ge=0.1, le=600, description="[human] Time scale of the speed variation."
    )
    accel_m_s2: float = Field(
        default=0.6, gt=0, le=20, description="[human] Largest acceleration and deceleration."
    )
    pause_per_km: float = Field(
        default=1.5, ge=0, le=100, description="[human] Pauses per km walked (Poisson)."
    )
    pause_median_s: float = Field(
        default=4.0, gt=0, le=3600, description="[human] Median pause duration (log-normal)."
    )
    pause_sigma: float = Field(
        default=0.8, ge=0, le=3, description="[human] SD of the log of the pause duration."
    )
    pause_max_s: float = Field(
        default=300.0, gt=0, le=3600, description="[human] Longest pause (durations capped)."
    )
    turn_rate_deg_s: float = Field(
        default=90.0, gt=0, le=3600, description="[human] Largest heading rate (deg/s)."
    )
    wander_sd_m: float = Field(
        default=0.25, ge=0, le=50, description="[human] SD of the sideways deviation."
    )
    wander_tau_s: float = Field(
        default=6.0, ge=0.1, le=120, description="[human] Time scale of the deviation."
    )
    wander_max_m: float = Field(
        default=0.75, ge=0, le=100, description="[human] Bound of the sideways deviation."
    )
    rest_at_ends: bool = Field(
        default=True, description="[human] Start from and stop at rest (accelerating)."
    )
    smooth_radius_m: float = Field(
        default=0.0, ge=0, le=1e6, description="[constant] Corner arc radius (0: sharp)."
    )
    yaw_rate_deg_s: float | None = Field(
        default=None,
        gt=0,
        le=1e5,
        description="[constant, ut2004] Yaw rotation rate (deg/s; none: constant — the yaw"
        " follows instantly; ut2004 — the pawn's 20000 rotation units/s, 109.86 deg/s).",
    )
    accel_uu_s2: float = Field(
        default=2048.0, gt=0, le=1e6, description="[ut2004] AccelRate (uu/s², Pawn.uc)."
    )
    ground_friction: float = Field(
        default=8.0,
        gt=0,
        le=1000,
        description="[ut2004] GroundFriction (1/s, PhysicsVolume.uc): how fast the velocity"
        " turns towards the acceleration.",
    )
    tick_hz: float = Field(
        default=20.0, ge=1, le=1000, description="[ut2004] Engine ticks per second."
    )
    switch_distance_uu: float = Field(
        default=80.0,
        ge=0,
        le=1e5,
        description="[ut2004] Pogamut's switchingDistance: the next navpoint becomes the"
        " target within this distance (uu) of the current one (Appendix B).",
    )
    reach_uu: float = Field(
        default=25.0,
        gt=0,
        le=1e5,
        description="[ut2004] The engine's move ends within this distance (uu) of its target"
        " (xPawn CollisionRadius); the pawn brakes until the next navpoint is given.",
    )
    log_decimals: int = Field(
        default=2, ge=0, le=6, description="[ut2004] Decimals (uu) of logged positions/velocities."
    )


def default_locomotion(real_world: bool, unit_m: float) -> LocomotionParams:
    """The walker of a terrain when none is named (the one place the default is chosen):
    the human walker on real-world terrains, the dissertation's Pogamut bot (`ut2004`) on a
    map in UT2004 units, the constant-speed bot on any other game frame."""
    if real_world:
        return LocomotionParams(model="human")
    return LocomotionParams(model="ut2004" if is_ut2004_unit(unit_m) else "constant")


def terrain_locomotion(
    loco: LocomotionParams | None, real_world: bool, unit_m: float
) -> LocomotionParams:
    """`loco` on a terrain: the terrain's walker (`default_locomotion`) when it is None, and
    the terrain's model with `loco`'s parameters when `loco` names no model (e.g.
    `{"speed_m_s": 1.2}` or `{}`), as if the model had been omitted altogether."""
    default = default_locomotion(real_world, unit_m)
    if loco is None:
        return default
    if "model" in loco.model_fields_set:
        return loco
    return loco.model_copy(update={"model": default.model})


def sample_times(
    duration_ms: float, dt_ms: int, jitter_ms: float, rng: np.random.Generator
) -> np.ndarray | None:
    """Sample times from 0 every `dt_ms` (+ Gaussian jitter), the last one at the end;
    None when there would be more than MAX_SAMPLES."""
    per = max(dt_ms - 3 * jitter_ms, 1.0)
    if duration_ms / per > MAX_SAMPLES:
        return None
    # the intervals max(1, round(dt + N(0, jitter))), drawn in order in chunks
    chunks: list[np.ndarray] = []
    total = 0.0
    while total < duration_ms:
        k = math.ceil((duration_ms - total) / per) + 16
        if jitter_ms > 0:
            steps = np.maximum(1.0, np.round(dt_ms + rng.normal(0.0, jitter_ms, size=k)))
        else:
            steps = np.full(k, float(dt_ms))
        chunks.append(steps)
        total += float(steps.sum())
    times = np.concatenate([[0.0], np.cumsum(np.concatenate(chunks))])
    times = times[times < duration_ms]
    end = max(round(duration_ms), int(times[-1]) + 1)
    return np.append(times, float(end))


def _too_many(total: float, speed: float, dt_ms: int) -> InvalidInput:
    return InvalidInput(
        f"following this route ({total:.0f} units at {speed:g} units/s every {dt_ms} ms)"
        f" would record more than {MAX_SAMPLES:,} observations; raise dt_ms or speed",
        field="dt_ms",
    )


def yaw_units(heading_rad: np.ndarray) -> np.ndarray:
    """Headings as UT2004 yaw (65536 per turn), rounded."""
    return np.asarray(np.mod(np.round(np.degrees(heading_rad) * YAW_UNITS_PER_DEG), 65536.0))


def walk_constant(
    p: np.ndarray,
    speed: float,
    dt_ms: int,
    jitter_ms: float,
    seed: int,
    yaw_rate_deg_s: float | None = None,
) -> Trace:
    """The bot's walk along polyline `p` (terrain units) at `speed` units/s."""
    seg = np.diff(p, axis=0)
    seg_len = np.linalg.norm(seg, axis=1)
    seg, seg_len = seg[seg_len > 0], seg_len[seg_len > 0]
    if len(seg) == 0:
        raise InvalidInput("the route has zero length")
    starts = np.concatenate([[0.0], np.cumsum(seg_len)])
    total = float(starts[-1])
    duration = total / speed * 1000.0
    t = sample_times(duration, dt_ms, jitter_ms, np.random.default_rng(seed))
    if t is None:
        raise _too_many(total, speed, dt_ms)
    s = np.minimum(t / 1000.0 * speed, total)
    s[-1] = total
    i = np.clip(np.searchsorted(starts, s, side="right") - 1, 0, len(seg) - 1)
    frac = (s - starts[i]) / seg_len[i]
    origin = np.vstack([p[0], p[0] + np.cumsum(seg, axis=0)])[:-1]
    pos = origin[i] + seg[i] * frac[:, None]
    unit = seg[i] / seg_len[i][:, None]
    vel = unit * speed
    heading = np.arctan2(unit[:, 1], unit[:, 0])
    if yaw_rate_deg_s is not None:
        heading = _rate_limited(heading, t, math.radians(yaw_rate_deg_s))
    return Trace(t.astype(np.int64), pos, vel, yaw_units(heading))


def _rate_limited(target: np.ndarray, t_ms: np.ndarray, rate: float) -> np.ndarray:
    """A heading that turns towards `target` at most `rate` rad/s (the bot's rotation rate)."""
    out = np.empty(len(target))
    h = float(target[0])
    dt = np.diff(t_ms, prepend=t_ms[0]) / 1000.0
    for k in range(len(target)):
        diff = (float(target[k]) - h + math.pi) % (2 * math.pi) - math.pi
        h += max(-rate * dt[k], min(rate * dt[k], diff))
        out[k] = h
    return out


def walk(
    polyline: np.ndarray,
    params: LocomotionParams,
    *,
    unit_m: float,
    dt_ms: int = 250,
    jitter_ms: float = 0.0,
    seed: int = 0,
    walk_speed: float | None = None,
) -> Trace:
    """Walk `polyline` (n × 3, terrain units) with `params`; the samples as a Trace.

    `walk_speed` (terrain units/s) is the terrain's walking speed, used when
    `params.speed_m_s` is unset. Same inputs, same trace.
    """
    if dt_ms < 1 or jitter_ms < 0 or unit_m <= 0:
        raise InvalidInput("dt_ms >= 1, jitter_ms >= 0 and unit_m > 0", field="dt_ms")
    p = np.asarray(polyline, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3 or len(p) < 2 or not np.isfinite(p).all():
        raise InvalidInput("a route to walk is an n × 3 array of finite points, n >= 2")
    if params.speed_m_s is not None:
        speed = params.speed_m_s / unit_m
    elif walk_speed is not None:
        speed = walk_speed
    else:
        speed = HUMAN_SPEED_M_S / unit_m
    if params.model == "constant":
        path = smooth_corners(p, params.smooth_radius_m / unit_m)
        return walk_constant(path, speed, dt_ms, jitter_ms, seed, params.yaw_rate_deg_s)
    if params.model == "ut2004":
        from service.ut2004_walker import walk_ut2004

        return walk_ut2004(p, params, speed, unit_m, dt_ms, jitter_ms, seed)
    from service.walker import walk_human

    return walk_human(p, params, speed * unit_m, unit_m, dt_ms, jitter_ms, seed)
