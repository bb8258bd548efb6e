"""Route following (SPEC §5): a planned route becomes the observations of its run.

A walker moves along the run's polyline (`run.geom`, else the points of `run.navpoints`) at
constant speed and records a sample every `dt_ms` (optionally with Gaussian jitter of the
interval, seeded), with velocity along the current segment, yaw from its heading in UT2004
units (65536 per 360°) and z interpolated. With `smooth_radius` > 0 every corner is
replaced by a circular arc of that radius (shortened where the legs are too short), so the
walker turns gradually. Re-following replaces the run's observations in one transaction.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import psycopg
from psycopg.types.json import Jsonb

from loaders.observations import Row, RunWriter
from service.errors import InvalidInput, NotFound
from service.locomotion import MAX_SAMPLES, walk_constant
from service.measure.trace import Trace
from service.route_geometry import smooth_corners

__all__ = ["MAX_SAMPLES", "FollowStats", "follow_run", "sample_route", "smooth_corners"]


@dataclass
class FollowStats:
    run_id: int
    observations: int
    path_length: float
    duration_ms: int
    speed: float
    dt_ms: int
    jitter_ms: float
    smooth_radius: float
    seed: int

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def _route_points(conn: psycopg.Connection, run_id: int) -> tuple[np.ndarray, float, int, int]:
    row = conn.execute(
        "SELECT r.terrain_id, t.walk_speed, t.srid,"
        " CASE WHEN r.geom IS NOT NULL THEN"
        "   (SELECT array_agg(ARRAY[ST_X(d.geom), ST_Y(d.geom), coalesce(ST_Z(d.geom), 0)]"
        "                     ORDER BY d.path) FROM ST_DumpPoints(r.geom) d) END,"
        " (SELECT array_agg(ARRAY[ST_X(n.geom), ST_Y(n.geom), ST_Z(n.geom)] ORDER BY u.i)"
        "    FROM unnest(r.navpoints) WITH ORDINALITY u(id, i) JOIN iia.navpoint n ON n.id = u.id)"
        " FROM iia.run r JOIN iia.terrain t ON t.id = r.terrain_id WHERE r.id = %s",
        (run_id,),
    ).fetchone()
    if row is None:
        raise NotFound(f"no run with id {run_id}", field="run_id")
    pts = row[3] or row[4]
    if not pts or len(pts) < 2:
        raise InvalidInput(
            f"run {run_id} has no planned route (geom or navpoints) to follow", field="run_id"
        )
    return np.asarray(pts, dtype=float), float(row[1]), int(row[2]), int(row[0])


Sample = tuple[int, float, float, float, float, float, float, float | None]


def sample_route(
    p: np.ndarray, speed: float, dt_ms: int, jitter_ms: float, seed: int
) -> list[Sample]:
    """Samples (t_ms, x, y, z, vx, vy, vz, yaw) of the bot's walk along `p` at `speed`."""
    return trace_rows(walk_constant(p, speed, dt_ms, jitter_ms, seed))


def trace_rows(tr: Trace) -> list[Sample]:
    """A trace as observation rows (t_ms, x, y, z, vx, vy, vz, yaw; yaw None without one)."""
    yaw = tr.yaw if tr.yaw is not None else [None] * len(tr)
    return [
        (
            int(t),
            float(a),
            float(b),
            float(c),
            float(d),
            float(e),
            float(f),
            g if g is None else float(g),
        )
        for t, (a, b, c), (d, e, f), g in zip(tr.t_ms, tr.xyz, tr.v, yaw, strict=True)
    ]


def follow_run(
    conn: psycopg.Connection,
    run_id: int,
    *,
    speed: float | None = None,
    dt_ms: int = 250,
    jitter_ms: float = 0,
    smooth_radius: float = 0,
    seed: int = 0,
) -> FollowStats:
    """Follow run `run_id`'s planned route and store the samples as its observations."""
    if dt_ms < 1 or jitter_ms < 0 or smooth_radius < 0 or (speed is not None and speed <= 0):
        raise InvalidInput("dt_ms >= 1, jitter_ms >= 0, smooth_radius >= 0 and speed > 0")
    try:
        pts, walk_speed, srid, terrain_id = _route_points(conn, run_id)
        v = float(speed) if speed is not None else walk_speed
        path = smooth_corners(pts, smooth_radius)
        samples = sample_route(path, v, dt_ms, jitter_ms, seed)
        conn.execute("SELECT 1 FROM iia.run WHERE id = %s FOR UPDATE", (run_id,))
        conn.execute("DELETE FROM iia.observation WHERE run_id = %s", (run_id,))
        rows = (Row(k + 1, None, None, rec) for k, rec in enumerate(samples))
        first = next(rows)
        n, _ = RunWriter(conn, terrain_id, srid, f"run {run_id}").write(
            rows, first, run_id, lambda n: None
        )
        stats = FollowStats(
            run_id,
            n,
            float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum()),
            samples[-1][0] - samples[0][0],
            v,
            dt_ms,
            jitter_ms,
            smooth_radius,
            seed,
        )
        conn.execute(
            "UPDATE iia.run SET params = params || jsonb_build_object('follow', %s::jsonb)"
            " WHERE id = %s",
            (
                Jsonb(
                    {
                        k: v
                        for k, v in stats.as_dict().items()
                        if k in ("speed", "dt_ms", "jitter_ms", "smooth_radius", "seed")
                    }
                ),
                run_id,
            ),
        )
        conn.commit()
    except BaseException:
        conn.rollback()
        raise
    return stats
