"""Angle wrapping and turn angles, written once for Python (SQL: `iia_api.turn_rad` and
`iia_api.wrap_rad` in sql/30_metrics.sql, the same arithmetic, so both agree to the last bit).

Both take floats or numpy arrays (radians)."""

from __future__ import annotations

import math
from typing import TypeVar

import numpy as np

TWO_PI = 2 * math.pi
A = TypeVar("A", float, np.ndarray)


def turn_rad(a: A, b: A | float) -> A:
    """The turn between two angles in (-pi, pi]: |a - b| wrapped to [0, pi]."""
    out: A = math.pi - abs(math.pi - abs(a - b))
    return out


def wrap_rad(a: np.ndarray) -> np.ndarray:
    """Angles wrapped to (-pi, pi]."""
    w = a - TWO_PI * np.floor((a + math.pi) / TWO_PI)
    out: np.ndarray = np.where(w <= -math.pi, w + TWO_PI, w)
    return out
