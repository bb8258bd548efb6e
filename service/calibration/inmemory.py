"""Following and measuring in memory: a planned polyline becomes a `Trace`, a trace its
metrics, without a database round trip. The two seams of a calibration evaluation:

- a *walker* turns a polyline into a trace (`ConstantWalker`: the dissertation's follower
  of SPEC §5, constant speed and instant turns, sample for sample what
  `service.follow.follow_run` stores);
- a `Measurer` preprocesses a trace (a measurement profile; `raw` leaves it as recorded)
  and computes its metrics with the definitions of sql/30_metrics.sql.

Human walks and generated runs go through the same `Measurer`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from service.follow import sample_route, smooth_corners
from service.measure.trace import Trace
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


@dataclass(frozen=True)
class ConstantWalker:
    """The dissertation's follower: constant speed (m/s; None: the terrain's walking speed),
    a sample every `dt_ms` (± Gaussian `jitter_ms`), corners optionally rounded to arcs of
    `smooth_radius_m`."""

    speed_m_s: float | None = None
    dt_ms: int = 250
    jitter_ms: float = 0.0
    smooth_radius_m: float = 0.0

    def __call__(self, path: np.ndarray, terrain: TerrainUnits, seed: int) -> Trace:
        speed = terrain.walk_speed if self.speed_m_s is None else self.speed_m_s / terrain.unit_m
        p = smooth_corners(path, self.smooth_radius_m / terrain.unit_m)
        rows = sample_route(p, speed, self.dt_ms, self.jitter_ms, seed)
        a = np.asarray(rows, dtype=float)
        return Trace(a[:, 0].astype(np.int64), a[:, 1:4].copy(), a[:, 4:7].copy(), a[:, 7].copy())

    def describe(self) -> dict[str, Any]:
        return {"walker": "constant", **self.__dict__}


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
