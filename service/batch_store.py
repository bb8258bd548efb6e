"""A batch's chunk of planned routes stored set-based and answered without reading it back.

The runs go in with **one** INSERT (their ids drawn from the run id sequence first, so each
row is known to be its route's), whose returned rows are answered with the query `get_runs`
reads a run with (`service.runs.RUN_OUT`: names, GeoJSON paths, the straight line); their
segments go in with **one** COPY (`service.runs.copy_segments`, as a single run's), and are answered from the planner's own segments, the
values the segment columns hold. One query more reads the external ids of the navpoints the
answers name. The stored rows are the ones `service.runs.store_run` writes for a single
route (the same navpoints, geometry, parameters and segment columns; a segment's box is the
polygon `ST_MakeEnvelope` makes), and the answers are `get_runs`' (tests/test_batch.py
compares every field with a single request's).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import psycopg
from psycopg import sql
from psycopg.rows import dict_row
from psycopg.types.json import Jsonb

from service.planner.iia import Segment
from service.runs import RUN_OUT, NewRun, copy_segments, ext_ids, run_out

_IDS = "SELECT nextval(pg_get_serial_sequence('iia.run', 'id')) FROM generate_series(1, %s)"

# The runs of a chunk: the columns of service.runs._INSERT_RUN, a row per unnested element
# (a run's navpoints as an array literal: arrays of arrays must be rectangular).
_INSERT_RUNS = sql.SQL("""
WITH ins AS (
    INSERT INTO iia.run (id, terrain_id, route_config_id, category, source, params, seed,
                         start_id, dest_id, navpoints, geom, length, cost)
    OVERRIDING SYSTEM VALUE
    SELECT u.id, u.tid, u.config, u.category, u.source, u.params, u.seed, u.start, u.dest,
           u.nav::bigint[],
           (SELECT ST_MakeLine(n.geom ORDER BY o.ord)
              FROM unnest(u.nav::bigint[]) WITH ORDINALITY AS o(id, ord)
              JOIN iia.navpoint n ON n.id = o.id),
           u.length, u.cost
    FROM unnest(%(id)s::bigint[], %(tid)s::int[], %(config)s::int[], %(category)s::text[],
                %(source)s::text[], %(params)s::jsonb[], %(seed)s::bigint[],
                %(start)s::bigint[], %(dest)s::bigint[], %(nav)s::text[],
                %(length)s::float8[], %(cost)s::float8[])
         AS u(id, tid, config, category, source, params, seed, start, dest, nav, length, cost)
    RETURNING *
)""") + sql.SQL(RUN_OUT).format(runs=sql.Identifier("ins"))


def _segment_answer(run_id: int, s: Segment) -> dict[str, Any]:
    """A stored segment as `service.runs._SEGMENTS` reads it back."""
    window, turns = s.window or (None, None), s.turn_limits or (None, None)
    return {
        "run_id": run_id, "k": s.k, "kind": s.kind, "from_id": s.from_id,
        "target_id": s.target_id, "reach": s.reach, "heading_deg": s.heading_deg,
        "candidate_count": s.candidate_count, "path": s.path, "walked": s.walked,
        "fallback": s.fallback, "window_min": window[0], "window_max": window[1],
        "turn_min_deg": turns[0], "turn_max_deg": turns[1],
        "target_distance": s.target_distance, "target_turn_deg": s.target_turn_deg,
        "rejected": s.rejected, "box": None if s.box is None else [float(v) for v in s.box],
    }  # fmt: skip


def store_runs(conn: psycopg.Connection, runs: Sequence[NewRun]) -> list[dict[str, Any]]:
    """Insert the runs and their segments (the caller owns the transaction) and return each
    run as `service.runs.get_runs` would read it back, in order."""
    if not runs:
        return []
    ids = [int(r[0]) for r in conn.execute(_IDS, (len(runs),)).fetchall()]
    params = {
        "id": ids,
        "tid": [r.terrain_id for r in runs],
        "config": [r.route_config_id for r in runs],
        "category": [r.category for r in runs],
        "source": [r.source for r in runs],
        "params": [Jsonb(r.params) for r in runs],
        "seed": [r.seed for r in runs],
        "start": [r.plan.navpoints[0] for r in runs],
        "dest": [r.plan.navpoints[-1] for r in runs],
        "nav": ["{" + ",".join(map(str, r.plan.navpoints)) + "}" for r in runs],
        "length": [r.plan.length for r in runs],
        "cost": [r.plan.cost for r in runs],
    }
    with conn.cursor(row_factory=dict_row) as cur:
        stored = {r["run_id"]: r for r in cur.execute(_INSERT_RUNS, params).fetchall()}
        copy_segments(cur, list(zip(ids, runs, strict=True)))
    named: set[int] = set()
    for r in runs:
        named.update(r.plan.navpoints)
        for s in r.plan.segments:
            named.update(s.path)
            named.update((s.from_id, s.target_id))
    ext = ext_ids(conn, named)
    return [
        run_out(stored[i], [_segment_answer(i, s) for s in r.plan.segments], ext)
        for i, r in zip(ids, runs, strict=True)
    ]
