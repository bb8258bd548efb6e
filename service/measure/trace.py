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
    and `yaw` in UT2004 rotation units (65536 per 360°) or None when the source has none
    (NaN at the samples without one when only some have it: their heading is the velocity's,
    as in the SQL metrics)."""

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
        """From rows (t_ms, x, y, z, vx, vy, vz, yaw); vz None → 0; yaw None on every row → no
        yaw, on some rows → NaN there."""
        a = np.array(
            [[np.nan if v is None else float(v) for v in r] for r in rows], dtype=float
        ).reshape(-1, 8)
        return cls.from_array(a)

    @classmethod
    def from_array(cls, a: np.ndarray) -> Trace:
        """From an (n, 8) float array of the columns of `from_rows`, NaN for None."""
        yaw = None if len(a) == 0 or np.isnan(a[:, 7]).all() else a[:, 7].copy()
        v = a[:, 4:7].copy()
        v[np.isnan(v[:, 2]), 2] = 0.0
        return cls(a[:, 0].astype(np.int64), a[:, 1:4].copy(), v, yaw)


# One row of the binary COPY in load_traces: a field count, then (length, value) per field.
_FIELDS = ("run_id", "t_ms", "x", "y", "z", "vx", "vy", "vz", "yaw")
_ROW = np.dtype(
    [("nf", ">i2")]
    + [
        item
        for k, name in enumerate(_FIELDS)
        for item in ((f"len{k}", ">i4"), (name, ">i8" if k < 2 else ">f8"))
    ]
)
_COPY_HEADER = 19  # signature, flags, header extension length
_COPY_TRAILER = 2


def load_traces(conn: psycopg.Connection, run_ids: Sequence[int]) -> dict[int, Trace]:
    """The stored observations of `run_ids` as traces (runs without observations are absent).

    One binary COPY of fixed-width rows (absent vz and yaw sent as NaN) parsed by numpy, so
    reading costs about what the server takes to send the rows."""
    query = (
        "COPY (SELECT run_id, t_ms, ST_X(geom), ST_Y(geom), ST_Z(geom), vx, vy,"
        " coalesce(vz, 'NaN'), coalesce(yaw, 'NaN') FROM iia.observation"
        " WHERE run_id = ANY(%s) ORDER BY run_id, seq) TO STDOUT (FORMAT BINARY)"
    )
    chunks: list[bytes] = []
    with conn.cursor() as cur, cur.copy(query, (list(run_ids),)) as copy:
        for block in copy:
            chunks.append(bytes(block))
    data = b"".join(chunks)
    rows = np.frombuffer(data[_COPY_HEADER : len(data) - _COPY_TRAILER], dtype=_ROW)
    out: dict[int, Trace] = {}
    if len(rows) == 0:
        return out
    rid = rows["run_id"].astype(np.int64)
    t = rows["t_ms"].astype(np.int64)
    xyz = np.column_stack([rows[c].astype(float) for c in ("x", "y", "z")])
    v = np.column_stack([rows[c].astype(float) for c in ("vx", "vy", "vz")])
    v[np.isnan(v[:, 2]), 2] = 0.0
    yaw = rows["yaw"].astype(float)
    cuts = np.flatnonzero(rid[1:] != rid[:-1]) + 1
    for a, b in zip(np.r_[0, cuts].tolist(), np.r_[cuts, len(rid)].tolist(), strict=True):
        y = yaw[a:b]
        out[int(rid[a])] = Trace(t[a:b], xyz[a:b], v[a:b], None if np.isnan(y).all() else y)
    return out
