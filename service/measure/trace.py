"""A run's samples as numpy arrays, the shape every in-memory step takes and returns.

The walker (`service.locomotion`), the sensor model, the measurement profiles
(preprocessing) and the in-memory metrics all pass `Trace` objects, so a generated route
can be followed, sensed, preprocessed and measured without touching the database, and a
stored run is read into the same shape with `load_traces`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import psycopg


@dataclass(frozen=True)
class Trace:
    """Samples in time order: `t_ms` (int64, strictly increasing), positions `xyz` (n × 3)
    and velocities `v` (n × 3, units per second; vz 0 when unknown) in the terrain's units,
    and `yaw` in UT2004 rotation units (65536 per 360°) or None when the source has none."""

    t_ms: np.ndarray
    xyz: np.ndarray
    v: np.ndarray
    yaw: np.ndarray | None = None

    def __post_init__(self) -> None:
        n = len(self.t_ms)
        if self.xyz.shape != (n, 3) or self.v.shape != (n, 3):
            raise ValueError(f"a trace of {n} samples needs xyz and v of shape ({n}, 3)")
        if self.yaw is not None and self.yaw.shape != (n,):
            raise ValueError(f"a trace of {n} samples needs yaw of shape ({n},)")

    def __len__(self) -> int:
        return len(self.t_ms)

    @classmethod
    def from_rows(cls, rows: Sequence[Sequence[float | None]]) -> Trace:
        """From rows (t_ms, x, y, z, vx, vy, vz, yaw); vz None → 0, yaw None on any row → no yaw."""
        a = np.array(
            [[np.nan if v is None else float(v) for v in r] for r in rows], dtype=float
        ).reshape(-1, 8)
        yaw = None if len(a) == 0 or np.isnan(a[:, 7]).any() else a[:, 7].copy()
        v = a[:, 4:7].copy()
        v[np.isnan(v[:, 2]), 2] = 0.0
        return cls(a[:, 0].astype(np.int64), a[:, 1:4].copy(), v, yaw)


def load_traces(conn: psycopg.Connection, run_ids: Sequence[int]) -> dict[int, Trace]:
    """The stored observations of `run_ids` as traces (runs without observations are absent)."""
    rows = conn.execute(
        "SELECT run_id, t_ms, ST_X(geom), ST_Y(geom), ST_Z(geom), vx, vy, vz, yaw"
        " FROM iia.observation WHERE run_id = ANY(%s) ORDER BY run_id, seq",
        (list(run_ids),),
    ).fetchall()
    out: dict[int, Trace] = {}
    start = 0
    for i in range(1, len(rows) + 1):
        if i == len(rows) or rows[i][0] != rows[start][0]:
            out[int(rows[start][0])] = Trace.from_rows([r[1:] for r in rows[start:i]])
            start = i
    return out
