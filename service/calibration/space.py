"""The searched parameters of a calibration, their bounds and their starting point.

Two stages (docs/calibration.md, "Search"): the *route* stage searches the IIA* parameters
(td, fov_deg, rl, inc, goal_weight, route_noise) with the walker fixed; the *walk* stage then searches the
walker's parameters with the best route parameters fixed, so its evaluations reuse the
cached plans and cost only walking and measuring. Distances are in terrain units, bounded
relative to the terrain's converted defaults d.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from service.calibration.inmemory import RouteWalker
from service.errors import InvalidInput
from service.planner.params import ResolvedParams

#: The IIA* parameters of the route stage, in the order of the optimiser's vector (and
#: `patience` after them when the start has patience on).
ROUTE_PARAMS: tuple[str, ...] = ("td", "fov_deg", "rl", "inc", "goal_weight", "route_noise")
#: Patience (× SL walked before heading for the destination) searched in this range.
PATIENCE_BOUNDS = (1.05, 6.0)
#: Route noise (the perceived costs' sigma, docs/algorithm.md#route-noise) searched in this
#: range: at 1 the median edge is perceived 1.96 × its cost.
ROUTE_NOISE_BOUNDS = (0.0, 1.0)


@dataclass(frozen=True)
class Dim:
    """One searched parameter: bounds and the value the search starts from."""

    name: str
    lower: float
    upper: float
    start: float

    def clip(self, v: float) -> float:
        return float(min(max(v, self.lower), self.upper))


def route_dims(
    defaults: ResolvedParams, start: ResolvedParams, only: Sequence[str] | None = None
) -> list[Dim]:
    """The route stage's parameters: bounds relative to the terrain's defaults `defaults`
    (td 0.25–12× — at the top the final A* starts at once on routes of up to about a
    kilometre on a metre terrain, the walker who knows the way —, rl 0.25–3×, inc 0–3×,
    fov_deg 20–180°, goal_weight 0–1, route_noise 0–1; patience 1.05–6 × SL when `start`
    has patience on, its mode kept), starting at `start`; `only`: just these of them (the
    others stay at `start`'s values)."""
    bounds = {
        "td": (0.25 * defaults.td, 12.0 * defaults.td),
        "fov_deg": (20.0, 180.0),
        "rl": (0.25 * defaults.rl, 3.0 * defaults.rl),
        "inc": (0.0, 3.0 * defaults.inc),
        "goal_weight": (0.0, 1.0),
        "patience": PATIENCE_BOUNDS,
        "route_noise": ROUTE_NOISE_BOUNDS,
    }
    names = list(ROUTE_PARAMS)
    if start.patience_mode != "off":
        names.append("patience")
    if only is not None:
        unknown = set(only) - set(names)
        if unknown:
            raise InvalidInput(
                f"cannot search {', '.join(sorted(unknown))}: the route stage searches"
                f" {', '.join(names)}",
                field="search",
            )
        names = [n for n in names if n in only]
    out = []
    for name in names:
        lo, hi = bounds[name]
        d = Dim(name, lo, hi, lo)
        out.append(replace(d, start=d.clip(float(getattr(start, name)))))
    return out


#: The walk stage's parameters and bounds (physical units): the human walker's turn rate,
#: sideways wander and pauses, and the sensor's position noise and its correlation time.
WALK_BOUNDS: dict[str, tuple[float, float]] = {
    "locomotion.turn_rate_deg_s": (20.0, 360.0),
    "locomotion.wander_sd_m": (0.0, 2.0),
    "locomotion.pause_per_km": (0.0, 10.0),
    "sensor.noise_sd_m": (0.0, 8.0),
    "sensor.noise_tau_s": (1.0, 60.0),
}


def walk_dims(walker: RouteWalker) -> list[Dim]:
    """The walk stage's parameters of `walker`, starting at its values: the human walker's
    (none for the constant bot) and its sensor's (none without a sensor)."""
    out = []
    for key, (lo, hi) in WALK_BOUNDS.items():
        part, name = key.split(".", 1)
        if part == "locomotion" and walker.locomotion.model != "human":
            continue
        if part == "sensor" and walker.sensor is None:
            continue
        model = walker.locomotion if part == "locomotion" else walker.sensor
        d = Dim(key, lo, hi, lo)
        out.append(replace(d, start=d.clip(float(getattr(model, name)))))
    return out


def walk_values(dims: Sequence[Dim], x: Sequence[float] | np.ndarray) -> dict[str, float]:
    """The walk stage's vector as {"locomotion.<field>" | "sensor.<field>": value}."""
    return {d.name: float(v) for d, v in zip(dims, x, strict=True)}


def route_params(
    base: ResolvedParams, dims: Sequence[Dim], x: Sequence[float] | np.ndarray
) -> ResolvedParams:
    """`base` with the route stage's values `x` (in the order of `dims`)."""
    values: dict[str, Any] = {d.name: float(v) for d, v in zip(dims, x, strict=True)}
    return replace(base, **values)


@dataclass(frozen=True)
class Stage:
    """One stage of the search: its parameters and how a vector becomes an objective."""

    name: str
    dims: list[Dim]
    budget: int
    objective: Callable[[np.ndarray], float]

    @property
    def bounds(self) -> list[tuple[float, float]]:
        return [(d.lower, d.upper) for d in self.dims]

    @property
    def x0(self) -> np.ndarray:
        return np.array([d.start for d in self.dims], dtype=float)


def split_budget(budget: int, stages: int) -> list[int]:
    """Evaluations per stage: all to the route stage alone; with a walk stage, two thirds
    to the route stage (its evaluations plan) and the rest to the walk stage."""
    if stages == 1:
        return [budget]
    walk = max(5, budget // 3)
    return [budget - walk, walk]
