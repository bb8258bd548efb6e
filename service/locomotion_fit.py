"""Fit the walker (and the sensor) to human traces (docs/locomotion.md#fitting).

1. Direct estimates from the statistics of `service.walk_stats`: per-run speed (median moving
   speed) → mean and SD between runs; the speed's SD about it and its 1/e time; stops per km
   and the median and log-SD of their durations; the 90th percentile of the heading rate at
   corners; for clean traces the sideways wander (RMS offset from the simplified trace and
   its correlation distance); for sensor-recorded traces the interval, the outages and the
   position noise (second differences, `noise_fit`).
2. Correction by simulation (indirect inference): every run's simplified trace is walked
   again with the current parameters (its own speed, `replicates` times, fixed seeds) and
   recorded with the current sensor; the same statistics of those synthetic runs are
   compared with the humans', and each parameter is multiplied by human / synthetic (at most
   ×2 or ÷2 per round), `iterations` rounds. What smoothing, noise, stop detection and
   corners do to each statistic is thereby undone, as far as the statistic still responds.

A statistic with nothing to measure (no stops, one run, a wander hidden in sensor noise)
keeps the parameter's default, and the report says so.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import psycopg

from service.errors import InvalidInput, NotFound
from service.locomotion import LocomotionParams, walk
from service.measure.trace import Trace, load_traces
from service.profiles import check_name, save_walk
from service.sensor import SensorParams, sense
from service.sensor_stats import noise_of, noise_variances, sampling_stats
from service.terrains import terrain_id
from service.walk_stats import (
    SMOOTH_S,
    Statistics,
    in_metres,
    route_of,
    sensor_recorded,
    statistics,
)

#: The most runs and samples a fit reads (a larger category is subsampled evenly).
MAX_RUNS = 400
MAX_SAMPLES = 2_000_000
#: Each parameter's effect on its statistic is probed by multiplying it by SENSITIVITY_STEP;
#: below MIN_ELASTICITY (d log statistic / d log parameter) it is not identifiable.
SENSITIVITY_STEP = 1.5
MIN_ELASTICITY = 0.35
#: A correction round changes a parameter by at most MAX_STEP, by (human / synthetic)
#: ** (DAMPING / elasticity), the power at most MAX_POWER.
MAX_STEP = 2.0
DAMPING = 0.8
MAX_POWER = 1.0
#: The fitted bound of the wander, in SDs of it.
WANDER_BOUND = 3.0


class _Simulator:
    """Walks every run's simplified route again (its own speed, fixed seeds) and measures."""

    def __init__(
        self, runs: Sequence[Trace], sensed: bool, noise_sd: float, seed: int, replicates: int
    ) -> None:
        self.sensed = sensed
        self.routes = [route_of(t, sensed, noise_sd) for t in runs]
        gaps = np.concatenate([np.diff(t.t_ms) for t in runs])
        self.dt_ms = 250 if sensed else max(1, int(round(float(np.median(gaps)))))
        self.jobs = [
            (i, seed * 1_000_003 + i * 101 + r)
            for i, route in enumerate(self.routes)
            if route is not None
            for r in range(replicates)
        ]

    def run(
        self, loco: dict[str, Any], sensor: dict[str, Any] | None, speeds: np.ndarray
    ) -> Statistics:
        p = LocomotionParams.model_validate({**loco, "speed_sd_m_s": 0.0})
        s = SensorParams.model_validate(sensor) if sensor is not None else None
        sims = []
        for i, k in self.jobs:
            route = self.routes[i]
            assert route is not None
            one = p.model_copy(update={"speed_m_s": float(speeds[i])})
            tr = walk(route, one, unit_m=1.0, dt_ms=self.dt_ms, seed=k)
            sims.append(sense(tr, s, unit_m=1.0, seed=k) if s is not None else tr)
        return statistics(sims, self.sensed)

    def per_run(self, st: Statistics) -> np.ndarray:
        """The mean simulated speed of each run (NaN for runs not simulated)."""
        owner = np.asarray([i for i, _ in self.jobs], dtype=int)
        ok = ~np.isnan(st.run_speed)
        n = np.bincount(owner[ok], minlength=len(self.routes))
        total = np.bincount(owner[ok], weights=st.run_speed[ok], minlength=len(self.routes))
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(n > 0, total / n, np.nan)


@dataclass
class LocomotionFit:
    """The fitted walker and sensor, and what each value was fitted from."""

    locomotion: LocomotionParams
    sensor: SensorParams | None
    report: dict[str, Any] = field(default_factory=dict)


_WALKER = (
    "speed_var_m_s",
    "speed_tau_s",
    "pause_per_km",
    "pause_median_s",
    "pause_sigma",
    "turn_rate_deg_s",
    "wander_sd_m",
    "wander_tau_s",
)
_SENSOR = ("noise_sd_m", "noise_tau_s", "noise_z_sd_m")


def _bounded(model: type[LocomotionParams] | type[SensorParams], name: str, value: float) -> float:
    """`value` clipped into the field's bounds."""
    lo, hi = -math.inf, math.inf
    for m in model.model_fields[name].metadata:
        if hasattr(m, "ge"):
            lo = max(lo, float(m.ge))
        if hasattr(m, "gt"):
            lo = max(lo, math.nextafter(float(m.gt), math.inf))
        if hasattr(m, "le"):
            hi = min(hi, float(m.le))
        if hasattr(m, "lt"):
            hi = min(hi, math.nextafter(float(m.lt), -math.inf))
    return float(min(max(value, lo), hi))


class _Fit:
    """The state of one fit: parameter values (as dicts), what is fitted, the notes."""

    def __init__(self, human: Statistics, sensed: bool, runs: Sequence[Trace]) -> None:
        self.human = human
        self.notes: dict[str, str] = {}
        self.fitted: list[str] = []
        self.elasticity: dict[str, float] = {}
        self.history: list[dict[str, float]] = []
        self.speeds = np.asarray(human.run_speed)
        self.good = ~np.isnan(self.speeds)
        self.run_speed = np.where(self.good, self.speeds, np.nanmean(self.speeds))
        self.loco: dict[str, Any] = {"model": "human"}
        self._speeds_to_loco()
        if self.good.sum() < 2:
            self.notes["speed_sd_m_s"] = "kept the default: one run has no spread between runs"
        if sensed:
            self.notes["rest_at_ends"] = "kept the default: the ends of a GPS log are noise"
        else:
            self.loco["rest_at_ends"] = bool(human.walk.start_speed < 0.3)
        for name in _WALKER:
            self._start(name, self.loco, LocomotionParams, sensed)
        self.sensor: dict[str, Any] | None = None
        if sensed:
            sampling = sampling_stats(runs)
            self.sensor = {
                "interval_ms": int(round(sampling["interval_ms"])),
                "dropout_rate": min(sampling["dropout_rate"], 0.95),
                "velocity": "fixes",
            }
            if not math.isnan(sampling["dropout_mean_s"]):
                self.sensor["dropout_mean_s"] = max(sampling["dropout_mean_s"], 1e-3)
            for name in _SENSOR:
                self._start(name, self.sensor, SensorParams, sensed)

    def _start(
        self,
        name: str,
        store: dict[str, Any],
        model: type[LocomotionParams] | type[SensorParams],
        sensed: bool,
    ) -> None:
        """The direct estimate of `name`, or a note why there is none."""
        value = self.human.values.get(name, math.nan)
        stops = self.human.walk.pause_count
        if name.startswith("wander") and sensed:
            self.notes[name] = "kept the default: a sideways wander is hidden by the sensor noise"
        elif name == "pause_per_km" and stops == 0:
            store[name] = 0.0
            self.notes[name] = "no stops found: no pauses"
        elif name.startswith("pause_") and name != "pause_per_km" and stops < 3:
            self.notes[name] = f"kept the default: {stops} stop(s) found"
        elif math.isnan(value):
            self.notes[name] = "kept the default: nothing to measure"
        elif value == 0:
            store[name] = 0.0
            self.notes[name] = "measured as 0"
        else:
            store[name] = _bounded(model, name, value)
            self.fitted.append(name)

    def _speeds_to_loco(self) -> None:
        self.loco["speed_m_s"] = float(np.mean(self.run_speed[self.good]))
        if self.good.sum() >= 2:
            self.loco["speed_sd_m_s"] = float(np.std(self.run_speed[self.good], ddof=1))

    def _store(
        self, name: str
    ) -> tuple[dict[str, Any], type[LocomotionParams] | type[SensorParams]]:
        if name in _SENSOR:
            assert self.sensor is not None
            return self.sensor, SensorParams
        return self.loco, LocomotionParams

    def probe(self, sim: _Simulator, names: Sequence[str]) -> Statistics:
        """Measure each parameter's elasticity (its statistic's response to ×SENSITIVITY_STEP);
        drop those that do not respond. The statistics at the current values."""
        base = sim.run(self.loco, self.sensor, self.run_speed)
        for name in names:
            store, _ = self._store(name)
            bumped = dict(store, **{name: store[name] * SENSITIVITY_STEP})
            loco, sensor = (bumped, self.sensor) if store is self.loco else (self.loco, bumped)
            a0 = base.values.get(name, math.nan)
            a1 = sim.run(loco, sensor, self.run_speed).values.get(name, math.nan)
            e = math.log(a1 / a0) / math.log(SENSITIVITY_STEP) if a0 > 0 and a1 > 0 else math.nan
            if abs(e) >= MIN_ELASTICITY:
                self.elasticity[name] = e
                continue
            self.fitted.remove(name)
            del store[name]
            self.notes[name] = (
                "kept the default: not identifiable from these traces (its statistic moves"
                f" {0.0 if math.isnan(e) else e:.2f}× as much as the parameter)"
            )
        return base

    def correct_noise(self, sim: _Simulator, rounds: int) -> None:
        """Remove from the humans' second-difference variances what the walker's own motion
        adds to them (measured on the simulated walks: their variances minus those of their
        noise alone), and refit σ and τ to the rest; `rounds` times."""
        s, h = self.sensor, self.human
        if s is None or h.lags is None or "noise_sd_m" not in self.fitted:
            return
        for _ in range(rounds):
            sd0 = s["noise_sd_m"]
            tau0 = s.get("noise_tau_s", SensorParams().noise_tau_s)
            st = sim.run(self.loco, s, self.run_speed)
            assert st.lags is not None
            motion = st.lags - noise_variances(sd0, tau0, h.dt)
            sd, tau = noise_of(np.maximum(h.lags - motion, 0.05 * h.lags), h.dt)
            if math.isnan(sd) or math.isnan(tau):
                break
            s["noise_sd_m"] = _bounded(SensorParams, "noise_sd_m", sd)
            if "noise_tau_s" in self.fitted:
                s["noise_tau_s"] = _bounded(SensorParams, "noise_tau_s", tau)
            self.history.append(
                {"noise_sd_m": round(sd / sd0, 4), "noise_tau_s": round(tau / tau0, 4)}
            )

    def correct(
        self, sim: _Simulator, names: Sequence[str], rounds: int, first: Statistics | None
    ) -> None:
        """`rounds` damped multiplicative corrections of `names` (and of the run speeds when
        walker parameters are corrected) towards the human statistics."""
        for r in range(rounds):
            if r or first is None:
                current = sim.run(self.loco, self.sensor, self.run_speed)
            else:
                current = first
            ratio: dict[str, float] = {}
            for name in (n for n in names if n in self.fitted):
                target, got = self.human.values[name], current.values.get(name, math.nan)
                power = min(MAX_POWER, DAMPING / self.elasticity[name])
                f = (target / got) ** power if got > 0 and target > 0 else 1.0
                ratio[name] = min(MAX_STEP, max(1 / MAX_STEP, f))
                store, model = self._store(name)
                store[name] = _bounded(model, name, store[name] * ratio[name])
            if any(n in _WALKER for n in names):
                got_speed = sim.per_run(current)
                bad = np.isnan(got_speed) | ~self.good
                ok = np.where(bad, 1.0, got_speed)
                self.run_speed = self.run_speed * np.where(
                    bad, 1.0, np.clip(self.speeds / ok, 0.5, 2)
                )
                self._speeds_to_loco()
            self.history.append({k: round(v, 4) for k, v in ratio.items()})


def fit_locomotion(
    traces: Sequence[Trace],
    unit_m: float,
    *,
    seed: int = 0,
    rounds: int = 3,
    replicates: int = 2,
) -> LocomotionFit:
    """Fit LocomotionParams (and SensorParams for GPS-like traces) to `traces` (terrain
    units); see the module docstring. Same traces and seed, same fit."""
    runs = [in_metres(t, unit_m) for t in traces if len(t) >= 5]
    if len(runs) > MAX_RUNS:
        runs = [runs[i] for i in np.linspace(0, len(runs) - 1, MAX_RUNS).astype(int)]
    while sum(len(t) for t in runs) > MAX_SAMPLES and len(runs) > 1:
        runs = runs[::2]
    if not runs:
        raise InvalidInput("no run has 5 or more samples to fit a walker to", field="category")
    sensed = sensor_recorded(runs)
    human = statistics(runs, sensed)
    if not human.walk.runs:
        raise InvalidInput("no run has a stretch of walking to fit a walker to", field="category")
    fit = _Fit(human, sensed, runs)
    noise = fit.sensor.get("noise_sd_m", 0.0) if fit.sensor is not None else 0.0
    sim = _Simulator(runs, sensed, noise, seed, replicates)
    # the sensor's noise and the walker in turn: each one's estimate depends on the other
    fit.correct_noise(sim, 1)
    todo = [n for n in _WALKER if n in fit.fitted]
    first: Statistics | None = fit.probe(sim, todo)
    for r in range(rounds):
        if r:
            fit.correct_noise(sim, 1)
            first = None
        fit.correct(sim, todo, 1, first)
    # a parameter whose statistic no longer responds where it ended up is not identifiable
    # there either (a speed variation swamped by the noise, say): back to its default
    fit.probe(sim, [n for n in todo if n in fit.fitted])
    if "wander_sd_m" in fit.fitted:
        fit.loco["wander_max_m"] = _bounded(
            LocomotionParams, "wander_max_m", WANDER_BOUND * fit.loco["wander_sd_m"]
        )
    good = int(fit.good.sum())
    report = {
        "runs": len(runs),
        "samples": int(sum(len(t) for t in runs)),
        "sensor_recorded": sensed,
        "km": round(human.walk.km, 3),
        "stops": human.walk.pause_count,
        "speed_runs": good,
        "fitted": sorted(fit.fitted + ["speed_m_s"] + (["speed_sd_m_s"] if good >= 2 else [])),
        "kept": fit.notes,
        "statistics": {
            k: (None if math.isnan(v) else round(v, 6)) for k, v in human.values.items()
        },
        "elasticities": {k: round(v, 3) for k, v in fit.elasticity.items()},
        "corrections": fit.history,
        "smooth_s": SMOOTH_S if sensed else None,
    }
    return LocomotionFit(
        LocomotionParams.model_validate(fit.loco),
        SensorParams.model_validate(fit.sensor) if fit.sensor is not None else None,
        report,
    )


def fit_category(
    conn: psycopg.Connection, terrain: str, category: str, profile: str, *, seed: int = 0
) -> dict[str, Any]:
    """Fit the walker to the traces of `category`'s runs on `terrain` and store it in
    parameter profile `profile` (created for the terrain if missing; its IIA* parameters
    kept); the caller commits. The stored profile's walk and the fit report."""
    check_name(profile)
    tid = terrain_id(conn, terrain)
    unit_m = conn.execute("SELECT unit_m FROM iia.terrain WHERE id = %s", (tid,)).fetchone()
    ids = [
        int(r[0])
        for r in conn.execute(
            "SELECT r.id FROM iia.run r WHERE r.terrain_id = %s AND r.category = %s"
            " AND EXISTS (SELECT 1 FROM iia.observation o WHERE o.run_id = r.id) ORDER BY r.id",
            (tid, category),
        )
    ]
    if not ids:
        raise NotFound(
            f"terrain {terrain!r} has no runs of category {category!r} with observations",
            field="human_category",
        )
    if len(ids) > MAX_RUNS:
        ids = [ids[i] for i in np.linspace(0, len(ids) - 1, MAX_RUNS).astype(int)]
    assert unit_m is not None
    traces = load_traces(conn, ids)
    fit = fit_locomotion([traces[i] for i in ids if i in traces], float(unit_m[0]), seed=seed)
    report = {"terrain": terrain, "category": category, "seed": seed, **fit.report}
    stored = save_walk(conn, profile, terrain, fit.locomotion, fit.sensor, report)
    return {
        "profile": profile,
        "locomotion": stored["locomotion"],
        "sensor": stored["sensor"],
        "fit": report,
    }
