"""The cost bound of following a route: a cap on the samples one following may record.

Following records one observation every `dt_ms` of the walk (service/follow.py), so its
time and memory grow with the route's duration over `dt_ms`: a 1 ms interval on a long
route made millions of samples and tied a worker up for minutes. `check_follow_cost` is
asked before any work: the route's length (its stored polyline, else its navpoints) at the
walking speed gives the duration, and a request whose expected sample count passes the cap
(`Settings.follow_max_samples`, IIA_FOLLOW_MAX_SAMPLES) is a 422 that names the cap and the
smallest `dt_ms` that fits. Jitter does not raise the expected count (a jittered interval
is on average at least `dt_ms`), smoothing only shortens the route.
"""

from __future__ import annotations

import math

import psycopg

from service.db import end_read
from service.errors import InvalidInput
from service.runs import no_run

#: The largest sampling interval a follow request may ask for (FollowParams.dt_ms).
MAX_DT_MS = 60_000

_ROUTE = """
SELECT t.walk_speed,
       coalesce(ST_3DLength(r.geom),
                (SELECT ST_3DLength(ST_MakeLine(n.geom ORDER BY u.i))
                 FROM unnest(r.navpoints) WITH ORDINALITY u(id, i)
                 JOIN iia.navpoint n ON n.id = u.id))
FROM iia.run r JOIN iia.terrain t ON t.id = r.terrain_id WHERE r.id = %s
"""


def expected_samples(length: float, speed: float, dt_ms: int) -> float:
    """Samples of a walk of `length` at `speed`, one every `dt_ms` and the last one (inf
    for a walk too long to count)."""
    duration_ms = length / speed * 1000.0
    return duration_ms / dt_ms + 2


def check_follow_cost(
    conn: psycopg.Connection, run_id: int, speed: float | None, dt_ms: int, max_samples: int
) -> None:
    """InvalidInput (field dt_ms) when following run `run_id` would pass `max_samples`."""
    if dt_ms < 1 or (speed is not None and speed <= 0):
        return  # out of range: following refuses it with its own message
    row = conn.execute(_ROUTE, (run_id,)).fetchone()
    end_read(conn)
    if row is None:
        raise no_run(run_id)
    if row[1] is None:
        return  # no planned route: following says so itself
    length, v = float(row[1]), float(speed if speed is not None else row[0])
    n = expected_samples(length, v, dt_ms)
    if n <= max_samples:
        return
    duration_ms = length / v * 1000.0
    min_dt = math.ceil(duration_ms / (max_samples - 2)) if math.isfinite(duration_ms) else None
    walk = f"{length:,.0f} units at {v:g} units/s" + (
        f", {duration_ms / 1000:,.0f} s" if math.isfinite(duration_ms) else ""
    )
    fix = (
        f"use dt_ms >= {min_dt} or a higher speed"
        if min_dt is not None and min_dt <= MAX_DT_MS
        else "use a higher speed"
    )
    count = f"about {n:,.0f}" if math.isfinite(n) else "too many"
    raise InvalidInput(
        f"following run {run_id} ({walk}) every {dt_ms} ms would record {count} observations;"
        f" the limit is {max_samples:,} (IIA_FOLLOW_MAX_SAMPLES): {fix}",
        field="dt_ms",
        max_samples=max_samples,
        min_dt_ms=min_dt if min_dt is not None and min_dt <= MAX_DT_MS else None,
    )
