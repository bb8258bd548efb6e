"""What a measurement profile does, as a validated model (`MeasurementSpec`).

A profile is a fixed pipeline applied alike to human and generated traces before their
metrics are computed: remove stops, smooth position noise, resample; each step optional,
always in that order. Thresholds are physical (metres, seconds, m/s) and converted per
terrain by its `unit_m`. docs/measurement.md explains each step and its defaults.
"""

from __future__ import annotations

import hashlib
import json
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

from service.metric_catalogue import CCD_JITTER_DEG, HRL_JITTER_DEG, V_MIN

#: Part of every profile's digest: bump it when a preprocessing step or the in-memory
#: metrics change what they compute, so stored measurements of the old code count as missing.
CODE_VERSION = 1


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class StopsSpec(_Strict):
    """Staypoints as trackintel's sliding method defines them: consecutive samples staying
    within `dist_threshold_m` of the first for at least `time_threshold_s`."""

    dist_threshold_m: float = Field(default=8.0, gt=0, le=10_000, description="Metres.")
    time_threshold_s: float = Field(default=15.0, gt=0, le=86_400, description="Seconds.")
    keep_time: bool = Field(
        default=False,
        description="Keep the clock running through a removed stop (default: later samples"
        " are shifted back by the stop's duration, so the walk continues without the pause).",
    )


class SmoothSpec(_Strict):
    """Position smoothing: `rts` (constant-velocity Kalman filter + Rauch-Tung-Striebel
    smoother) or `savgol` (Savitzky-Golay over a window of about `window_s`)."""

    method: Literal["rts", "savgol"] = "rts"
    position_noise_m: float = Field(
        default=4.0, gt=0, le=1000, description="rts: standard deviation of a position, m."
    )
    accel_noise_mps2: float = Field(
        default=0.5, gt=0, le=100, description="rts: white acceleration noise, m/s² (√Hz)."
    )
    window_s: float = Field(default=9.0, gt=0, le=3600, description="savgol: window, seconds.")
    polyorder: int = Field(default=2, ge=1, le=5, description="savgol: polynomial order.")


class ResampleSpec(_Strict):
    """Resampling by linear interpolation to a fixed time step (seconds) or a fixed step
    along the horizontal path (metres)."""

    by: Literal["time", "distance"]
    step: float = Field(gt=0, le=100_000, description="Seconds (time) or metres (distance).")


class MetricThresholds(_Strict):
    """The metric thresholds the profile measures with (the dissertation's by default)."""

    v_min_mps: float = Field(default=V_MIN, ge=0, le=1000, description="Moving threshold, m/s.")
    ccd_jitter_deg: float = Field(default=CCD_JITTER_DEG, ge=0, le=180)
    hrl_jitter_deg: float = Field(default=HRL_JITTER_DEG, ge=0, le=180)


class MeasurementSpec(_Strict):
    """A measurement profile's steps (None: skipped) and metric thresholds."""

    description: str | None = Field(default=None, max_length=2000)
    stops: StopsSpec | None = None
    smooth: SmoothSpec | None = None
    resample: ResampleSpec | None = None
    metrics: MetricThresholds = Field(default_factory=MetricThresholds)

    @property
    def identity(self) -> bool:
        """Whether the profile leaves traces as they are."""
        return self.stops is None and self.smooth is None and self.resample is None

    def digest(self) -> str:
        """A fingerprint of what the profile computes (its steps, thresholds and the code
        version, not its description): stored measurements carry it, so those of a changed
        profile or of older code are never read."""
        data = {"code": CODE_VERSION, **self.model_dump(exclude={"description"})}
        return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()[:16]
