"""IIA* parameters (§6.2.2): the request model and its resolution in terrain units."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from service.terrains import UT2004_UNIT_M

# The tuned defaults of §6.2.2, in UT2004 units (converted by the terrain's unit_m).
UT2004_DEFAULTS = {"td": 4500.0, "rl": 1500.0, "inc": 400.0}
MAX_DISTANCE = 1e9
#: Cap of `max_segments`: about 5 s of planning on the 2-core machine (docs/reliability.md).
MAX_SEGMENTS = 1000
#: Patience on real-world terrains (docs/locomotion.md#patience): after walking this many
#: straight-line distances without the destination in view, the walker heads for it.
REAL_WORLD_PATIENCE = 2.0
PatienceMode = Literal["off", "astar", "goal"]
#: The route noise's correlation length in metres (docs/algorithm.md#route-noise), converted
#: to the terrain's unit when a request leaves it out.
ROUTE_NOISE_LENGTH_M = 100.0
#: Cap of `route_noise`: exp(2·|Z|) is already a walker who hardly knows costs at all.
MAX_ROUTE_NOISE = 2.0


class IIAParams(BaseModel):
    """Parameters of a route request; distances in terrain units, None = the documented default."""

    model_config = ConfigDict(extra="forbid")

    td: float | None = Field(
        default=None,
        ge=0,
        le=MAX_DISTANCE,
        description="Destination visible within this distance: final A* (default 4500 uu).",
    )
    fov_deg: float = Field(
        default=105.0,
        ge=0,
        le=360,
        description="Largest turn towards a candidate; >= 180: no limit.",
    )
    min_turn_deg: float = Field(
        default=0.0, ge=0, le=180, description="Smallest turn to a candidate."
    )
    rl: float | None = Field(
        default=None,
        ge=0,
        le=MAX_DISTANCE,
        description="Minimum distance to a candidate target (default 1500 uu).",
    )
    inc: float | None = Field(
        default=None,
        ge=0,
        le=MAX_DISTANCE,
        description="Growth of the segment reach per segment (default 400 uu).",
    )
    td_check: Literal["sight", "distance"] = Field(
        default="sight",
        description="What makes the destination visible within td: sight, a clear sight line"
        " too (the occlusion test; on a terrain without obstacles always clear); distance,"
        " the distance alone (the listing's checkDestination).",
    )
    goal_weight: float = Field(
        default=0.0,
        ge=0,
        le=1,
        description="Pull of the reference heading towards the destination (0: last move).",
    )
    max_segments: int = Field(
        default=500, ge=1, le=MAX_SEGMENTS, description="Cap on exploring segments."
    )
    no_candidate: Literal["widen", "final"] = Field(
        default="widen",
        description="When no candidate is left: widen the box, then relax the turn limit"
        " (the dissertation's listing), or plan A* to the destination at once (final).",
    )
    max_widenings: int = Field(
        default=20, ge=0, le=500, description="Cap on widened segments per route (widen)."
    )
    patience: float | None = Field(
        default=None,
        ge=1,
        le=1000,
        description="Having walked patience × SL without the destination in view, the walker"
        " heads for it (see patience_mode); default 2 where patience is on.",
    )
    patience_mode: PatienceMode | None = Field(
        default=None,
        description="off: the dissertation's IIA*; astar: the final A* runs; goal: the"
        " heading turns to the destination (goal_weight 1), the final A* runs at"
        " 2 × patience × SL. Default: astar on real-world terrains (and when patience is"
        " given), off elsewhere.",
    )

    route_noise: float = Field(
        default=0.0,
        ge=0,
        le=MAX_ROUTE_NOISE,
        description="Human route choice: every A* of the route minimises perceived costs, each"
        " edge's cost × exp(route_noise × |Z|), Z a standard normal per (seed, edge)."
        " 0: the true shortest paths (the dissertation).",
    )
    route_noise_length: float | None = Field(
        default=None,
        ge=0,
        le=MAX_DISTANCE,
        description="Correlation length of the perceived costs' spatial field, so detours"
        " are whole streets (default 100 m in terrain units; 0: every edge independent).",
    )

    @model_validator(mode="after")
    def _turn_window(self) -> IIAParams:
        if self.min_turn_deg > self.fov_deg:
            raise ValueError("min_turn_deg must not exceed fov_deg")
        return self


@dataclass(frozen=True)
class ResolvedParams:
    """Parameters with every default filled in, in the terrain's units."""

    td: float
    fov_deg: float
    min_turn_deg: float
    rl: float
    inc: float
    goal_weight: float
    max_segments: int
    patience: float
    patience_mode: PatienceMode
    no_candidate: str = "widen"
    max_widenings: int = 20
    route_noise: float = 0.0
    route_noise_length: float = 0.0
    td_check: str = "sight"

    @property
    def max_turn_deg(self) -> float:
        """The effective turn limit: fov ≥ 180° means no restriction."""
        return min(self.fov_deg, 180.0)

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def resolve(params: IIAParams, unit_m: float, *, real_world: bool = False) -> ResolvedParams:
    """Fill defaults, converting the UT2004 values to the terrain's unit (uu · 0.01905 / unit_m);
    patience is on by default on real-world terrains (`service.terrains.real_world`)."""
    scale = UT2004_UNIT_M / unit_m
    mode: PatienceMode = params.patience_mode or (
        "astar" if real_world or params.patience is not None else "off"
    )

    def dist(name: str, value: float | None) -> float:
        return float(value) if value is not None else UT2004_DEFAULTS[name] * scale

    return ResolvedParams(
        td=dist("td", params.td),
        td_check=params.td_check,
        fov_deg=params.fov_deg,
        min_turn_deg=params.min_turn_deg,
        rl=dist("rl", params.rl),
        inc=dist("inc", params.inc),
        goal_weight=params.goal_weight,
        max_segments=params.max_segments,
        no_candidate=params.no_candidate,
        max_widenings=params.max_widenings,
        patience=params.patience if params.patience is not None else REAL_WORLD_PATIENCE,
        patience_mode=mode,
        route_noise=params.route_noise,
        route_noise_length=(
            float(params.route_noise_length)
            if params.route_noise_length is not None
            else ROUTE_NOISE_LENGTH_M / unit_m
        ),
    )


def astar_margin(unit_m: float) -> float:
    """The smallest margin of A*'s bounding box: the default `rl` (1500 uu) in terrain units.

    Fixed per terrain, not taken from a request, so A* and IIA*'s final segment answer the
    same query for the same pair.
    """
    return UT2004_DEFAULTS["rl"] * UT2004_UNIT_M / unit_m
