"""Stored observations as `Trace`s, fast: one binary COPY parsed by numpy.

The same traces as `service.measure.trace.load_traces` (which builds them row by row in
Python, about 10 µs a sample): here the samples of many runs arrive as one binary COPY
whose fixed-width tuples numpy reads directly, some fifty times faster, which is what a
realism comparison of millions of samples needs. NULL vz is 0, and a run with a NULL yaw on
any sample has no yaw, as in `Trace.from_rows`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import psycopg

from service.measure.trace import Trace

_COPY = (
    "COPY (SELECT run_id, t_ms, ST_X(geom), ST_Y(geom), ST_Z(geom), vx, vy,"
    " coalesce(vz, 0), coalesce(yaw, 'NaN'::float8), (yaw IS NULL)::int::float8"
    " FROM iia.observation WHERE run_id = ANY(%s) ORDER BY run_id, seq)"
    " TO STDOUT (FORMAT binary)"
)
_FIELDS = ("run", "t", "x", "y", "z", "vx", "vy", "vz", "yaw", "no_yaw")
_ROW = np.dtype(
    [("n", ">i2")]
    + [
        item
        for name in _FIELDS
        for item in ((f"len_{name}", ">i4"), (name, ">i8" if name in ("run", "t") else ">f8"))
    ]
)
_HEADER = 11 + 4 + 4  # signature, flags, header extension length (0)


def fast_traces(conn: psycopg.Connection, run_ids: Sequence[int]) -> dict[int, Trace]:
    """The stored observations of `run_ids` as traces (runs without observations absent)."""
    if not run_ids:
        return {}
    with conn.cursor() as cur, cur.copy(_COPY, (list(run_ids),)) as copy:
        data = b"".join(bytes(chunk) for chunk in copy)
    ext = int.from_bytes(data[15:19], "big")
    body = data[_HEADER + ext : len(data) - 2]  # the trailer is a field count of -1
    rows = np.frombuffer(body, dtype=_ROW)
    out: dict[int, Trace] = {}
    if not len(rows):
        return out
    runs = rows["run"].astype(np.int64)
    cuts = np.flatnonzero(np.diff(runs)) + 1
    for part in np.split(np.arange(len(rows)), cuts):
        r = rows[part]
        xyz = np.column_stack([r["x"], r["y"], r["z"]]).astype(float)
        v = np.column_stack([r["vx"], r["vy"], r["vz"]]).astype(float)
        yaw = None if r["no_yaw"].any() else r["yaw"].astype(float)
        out[int(runs[part[0]])] = Trace(r["t"].astype(np.int64), xyz, v, yaw)
    return out
