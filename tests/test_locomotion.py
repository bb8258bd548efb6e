"""The walkers of service.locomotion: the constant bot reproduces the earlier follower exactly;
the human walker is seeded, keeps to its route within the turn arcs and the wander bound,
never turns faster than its turn rate, and its speeds and pauses follow its parameters."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from service.errors import InvalidInput
from service.locomotion import LocomotionParams, walk
from service.measure.trace import Trace
from service.route_geometry import distance_to_polyline
from service.walker import GRID_STEP_M

FIXTURES = Path(__file__).parent / "fixtures"
#: A route with right-angle corners, a sharp zigzag and a near U-turn on short legs (m).
ROUTE = np.array(
    [
        [0, 0, 0],
        [60, 0, 0],
        [60, 40, 1],
        [20, 40, 1],
        [24, 44, 1],
        [28, 40, 1],
        [29, 80, 2],
        [27, 81, 2],
        [28, 0, 2],
        [100, 0, 0],
    ],
    dtype=float,
)
STRAIGHT = np.array([[0.0, 0.0, 0.0], [3000.0, 0.0, 0.0]])


def speeds(tr: Trace) -> np.ndarray:
    return np.asarray(np.linalg.norm(tr.v, axis=1))


def stopped_runs(moving: np.ndarray) -> list[tuple[int, int]]:
    """(first, last) indices of each maximal stretch of not-moving samples."""
    d = np.diff(np.concatenate([[0], (~moving).astype(int), [0]]))
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1) - 1, strict=True))


def test_the_constant_model_reproduces_the_earlier_follower_exactly() -> None:
    ref = json.loads((FIXTURES / "follow_constant_reference.json").read_text())
    route = np.asarray(ref["route"], dtype=float)
    for case in ref["cases"]:
        params = LocomotionParams(model="constant", smooth_radius_m=case["smooth_radius"])
        tr = walk(
            route,
            params,
            unit_m=1.0,
            dt_ms=case["dt_ms"],
            jitter_ms=case["jitter_ms"],
            seed=case["seed"],
            walk_speed=case["speed"],
        )
        rows = np.asarray(case["rows"])
        assert len(tr) == len(rows)
        assert np.array_equal(tr.t_ms, rows[:, 0].astype(np.int64))
        assert np.array_equal(tr.xyz, rows[:, 1:4])
        assert np.array_equal(tr.v, rows[:, 4:7])
        assert tr.yaw is not None and np.array_equal(tr.yaw, rows[:, 7])


def test_the_constant_model_converts_physical_units() -> None:
    unit_m = 0.01905
    tr = walk(ROUTE / unit_m, LocomotionParams(model="constant", speed_m_s=1.905), unit_m=unit_m)
    assert speeds(tr)[0] == pytest.approx(100.0)  # 1.905 m/s = 100 uu/s
    assert tr.t_ms[-1] == pytest.approx(
        1000 * np.linalg.norm(np.diff(ROUTE, axis=0), axis=1).sum() / 1.905, abs=1
    )


def test_the_bots_yaw_turns_at_its_rotation_rate() -> None:
    rate = 110.0
    tr = walk(
        ROUTE, LocomotionParams(model="constant", yaw_rate_deg_s=rate), unit_m=1.0, walk_speed=5.0
    )
    assert tr.yaw is not None
    yaw = np.unwrap(np.radians(tr.yaw * 45.0 / 8192.0))
    turned = np.degrees(np.abs(np.diff(yaw)))
    assert np.all(turned <= rate * np.diff(tr.t_ms) / 1000.0 + 0.01)
    assert turned.max() == pytest.approx(rate * 0.25, abs=0.01)  # it does turn that fast
    # positions and velocities are the bot's: constant speed along the polyline
    assert np.allclose(speeds(tr), 5.0)


def test_the_human_walk_is_seeded() -> None:
    p = LocomotionParams(pause_per_km=20.0)
    a = walk(ROUTE, p, unit_m=1.0, jitter_ms=20.0, seed=3)
    b = walk(ROUTE, p, unit_m=1.0, jitter_ms=20.0, seed=3)
    c = walk(ROUTE, p, unit_m=1.0, jitter_ms=20.0, seed=4)
    assert a.yaw is not None and b.yaw is not None
    for x, y in ((a.t_ms, b.t_ms), (a.xyz, b.xyz), (a.v, b.v), (a.yaw, b.yaw)):
        assert np.array_equal(x, y)
    assert len(a) != len(c) or not np.array_equal(a.xyz, c.xyz)


def test_the_human_walk_starts_and_ends_at_the_route_ends_at_rest() -> None:
    tr = walk(ROUTE, LocomotionParams(), unit_m=1.0, seed=1)
    assert np.allclose(tr.xyz[0], ROUTE[0]) and np.allclose(tr.xyz[-1], ROUTE[-1])
    assert speeds(tr)[0] == 0.0 and speeds(tr)[-1] == 0.0
    assert np.all(np.diff(tr.t_ms) > 0)


@pytest.mark.parametrize("seed", range(6))
def test_the_walk_keeps_to_the_route_within_the_turn_arcs_and_the_wander_bound(seed: int) -> None:
    p = LocomotionParams(wander_sd_m=0.6, wander_max_m=1.0, wander_tau_s=3.0)
    tr = walk(ROUTE, p, unit_m=1.0, seed=seed)
    # a corner of turn θ taken as an arc of radius r (tangent length d = r·tan(θ/2), at most
    # half of each leg) lies within d·tan(θ/4) of the corner's legs
    r_max = (1.35 + 3 * p.speed_sd_m_s) / math.radians(p.turn_rate_deg_s)
    legs = np.diff(ROUTE[:, :2], axis=0)
    lens = np.hypot(legs[:, 0], legs[:, 1])
    bound = 0.0
    for i in range(1, len(ROUTE) - 1):
        u, w = legs[i - 1], legs[i]
        turn = math.atan2(abs(u[0] * w[1] - u[1] * w[0]), float(u @ w))
        d = min(r_max * math.tan(turn / 2), lens[i - 1] / 2, lens[i] / 2)
        bound = max(bound, d * math.tan(turn / 4))
    # plus the rounding of the route grid's vertices (at most half its 0.25 m spacing)
    bound += GRID_STEP_M / 2
    dist = distance_to_polyline(tr.xyz, ROUTE)
    assert dist.max() <= bound + p.wander_max_m
    assert dist.max() > 0.3  # it does wander and cut corners
    calm = walk(ROUTE, p.model_copy(update={"wander_sd_m": 0.0}), unit_m=1.0, seed=seed)
    assert distance_to_polyline(calm.xyz, ROUTE).max() <= bound


@pytest.mark.parametrize("turn_rate", [45.0, 90.0, 200.0])
def test_the_heading_never_turns_faster_than_the_turn_rate(turn_rate: float) -> None:
    p = LocomotionParams(turn_rate_deg_s=turn_rate, wander_sd_m=0.5, wander_tau_s=2.0)
    for seed in range(4):
        tr = walk(ROUTE, p, unit_m=1.0, dt_ms=100, jitter_ms=20.0, seed=seed)
        dt = np.diff(tr.t_ms) / 1000.0
        assert tr.yaw is not None
        yaw = np.unwrap(np.radians(tr.yaw * 45.0 / 8192.0))
        # yaw is rounded to 1/65536 of a turn
        assert np.all(np.abs(np.diff(yaw)) <= math.radians(turn_rate) * dt + 2 * math.pi / 65536)
        moving = speeds(tr) > 1e-9
        vh = np.unwrap(np.arctan2(tr.v[:, 1], tr.v[:, 0]))
        both = moving[1:] & moving[:-1]
        assert np.all(np.abs(np.diff(vh))[both] <= math.radians(turn_rate) * dt[both] + 1e-9)
        # the heading between positions: a chord's direction lies within the headings of its
        # stretch, so two chords differ by at most the turn over both stretches
        step = np.diff(tr.xyz[:, :2], axis=0)
        ok = np.hypot(step[:, 0], step[:, 1]) > 1e-6
        ch = np.arctan2(step[:, 1], step[:, 0])
        pair = ok[1:] & ok[:-1]
        change = np.abs((np.diff(ch) + math.pi) % (2 * math.pi) - math.pi)[pair]
        assert np.all(change <= math.radians(turn_rate) * (dt[1:] + dt[:-1])[pair] + 1e-9)
        assert np.degrees(np.abs(np.diff(yaw)) / dt).max() > 0.9 * turn_rate  # corners bind


def test_run_speeds_and_their_variation_follow_the_parameters() -> None:
    p = LocomotionParams(
        speed_m_s=1.3, speed_sd_m_s=0.15, speed_var_m_s=0.1, speed_tau_s=8.0, pause_per_km=0
    )
    medians, within = [], []
    for seed in range(120):
        tr = walk(STRAIGHT[:, :] * [0.2, 1, 1], p, unit_m=1.0, dt_ms=500, seed=seed)
        v = speeds(tr)[20:-20]  # past the start and stop
        medians.append(np.median(v))
        within.append(np.std(v - np.median(v)))
    se = 0.15 / math.sqrt(120)
    assert abs(np.mean(medians) - 1.3) < 3 * se + 0.01
    assert np.std(medians, ddof=1) == pytest.approx(0.15, rel=0.2)
    # within a 600 m run of ~460 s the OU deviation (tau 8 s) keeps most of its variance
    assert np.mean(within) == pytest.approx(0.1 * math.sqrt(1 - 2 * 8 / 460), rel=0.1)


def test_the_speed_varies_on_its_time_scale() -> None:
    p = LocomotionParams(speed_m_s=1.4, speed_sd_m_s=0.0, speed_var_m_s=0.1, speed_tau_s=10.0)
    p = p.model_copy(update={"pause_per_km": 0.0})
    tr = walk(STRAIGHT * [10, 1, 1], p, unit_m=1.0, dt_ms=1000, seed=2)  # 30 km, ~6 h
    v = speeds(tr)[10:-10] - 1.4
    assert np.std(v) == pytest.approx(0.1, rel=0.1)
    acf = [float(np.corrcoef(v[:-k], v[k:])[0, 1]) for k in (5, 10, 20)]
    assert acf == pytest.approx([math.exp(-0.5), math.exp(-1.0), math.exp(-2.0)], abs=0.06)


def test_pauses_appear_at_their_rate_with_their_durations() -> None:
    p = LocomotionParams(
        speed_m_s=1.4, pause_per_km=2.0, pause_median_s=6.0, pause_sigma=0.5, speed_sd_m_s=0
    )
    tr = walk(STRAIGHT * [20, 1, 1], p, unit_m=1.0, dt_ms=250, seed=9)  # 60 km: ~120 pauses
    moving = speeds(tr) > 0
    runs = [(a, b) for a, b in stopped_runs(moving) if a > 0 and b < len(tr) - 1]
    assert abs(len(runs) - 120) < 3 * math.sqrt(120)
    durations = np.array([(tr.t_ms[b + 1] - tr.t_ms[a - 1]) / 1000.0 for a, b in runs])
    assert np.median(durations) == pytest.approx(6.0, rel=0.12)
    assert np.std(np.log(durations)) == pytest.approx(0.5, rel=0.2)


def test_units_convert_the_walk_exactly_up_to_rounding() -> None:
    unit_m = 0.01905
    p = LocomotionParams()
    a = walk(ROUTE, p, unit_m=1.0, seed=5)
    b = walk(ROUTE / unit_m, p, unit_m=unit_m, seed=5)
    assert np.array_equal(a.t_ms, b.t_ms)
    assert np.allclose(a.xyz, b.xyz * unit_m, atol=1e-9)
    assert np.allclose(a.v, b.v * unit_m, atol=1e-9)


def test_walks_beyond_the_sample_cap_are_refused() -> None:
    line = np.array([[0.0, 0.0, 0.0], [5e7, 0.0, 0.0]])
    with pytest.raises(InvalidInput, match="more than") as err:
        walk(line, LocomotionParams(), unit_m=1.0, dt_ms=1)
    assert err.value.field == "dt_ms"
    with pytest.raises(InvalidInput, match="zero length"):
        walk(np.zeros((3, 3)), LocomotionParams(), unit_m=1.0)
