"""The human walker of `service.locomotion` (docs/locomotion.md), in metres and seconds.

1. The run's speed is drawn: mean + sd·z (z standard normal clipped to ±3, at least 20 % of
   the mean).
2. Every corner becomes an arc of radius speed / turn rate (shorter where the legs are
   short), and the route is resampled on a grid of at most 0.25 m.
3. Sideways wander: a critically damped second-order Gauss–Markov deviation (smooth, so the
   heading stays continuous; correlation length tau · speed), squashed into ±wander_max
   by tanh and kept to where the route is straight enough (never more than half the local
   radius of curvature, faded in over a few metres), zero at both ends.
4. Speed along the way: the run's speed plus an OU deviation (correlation length
   speed_tau · speed), floored at a quarter of the run's speed; capped wherever the heading
   turns so that heading rate <= turn rate; zero at pauses (and at the ends when
   `rest_at_ends`); then limited to |acceleration| <= accel (v² is 2·accel-Lipschitz in the
   distance walked, constant acceleration between grid points).
5. Time: constant acceleration between grid points, pause durations added at their points;
   samples every dt_ms (jittered), each placed exactly on that motion; the yaw and the
   velocity's direction are the heading interpolated between segment midpoints, so the
   reported heading never turns faster than the turn rate.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.ndimage import minimum_filter1d, uniform_filter1d
from scipy.signal import lfilter, lfiltic

from service.errors import InvalidInput
from service.locomotion import LocomotionParams, _too_many, sample_times, yaw_units
from service.measure.trace import Trace
from service.route_geometry import (
    at_distance,
    cumulative_length,
    drop_repeats,
    fillet,
    point_tangents,
    smooth_corners,
)

#: Grid spacing along the route (m) and the most grid points (the spacing grows beyond).
GRID_STEP_M = 0.25
MAX_GRID = 250_000
#: The speed along a run never drops below this share of the run's speed (except to turn,
#: pause or rest).
MIN_SPEED_SHARE = 0.25
#: The wander fades in and out over at least this distance (m).
WANDER_FADE_M = 3.0
MAX_PAUSES = 100_000


def streams(seed: int) -> list[np.random.Generator]:
    """Independent random streams (run speed, speed variation, wander, pauses, jitter), so a
    change of one parameter leaves the others' draws alone."""
    return [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(5)]


def run_speed(mean: float, sd: float, rng: np.random.Generator) -> float:
    """The run's speed: mean + sd·z, z clipped to ±3, at least 20 % of the mean."""
    z = float(np.clip(rng.standard_normal(), -3.0, 3.0))
    return max(mean + sd * z, 0.2 * mean)


def ar1(n: int, phi: float, sd: float, rng: np.random.Generator) -> np.ndarray:
    """A stationary AR(1) series of n values with lag-1 correlation phi and SD sd."""
    if sd == 0 or n == 0:
        return np.zeros(n)
    b, a = [sd * math.sqrt(1 - phi * phi)], [1.0, -phi]
    zi = lfiltic(b, a, [sd * rng.standard_normal()])
    return np.asarray(lfilter(b, a, rng.standard_normal(n), zi=zi)[0])


def ar2_critical(n: int, phi: float, sd: float, rng: np.random.Generator) -> np.ndarray:
    """A stationary, critically damped AR(2) series (double root phi) with SD sd: the sampled
    second-order Gauss–Markov process with autocorrelation (1 + h/l)·exp(-h/l)."""
    if sd == 0 or n == 0:
        return np.zeros(n)
    q = 1 - phi * phi
    b, a = [sd * math.sqrt(q**3 / (1 + phi * phi))], [1.0, -2 * phi, phi * phi]
    rho1 = 2 * phi / (1 + phi * phi)
    y2 = sd * rng.standard_normal()
    y1 = rho1 * y2 + sd * math.sqrt(1 - rho1 * rho1) * rng.standard_normal()
    zi = lfiltic(b, a, [y1, y2])
    return np.asarray(lfilter(b, a, rng.standard_normal(n), zi=zi)[0])


def _wander(
    pts: np.ndarray, ds: float, v_run: float, p: LocomotionParams, rng: np.random.Generator
) -> np.ndarray:
    """Sideways offsets (n × 3) of the grid points: within ±wander_max, at most half the
    local radius of curvature, zero at the ends."""
    emax = p.wander_max_m
    if p.wander_sd_m == 0 or emax == 0:
        return np.zeros_like(pts)
    e = ar2_critical(len(pts), math.exp(-ds / (p.wander_tau_s * v_run)), p.wander_sd_m, rng)
    e = emax * np.tanh(e / emax)
    tang = point_tangents(pts)
    kappa = np.abs(np.gradient(np.unwrap(np.arctan2(tang[:, 1], tang[:, 0])), ds))
    with np.errstate(divide="ignore"):
        allowed = np.minimum(emax, 0.5 / kappa)
    allowed[0] = allowed[-1] = 0.0
    # running minimum then running mean over the same window: a continuous envelope that
    # never exceeds `allowed` (every value averaged is the minimum over a window holding s)
    size = 2 * math.ceil(max(WANDER_FADE_M, 5 * emax) / ds) + 1
    env = uniform_filter1d(minimum_filter1d(allowed, size, mode="nearest"), size, mode="nearest")
    off = np.minimum(env, allowed) / emax * e
    return np.column_stack([-tang[:, 1] * off, tang[:, 0] * off, np.zeros(len(pts))])


def _pauses(
    length: float, ds: float, n: int, p: LocomotionParams, rng: np.random.Generator, nodes: int
) -> np.ndarray:
    """Pause seconds at each node of the filleted grid: a Poisson process in the distance
    walked, log-normal durations (capped), each at the start of the arc of an even interior
    grid point (node 2j - 1 of grid point j), so no two pauses or a pause and an end meet."""
    out = np.zeros(nodes)
    rate = p.pause_per_km / 1000.0
    if rate == 0 or n < 4:
        return out
    expect = rate * length
    k = min(MAX_PAUSES, math.ceil(expect + 6 * math.sqrt(expect) + 10))
    at = np.cumsum(rng.standard_exponential(k)) / rate
    durations = np.minimum(
        p.pause_max_s, p.pause_median_s * np.exp(p.pause_sigma * rng.standard_normal(k))
    )
    keep = at < length
    idx = np.clip(np.round(at[keep] / ds / 2).astype(int) * 2, 2, n - 2)
    np.add.at(out, np.minimum(2 * idx - 1, nodes - 2), durations[keep])
    return out


def _speed_limited(w: np.ndarray, s: np.ndarray, accel: float) -> np.ndarray:
    """The largest speeds <= sqrt(w) with |d(v²)/ds| <= 2·accel (forward and backward)."""
    fwd = 2 * accel * s + np.minimum.accumulate(w - 2 * accel * s)
    rs = s[-1] - s[::-1]
    bwd = (2 * accel * rs + np.minimum.accumulate(w[::-1] - 2 * accel * rs))[::-1]
    return np.asarray(np.sqrt(np.maximum(np.minimum(fwd, bwd), 0.0)))


def walk_human(
    polyline: np.ndarray,
    p: LocomotionParams,
    mean_speed_m_s: float,
    unit_m: float,
    dt_ms: int,
    jitter_ms: float,
    seed: int,
) -> Trace:
    """The human walker along `polyline` (terrain units); see the module docstring."""
    g_speed, g_var, g_wander, g_pause, g_jitter = streams(seed)
    route = drop_repeats(polyline * unit_m)
    if len(route) < 2:
        raise InvalidInput("the route has zero length")
    v_run = run_speed(mean_speed_m_s, p.speed_sd_m_s, g_speed)
    omega = math.radians(p.turn_rate_deg_s)
    radius = v_run / omega
    path = smooth_corners(route, radius)
    cum = cumulative_length(path)
    length = float(cum[-1])
    n = max(4, math.ceil(length / max(min(GRID_STEP_M, radius / 3), length / MAX_GRID)))
    ds = length / n
    grid_s = np.linspace(0.0, length, n + 1)
    grid = at_distance(path, cum, grid_s)
    pts = grid + _wander(grid, ds, v_run, p, g_wander)

    flat = np.ones(len(pts), dtype=bool)
    flat[1:] = np.hypot(*np.diff(pts[:, :2], axis=0).T) > 0
    pcs = fillet(pts[flat])
    ell = pcs.length
    s = np.concatenate([[0.0], np.cumsum(ell)])  # at the nodes (piece boundaries)
    with np.errstate(divide="ignore"):
        arc_cap = np.where(pcs.k != 0, omega / np.abs(pcs.k), np.inf)
    cap = np.minimum(np.append(arc_cap, np.inf), np.insert(arc_cap, 0, np.inf))
    phi_v = math.exp(-ds / (p.speed_tau_s * v_run))
    ou = ar1(n + 1, phi_v, p.speed_var_m_s, g_var)
    target = np.maximum(
        v_run + np.interp(s * (length / s[-1]), grid_s, ou), MIN_SPEED_SHARE * v_run
    )
    w = np.minimum(target, cap) ** 2
    pause = _pauses(length, ds, n, p, g_pause, len(s))
    w[pause > 0] = 0.0
    if p.rest_at_ends:
        w[0] = w[-1] = 0.0
    v = _speed_limited(w, s, p.accel_m_s2)

    vsum = v[:-1] + v[1:]
    with np.errstate(divide="ignore", invalid="ignore"):
        dt_piece = np.where(
            vsum > 0, 2 * ell / vsum, np.where(ell > 0, 2 * np.sqrt(ell / p.accel_m_s2), 0.0)
        )
    depart = np.concatenate([[0.0], np.cumsum(dt_piece)]) + np.cumsum(pause)
    duration_ms = float(depart[-1] - pause[-1]) * 1000.0
    t = sample_times(duration_ms, dt_ms, jitter_ms, g_jitter)
    if t is None:
        raise _too_many(length / unit_m, v_run / unit_m, dt_ms)

    m = len(ell)
    tt = t / 1000.0
    i = np.clip(np.searchsorted(depart, tt, side="right") - 1, 0, m - 1)
    tau = tt - depart[i]
    pausing = tau >= dt_piece[i]
    tau = np.minimum(tau, dt_piece[i])
    with np.errstate(divide="ignore", invalid="ignore"):
        acc = np.where(dt_piece[i] > 0, (v[i + 1] - v[i]) / dt_piece[i], 0.0)
    local = np.clip(v[i] * tau + 0.5 * acc * tau * tau, 0.0, ell[i])
    speed = np.where(pausing, 0.0, np.maximum(v[i] + acc * tau, 0.0))
    i[-1], local[-1], speed[-1] = m - 1, ell[-1], v[-1]  # the last sample is the route's end
    pos, heading, horiz = pcs.at(i, local)
    with np.errstate(divide="ignore", invalid="ignore"):
        climb = np.where(ell[i] > 0, pcs.dz[i] / ell[i], 0.0)
    vel = np.column_stack(
        [speed * np.cos(heading) * horiz, speed * np.sin(heading) * horiz, speed * climb]
    )
    return Trace(t.astype(np.int64), pos / unit_m, vel / unit_m, yaw_units(heading))
