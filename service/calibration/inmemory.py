"""Following and measuring in memory: a planned polyline becomes a `Trace`, a trace its
metrics, without a database round trip. The two seams of a calibration evaluation:

- a *walker* turns a polyline into a trace (`RouteWalker`: the walker and sensor models of
  docs/locomotion.md, sample for sample what `service.follow.follow_run` stores;
  `constant_walker()` is the dissertation's bot, constant speed and instant turns);
- a `Measurer` preprocesses a trace with a measurement profile (`raw` leaves it as
  recorded; `gps` removes stops, smooths and resamples) and computes its metrics in numpy
  with the definitions of sql/30_metrics.sql (`service.measure`).

Human walks and generated runs go through the same `Measurer`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
import psycopg

from service.db import end_read
from service.locomotion import LocomotionParams
from service.measure.metrics import batch_metrics, row_of
from service.measure.preprocess import apply_profile
from service.measure.profiles import BUILTIN, RAW
from service.measure.spec import MeasurementSpec
from service.measure.trace import Trace
from service.sensor import SensorParams

if TYPE_CHECKING:
    from service.follow import FollowParams

XYZ = tuple[float, float, float]
Ends = tuple[XYZ, XYZ]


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
        from service.follow import walk_route

        req = self.params(seed)
        trace, _, _ = walk_route(
            path, self.locomotion, self.sensor, req, terrain.unit_m, terrain.walk_speed
        )
        return trace

    def params(self, seed: int) -> FollowParams:
        """The follow parameters of a walk with `seed` (as `iia follow` takes them)."""
        from service.follow import FollowParams

        return FollowParams.model_construct(
            speed=None,
            smooth_radius=0.0,
            profile=None,
            dt_ms=self.dt_ms,
            jitter_ms=self.jitter_ms,
            seed=seed,
            locomotion=self.locomotion,
            sensor=self.sensor,
        )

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
        if "wander_sd_m" in loco:
            # the wander's bound moves with its SD, as `iia fit locomotion` sets it
            from service.locomotion_fit import WANDER_BOUND

            loco["wander_max_m"] = WANDER_BOUND * loco["wander_sd_m"]
        sensor = self.sensor
        if sens:
            sensor = SensorParams.model_validate(
                {**(sensor or SensorParams()).model_dump(), **sens}
            )
        locomotion = LocomotionParams.model_validate({**self.locomotion.model_dump(), **loco})
        return replace(self, locomotion=locomotion, sensor=sensor)


def constant_walker(dt_ms: int = 250) -> RouteWalker:
    """The dissertation's follower (constant speed, a sample every `dt_ms`)."""
    return RouteWalker(CONSTANT, None, dt_ms)


@dataclass(frozen=True)
class Measurer:
    """How traces are measured: a measurement profile (`service.measure`; `raw` leaves a
    trace as recorded) and its metric thresholds, with the numpy metrics that equal the SQL
    (`service.measure.metrics`)."""

    name: str = RAW
    spec: MeasurementSpec = field(default_factory=lambda: BUILTIN[RAW])

    def __call__(self, trace: Trace, sl_from: Ends | None, unit_m: float) -> dict[str, Any]:
        """The metrics of one trace (`sl_from`: the straight line's ends, terrain units;
        None: the first and last sample of the preprocessed trace)."""
        return self.batch([trace], [sl_from], unit_m)[0]

    def batch(
        self, traces: Sequence[Trace], sl_from: Sequence[Ends | None], unit_m: float
    ) -> list[dict[str, Any]]:
        """The metrics of many traces of one terrain at once (vectorised)."""
        pre = [apply_profile(self.spec, t, unit_m) for t in traces]
        m = self.spec.metrics
        cols = batch_metrics(
            pre,
            sl_from=[None if e is None else (np.asarray(e[0]), np.asarray(e[1])) for e in sl_from],
            v_min=m.v_min_mps / unit_m,
            ccd_jitter_deg=m.ccd_jitter_deg,
            hrl_jitter_deg=m.hrl_jitter_deg,
        )
        return [row_of(cols, i) for i in range(len(pre))]


def measurer(conn: psycopg.Connection, name: str) -> Measurer:
    """The `Measurer` of measurement profile `name` (built in or stored; NotFound)."""
    from service.measure.profiles import get_measurement

    spec = get_measurement(conn, name)
    end_read(conn)
    return Measurer(name, spec)
