"""Route following (docs/algorithm.md §6): a planned route becomes the observations of its run.

A walker moves along the run's polyline (`run.geom`, else the points of `run.navpoints`) at
constant speed and records a sample every `dt_ms` (optionally with Gaussian jitter of the
interval, seeded), with velocity along the current segment, yaw from its heading in UT2004
units (65536 per 360°) and z interpolated. With `smooth_radius` > 0 every corner is
replaced by a circular arc of that radius (shortened where the legs are too short), so the
walker turns gradually. Re-following replaces the run's observations in one transaction.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import psycopg
from psycopg.types.json import Jsonb

from loaders.observations import Row, RunWriter
from service.errors import InvalidInput, NotFound

#: Arc pieces per radian of turn when smoothing corners.
ARC_STEPS_PER_RAD = 12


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


def smooth_corners(p: np.ndarray, radius: float) -> np.ndarray:
    """The polyline with each corner replaced by an arc of `radius` (x-y; z interpolated)."""
    if radius <= 0 or len(p) < 3:
        return p
    out = [p[0]]
    for i in range(1, len(p) - 1):
        a, b, c = p[i - 1], p[i], p[i + 1]
        u, w = b[:2] - a[:2], c[:2] - b[:2]
        lu, lw = float(np.hypot(*u)), float(np.hypot(*w))
        if lu == 0 or lw == 0:
            continue
        turn = math.atan2(abs(u[0] * w[1] - u[1] * w[0]), float(u @ w))
        if turn < 1e-9:
            out.append(b)
            continue
        # tangent length r·tan(θ/2), at most half of each leg so consecutive arcs never cross
        d = min(radius * math.tan(turn / 2), lu / 2, lw / 2)
        r = d / math.tan(turn / 2)
        p0 = b - (b - a) * (d / lu)
        p1 = b + (c - b) * (d / lw)
        left = 1.0 if u[0] * w[1] - u[1] * w[0] > 0 else -1.0
        nu = u / lu
        centre = p0[:2] + r * left * np.array([-nu[1], nu[0]])
        a0 = math.atan2(p0[1] - centre[1], p0[0] - centre[0])
        steps = max(2, math.ceil(turn * ARC_STEPS_PER_RAD))
        for k in range(steps + 1):
            f = k / steps
            ang = a0 + left * turn * f
            z = p0[2] + (p1[2] - p0[2]) * f
            out.append(np.array([centre[0] + r * math.cos(ang), centre[1] + r * math.sin(ang), z]))
    out.append(p[-1])
    q = np.asarray(out)
    keep = np.ones(len(q), dtype=bool)
    keep[1:] = np.any(np.diff(q, axis=0) != 0, axis=1)
    return q[keep]


#: The most observations one following may record (a 100 km walk at 1.4 m/s every 250 ms
#: is about 286,000); a request beyond it is refused instead of tying up the service.
MAX_SAMPLES = 5_000_000


def sample_route(
    p: np.ndarray, speed: float, dt_ms: int, jitter_ms: float, seed: int
) -> list[tuple[int, float, float, float, float, float, float, float]]:
    """Samples (t_ms, x, y, z, vx, vy, vz, yaw) of a walk along polyline `p` at `speed`."""
    seg = np.diff(p, axis=0)
    seg_len = np.linalg.norm(seg, axis=1)
    seg, seg_len = seg[seg_len > 0], seg_len[seg_len > 0]
    if len(seg) == 0:
        raise InvalidInput("the route has zero length")
    starts = np.concatenate([[0.0], np.cumsum(seg_len)])
    total = float(starts[-1])
    duration = total / speed * 1000.0
    if duration / max(dt_ms - 3 * jitter_ms, 1.0) > MAX_SAMPLES:
        raise InvalidInput(
            f"following this route ({total:.0f} units at {speed:g} units/s every {dt_ms} ms)"
            f" would record more than {MAX_SAMPLES:,} observations; raise dt_ms or speed",
            field="dt_ms",
        )
    rng = np.random.default_rng(seed)
    times: list[int] = [0]
    while True:
        step = dt_ms + (rng.normal(0.0, jitter_ms) if jitter_ms > 0 else 0.0)
        nxt = times[-1] + max(1, round(step))
        if nxt >= duration:
            break
        times.append(nxt)
    end = max(round(duration), times[-1] + 1)
    t = np.asarray(times + [end], dtype=float)
    s = np.minimum(t / 1000.0 * speed, total)
    s[-1] = total
    i = np.clip(np.searchsorted(starts, s, side="right") - 1, 0, len(seg) - 1)
    frac = (s - starts[i]) / seg_len[i]
    origin = np.vstack([p[0], p[0] + np.cumsum(seg, axis=0)])[:-1]
    pos = origin[i] + seg[i] * frac[:, None]
    unit = seg[i] / seg_len[i][:, None]
    vel = unit * speed
    yaw = np.mod(np.round(np.degrees(np.arctan2(unit[:, 1], unit[:, 0])) * 8192.0 / 45.0), 65536.0)
    return [
        (int(tt), float(a), float(b), float(c), float(d), float(e), float(f), float(g))
        for tt, (a, b, c), (d, e, f), g in zip(t, pos, vel, yaw, strict=True)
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
