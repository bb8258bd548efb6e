"""Following and measuring in memory: a planned polyline becomes a `Trace`, a trace its
metrics, without a database round trip. The two seams of a calibration evaluation:

- a *walker* turns a polyline into a trace (`RouteWalker`: the walker and sensor models of
  docs/locomotion.md, sample for sample what `service.follow.follow_run` stores;
  `constant_walker()` is the dissertation's bot, constant speed and instant turns);
- a `Measurer` preprocesses a trace (a measurement profile; `raw` leaves it as recorded)
  and computes its metrics with the definitions of sql/30_metrics.sql.

Human walks and generated runs go through the same `Measurer`.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any, Protocol

import numpy as np

from service.locomotion import LocomotionParams
from service.measure.trace import Trace
from service.sensor import SensorParams
from service.terrains import UT2004_UNIT_M

XYZ = tuple[float, float, float]

#: The dissertation's v_min, 1 UT2004 unit per second, in metres per second.
V_MIN_M_S = UT2004_UNIT_M


@dataclass(frozen=True)
class TerrainUnits:
    """What a walker needs of the terrain it walks on."""

    unit_m: float
    walk_speed: float  # units per second


class Walker(Protocol):
    """Turns a planned polyline (n × 3, terrain units) into a trace, seeded."""

    def __call__(self, path: np.ndarray, terrain: TerrainUnits, seed: int) -> Trace: ...

    def describe(self) -> dict[str, Any]: ...


#: The dissertation's bot: constant speed, instant turns.
CONSTANT = LocomotionParams(model="constant")


@dataclass(frozen=True)
class RouteWalker:
    """Walks a polyline as `service.follow.follow_run` does (`service.follow.walk_route`):
    the walker `locomotion` (constant: the dissertation's bot; human: speed, pauses, turn
    rate, wander), optionally recorded by `sensor`, a sample every `dt_ms` (± Gaussian
    `jitter_ms`). Same polyline and seed, the same trace as a stored follow."""

    locomotion: LocomotionParams = field(default_factory=lambda: CONSTANT)
    sensor: SensorParams | None = None
    dt_ms: int = 250
    jitter_ms: float = 0.0

    def __call__(self, path: np.ndarray, terrain: TerrainUnits, seed: int) -> Trace:
        from service.follow import FollowRequest, walk_route

        req = FollowRequest.model_construct(
            speed=None, dt_ms=self.dt_ms, jitter_ms=self.jitter_ms, smooth_radius=0.0, seed=seed
        )
        trace, _, _ = walk_route(
            path, self.locomotion, self.sensor, req, terrain.unit_m, terrain.walk_speed
        )
        return trace

    def describe(self) -> dict[str, Any]:
        return {
            "locomotion": self.locomotion.model_dump(),
            "sensor": None if self.sensor is None else self.sensor.model_dump(),
            "dt_ms": self.dt_ms,
            "jitter_ms": self.jitter_ms,
        }

    def with_values(self, values: dict[str, float]) -> RouteWalker:
        """This walker with fields replaced: keys `locomotion.<field>` or `sensor.<field>`."""
        loco: dict[str, Any] = {}
        sens: dict[str, Any] = {}
        for key, v in values.items():
            part, name = key.split(".", 1)
            (loco if part == "locomotion" else sens)[name] = v
        sensor = self.sensor
        if sens:
            sensor = (sensor or SensorParams()).model_copy(update=sens)
        return replace(self, locomotion=self.locomotion.model_copy(update=loco), sensor=sensor)


def constant_walker(dt_ms: int = 250) -> RouteWalker:
    """The dissertation's follower (constant speed, a sample every `dt_ms`)."""
    return RouteWalker(CONSTANT, None, dt_ms)


@dataclass(frozen=True)
class Measurer:
    """How a trace is measured: a measurement profile (`spec`; None: `raw`, the trace as
    recorded) and the metric thresholds (v_min in m/s, converted per terrain)."""

    name: str = "raw"
    spec: Any = None
    v_min_m_s: float = V_MIN_M_S
    ccd_jitter_deg: float = 0.0
    hrl_jitter_deg: float = 0.005

    def __call__(self, trace: Trace, sl_from: tuple[XYZ, XYZ], unit_m: float) -> dict[str, Any]:
        from service.calibration.interim_metrics import trace_metrics

        return trace_metrics(
            trace,
            sl_from=sl_from,
            v_min=self.v_min_m_s / unit_m,
            ccd_jitter_deg=self.ccd_jitter_deg,
            hrl_jitter_deg=self.hrl_jitter_deg,
        )
