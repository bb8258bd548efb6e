"""The `ut2004` locomotion model (service/ut2004_walker.py) against the engine's rules,
computed independently here: AccelRate on a straight up to GroundSpeed, the velocity change
per tick that calcVelocity allows, the yaw turning at RotationRate.Yaw, the trace within
Pogamut's switching distance of the route, seeded and reproducible."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from service.errors import InvalidInput
from service.locomotion import LocomotionParams, walk
from service.measure.trace import Trace
from service.route_geometry import distance_to_polyline
from service.units import UT2004_UNIT_M
from service.ut2004_walker import pawn_yaw_rate_deg_s

BOT = LocomotionParams(model="ut2004")
TICK = 1.0 / BOT.tick_hz


def follow(
    pts: Any, dt_ms: int = 50, jitter_ms: float = 0.0, seed: int = 0
) -> tuple[Trace, np.ndarray]:
    """The bot's trace along `pts` (uu) and its horizontal speeds."""
    tr = walk(
        np.asarray(pts, dtype=float),
        BOT,
        unit_m=UT2004_UNIT_M,
        dt_ms=dt_ms,
        jitter_ms=jitter_ms,
        seed=seed,
        walk_speed=440.0,
    )
    return tr, np.hypot(tr.v[:, 0], tr.v[:, 1])


def test_yaw_rate_is_the_pawns() -> None:
    # Pawn.uc RotationRate=(Pitch=4096,Yaw=20000,Roll=3072); 65536 rotation units a turn
    assert math.isclose(pawn_yaw_rate_deg_s(), 109.86328125)


def test_straight_accelerates_at_accel_rate_to_ground_speed() -> None:
    tr, speed = follow([[0, 0, 0], [5000, 0, 0]])
    assert np.array_equal(np.diff(tr.t_ms[:8]), [50] * 7)  # a sample every tick
    expected = [min(440.0, 2048.0 * TICK * k) for k in range(8)]  # 102.4 uu/s a tick
    # the logged velocity is the move of a single-precision Location over the tick
    assert np.allclose(speed[:8], expected, atol=0.03)
    assert np.allclose(speed[5:-1], 440.0, atol=0.03)
    assert np.allclose(tr.v[:, 1], 0.0) and np.allclose(tr.xyz[:, 1], 0.0)
    # the distance covered is the integral of that speed, tick by tick
    assert math.isclose(tr.xyz[6, 0], TICK * sum(expected[1:7]), abs_tol=0.02)
    assert np.allclose(tr.xyz[-1], [5000, 0, 0], atol=0.01)


def test_corner_turned_at_no_more_than_the_yaw_rate() -> None:
    tr, speed = follow([[0, 0, 0], [3000, 0, 0], [3000, 3000, 0]])
    assert tr.yaw is not None
    yaw = np.unwrap(np.radians(tr.yaw.astype(float) * 45.0 / 8192.0))
    dt = np.diff(tr.t_ms) / 1000.0
    step = np.abs(np.diff(yaw))
    rate = math.radians(pawn_yaw_rate_deg_s())
    one_unit = 2 * math.pi / 65536  # the yaw is logged in whole rotation units
    assert (step <= rate * dt + one_unit).all()
    turning = np.flatnonzero(step > one_unit)
    assert len(turning) > 0
    # the 90° turn takes at least 90° / 109.86 °/s
    took = (tr.t_ms[turning[-1] + 1] - tr.t_ms[turning[0]]) / 1000.0
    assert took >= math.pi / 2 / rate - TICK
    # facing the destination from the cut corner: 90° less atan(cut / 3000 uu)
    assert math.pi / 2 - math.atan(80 / 3000) <= yaw[-1] - yaw[0] <= math.pi / 2
    # the velocity changes by no more than calcVelocity allows in a tick:
    # friction·dt·|V − â|V|| <= 2·friction·dt·|V|, plus AccelRate·dt
    dv = np.linalg.norm(np.diff(tr.v[:, :2], axis=0), axis=1)
    assert (dv <= 2 * 8.0 * TICK * 440.0 + 2048.0 * TICK + 0.1).all()
    assert speed.max() <= 440.0 + 0.05


def test_trace_stays_within_the_switching_distance_of_the_route() -> None:
    rng = np.random.default_rng(0)
    worst = 0.0
    for k in range(60):
        n = int(rng.integers(3, 12))
        legs = rng.uniform(-1, 1, (n, 2)) * rng.uniform(50, 1500, (n, 1))
        pts = np.column_stack([np.cumsum(legs, axis=0), np.zeros(n)])
        tr, _ = follow(pts, dt_ms=250, seed=k)
        worst = max(worst, float(distance_to_polyline(tr.xyz, pts).max()))
        assert np.allclose(tr.xyz[-1], pts[-1], atol=0.01)
        assert (np.diff(tr.t_ms) > 0).all()
    assert 0 < worst <= BOT.switch_distance_uu


def test_corner_cut_before_the_navpoint() -> None:
    # Pogamut switches to the next navpoint within 80 uu: the trace never reaches the corner
    tr, _ = follow([[0, 0, 0], [3000, 0, 0], [3000, 3000, 0]], dt_ms=250)
    corner = np.hypot(tr.xyz[:, 0] - 3000, tr.xyz[:, 1]).min()
    assert corner > 10.0


def test_seeded_and_reproducible() -> None:
    pts = [[0, 0, 0], [2000, 100, 0], [2500, 2000, 50], [0, 2500, 0]]
    a, _ = follow(pts, dt_ms=250, jitter_ms=20, seed=4)
    b, _ = follow(pts, dt_ms=250, jitter_ms=20, seed=4)
    c, _ = follow(pts, dt_ms=250, jitter_ms=20, seed=5)
    assert np.array_equal(a.t_ms, b.t_ms) and np.array_equal(a.xyz, b.xyz)
    assert np.array_equal(a.v, b.v) and a.yaw is not None and b.yaw is not None
    assert np.array_equal(a.yaw, b.yaw)
    assert not np.array_equal(a.t_ms, c.t_ms)


def test_units_follow_the_terrain() -> None:
    pts = np.array([[0, 0, 0], [2000, 0, 0], [2000, 1500, 0]], dtype=float)
    uu, _ = follow(pts, dt_ms=250)
    metres = walk(
        pts * UT2004_UNIT_M,
        BOT.model_copy(update={"log_decimals": 6}),
        unit_m=1.0,
        dt_ms=250,
        walk_speed=440.0 * UT2004_UNIT_M,
    )
    assert np.array_equal(uu.t_ms, metres.t_ms)
    assert np.allclose(metres.xyz / UT2004_UNIT_M, uu.xyz, atol=0.02)


def test_cost_is_bounded() -> None:
    with pytest.raises(InvalidInput, match="engine ticks"):
        follow([[0, 0, 0], [1e9, 0, 0]])


def test_logged_velocity_is_the_single_precision_move() -> None:
    # a straight 8,000-12,000 uu from the origin: Location's spacing is 2^-10 uu there
    tr, _ = follow([[9000, 9000, 0], [12000, 11000, 0]], dt_ms=250)
    heading = np.degrees(np.arctan2(tr.v[2:-1, 1], tr.v[2:-1, 0]))
    true = math.degrees(math.atan2(2000, 3000))
    ulp = 2.0**-10
    # per component at most one spacing over the tick, plus the log's 0.005 rounding
    bound = math.degrees((math.sqrt(2) * ulp / TICK + 0.005 * math.sqrt(2)) / 440.0)
    assert np.abs(heading - true).max() <= bound
    assert np.allclose(tr.v[:, 2], 0.0)  # physWalking: Velocity.Z = 0
