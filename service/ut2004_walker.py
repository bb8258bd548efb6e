"""The UT2004 bot of `service.locomotion` (model ``ut2004``; docs/locomotion.md, "The UT2004
bot"): a Pogamut bot following a planned route in the Unreal engine, simulated tick by tick.

Every number is the engine's or the dissertation's (docs/algorithm.md §6 gives the sources):

* **Engine tick** (`tick_hz`, default 20 Hz: an Unreal server's NetServerMaxTickRate). Per
  tick the pawn's controller accelerates it towards its move target at AccelRate
  (Pawn.uc: 2048 uu/s²) in the horizontal plane, and the walking physics update the
  velocity as Unreal's ``APawn::calcVelocity`` does with the volume's GroundFriction
  (PhysicsVolume.uc: 8): ``V -= (V − â·|V|)·dt·friction``, ``V += A·dt``, ``|V|`` capped at
  GroundSpeed (xPawn.uc: 440 uu/s). The velocity therefore turns towards a new target over a
  few ticks instead of at once; on a straight it reaches 440 uu/s in 440 / 2048 s.
* **Yaw**: the pawn rotates towards its focus (the move target) at RotationRate.Yaw
  (Pawn.uc: 20000 rotation units/s, 65536 per turn: 109.86°/s; neither UnrealPawn.uc nor
  xPawn.uc overrides the yaw). The yaw does not steer the velocity (Pawn.MaxRotation is 0:
  "ignored if 0"), so the velocity heading turns faster than the yaw.
* **Path following** (Pogamut, Appendix B: ``GameMapSettings.switchingDistance = 80``): at
  every synchronous batch (the logger's sample times) the bot moves its target to the next
  navpoint once it is within 80 uu of the current one, so corners are cut before they are
  reached. When the pawn gets within its CollisionRadius (xPawn.uc: 25 uu) of a target
  before that, the engine's move has ended and the pawn brakes (``calcVelocity``'s braking:
  ``V -= 2·V·dt·friction``) until the next batch gives it the next navpoint.
* **The log** (§5.2, Table 5.1): a sample at every batch, every `dt_ms` ± the given jitter,
  holding the state of the last engine tick before it, positions and velocities rounded to
  `log_decimals` (two in Table 5.1).
* **The logged velocity** is the engine's: physWalking ends every tick with "make velocity
  reflect actual move", ``Velocity = (Location − OldLocation) / dt`` and ``Velocity.Z = 0``,
  and Location is single precision, so the logged heading is off the ideal by the rounding
  of the position (up to about 0.003° at 8,000 uu from the origin and 20 Hz). With ticks of
  equal length the move settles on a fixed point on a straight; the wobble of Table 5.1's
  consecutive velocities ((364.52, −246.42), (364.53, −246.41): 0.0025°) needs ticks of
  varying length, which the model does not draw.

Deterministic for a seed (the seed draws the sampling jitter); the cost is one loop step
per engine tick, bounded by `MAX_TICKS`, and the memory one state per logged sample.
"""

from __future__ import annotations

import math

import numpy as np

from service.errors import InvalidInput
from service.locomotion import LocomotionParams, sample_times, yaw_units
from service.measure.trace import Trace
from service.route_geometry import drop_repeats
from service.units import UT2004_UNIT_M

#: The pawn's default yaw rotation rate (Pawn.uc RotationRate.Yaw), rotation units per second.
PAWN_YAW_RATE_UNITS_S = 20000.0
#: The most engine ticks one walk may take (a day and a half at 20 Hz).
MAX_TICKS = 2_500_000
#: The walk may take at most this many times the time of the route at full speed (plus a
#: minute) before it is refused: a pawn that orbits a target never ends otherwise.
SLACK = 4.0
#: Braking stops below this speed (calcVelocity: |V|² < 100 uu²/s²).
STOP_SPEED_UU_S = 10.0


def pawn_yaw_rate_deg_s() -> float:
    """RotationRate.Yaw in degrees per second (20000 × 360 / 65536 = 109.86)."""
    return PAWN_YAW_RATE_UNITS_S * 360.0 / 65536.0


def walk_ut2004(
    polyline: np.ndarray,
    p: LocomotionParams,
    speed: float,
    unit_m: float,
    dt_ms: int,
    jitter_ms: float,
    seed: int,
) -> Trace:
    """The bot's walk along `polyline` (n × 3, terrain units) at GroundSpeed `speed`
    (terrain units/s); see the module docstring."""
    pts = drop_repeats(np.asarray(polyline, dtype=float))
    if len(pts) < 2:
        raise InvalidInput("the route has zero length")
    k = UT2004_UNIT_M / unit_m  # terrain units per uu
    accel = p.accel_uu_s2 * k
    switch = p.switch_distance_uu * k
    reach = p.reach_uu * k
    friction = p.ground_friction
    dt = 1.0 / p.tick_hz
    rate = math.radians(p.yaw_rate_deg_s if p.yaw_rate_deg_s is not None else pawn_yaw_rate_deg_s())
    length = float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum())
    budget_s = SLACK * (length / speed + speed / accel * len(pts)) + 60.0
    if budget_s * p.tick_hz > MAX_TICKS:
        raise InvalidInput(
            f"following this route ({length:.0f} units at {speed:g} units/s) would take more"
            f" than {MAX_TICKS:,} engine ticks at {p.tick_hz:g} Hz; lower tick_hz",
            field="locomotion.tick_hz",
        )
    times = sample_times(budget_s * 1000.0, dt_ms, jitter_ms, np.random.default_rng(seed))
    if times is None:
        raise InvalidInput(f"too many samples at dt_ms = {dt_ms}", field="dt_ms")
    # a batch (a Pogamut check and a log sample) at the first tick at or after each sample time
    batch_tick = np.ceil(times / 1000.0 * p.tick_hz - 1e-9).astype(np.int64)

    x, y, z = (float(np.float32(v / k)) * k for v in pts[0])
    vx = vy = 0.0
    j, last = 1, len(pts) - 1
    yaw = math.atan2(pts[1, 1] - y, pts[1, 0] - x)
    braking = False
    # the logged states: one per batch (batch 0 is the start), then the end
    states = [(x, y, z, 0.0, 0.0, 0.0, yaw)]
    b = 1  # the next batch
    tick = 0
    max_ticks = int(budget_s * p.tick_hz)
    while True:
        tick += 1
        if tick > max_ticks:
            raise InvalidInput(
                f"the UT2004 bot did not reach the destination within {budget_s:.0f} s",
                field="locomotion",
            )
        tx, ty = float(pts[j, 0]), float(pts[j, 1])
        dx, dy = tx - x, ty - y
        dist = math.hypot(dx, dy)
        if braking:
            vx -= 2.0 * vx * dt * friction
            vy -= 2.0 * vy * dt * friction
            if vx * vx + vy * vy < (STOP_SPEED_UU_S * k) ** 2:
                vx = vy = 0.0
        elif dist > 0:
            ux, uy = dx / dist, dy / dist
            vs = math.hypot(vx, vy)
            vx -= (vx - ux * vs) * dt * friction
            vy -= (vy - uy * vs) * dt * friction
            vx += accel * ux * dt
            vy += accel * uy * dt
            vs = math.hypot(vx, vy)
            if vs > speed:
                vx, vy = vx / vs * speed, vy / vs * speed
        # the engine's Location is single precision (in uu) ...
        nx = float(np.float32((x + vx * dt) / k)) * k
        ny = float(np.float32((y + vy * dt) / k)) * k
        # the target is reached when this tick's move passes within `reach` of it
        sx, sy = nx - x, ny - y
        seg2 = sx * sx + sy * sy
        f = 0.0 if seg2 == 0 else min(1.0, max(0.0, (dx * sx + dy * sy) / seg2))
        arrived = not braking and math.hypot(x + f * sx - tx, y + f * sy - ty) <= reach
        # ... and physWalking makes the velocity reflect the actual move (Velocity.Z = 0)
        vx, vy = (nx - x) / dt, (ny - y) / dt
        x, y = nx, ny
        z = _z_on_leg(pts, j, x, y)
        want = math.atan2(ty - y, tx - x) if dist > 0 else yaw
        turn = (want - yaw + math.pi) % (2 * math.pi) - math.pi
        yaw += max(-rate * dt, min(rate * dt, turn))
        if arrived and j == last:
            x, y, z = tx, ty, float(pts[j, 2])
            states.append((x, y, z, vx, vy, 0.0, yaw))
            break
        if arrived:
            braking = True
        while b < len(batch_tick) and batch_tick[b] <= tick:
            b += 1
            states.append((x, y, z, vx, vy, 0.0, yaw))
            near = math.hypot(float(pts[j, 0]) - x, float(pts[j, 1]) - y) < switch
            if j < last and (near or braking):
                j += 1
                braking = False
    end_ms = math.ceil(tick * dt * 1000.0)
    return _log(np.asarray(states), times[: len(states) - 1], end_ms, k, p.log_decimals)


def _z_on_leg(pts: np.ndarray, j: int, x: float, y: float) -> float:
    """z of the point of leg j - 1 → j nearest (x, y) in the plane."""
    a, c = pts[j - 1], pts[j]
    ex, ey = float(c[0] - a[0]), float(c[1] - a[1])
    e2 = ex * ex + ey * ey
    f = 0.0 if e2 == 0 else min(1.0, max(0.0, ((x - a[0]) * ex + (y - a[1]) * ey) / e2))
    return float(a[2] + f * (c[2] - a[2]))


def _log(states: np.ndarray, times: np.ndarray, end_ms: int, k: float, decimals: int) -> Trace:
    """The logged samples: the state at every batch (`times`), then the end at `end_ms`."""
    t_ms = np.append(np.round(times), float(end_ms))
    for i in range(1, len(t_ms)):  # strictly increasing, as the log's time stamps are
        t_ms[i] = max(t_ms[i], t_ms[i - 1] + 1)
    # rounded in uu as the engine's messages print them
    pos = np.round(states[:, 0:3] / k, decimals) * k
    vel = np.round(states[:, 3:6] / k, decimals) * k
    return Trace(t_ms.astype(np.int64), pos, vel, yaw_units(states[:, 6]))
