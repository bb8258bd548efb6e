"""Cutting a long walk into legs, each leg a run of its own from its first to its last sample.

A real walk is one long run with one start and one end. Cut into legs of about `leg_m`
metres walked, it gives many runs to compare and to calibrate on (and to hold out). The
walked distance that decides the cuts counts only moves of at least `min_step_m` from the
last counted position (a GPS logger's distance filter), so the position noise of a stop
does not end legs. A leg whose straight line is shorter than `min_sl_m` (a loop back to
where it began) is skipped, and so is a last leg shorter than half of `leg_m`.

The legs are stored as runs of `category` with the observations of their samples (times
and velocities as recorded), subject = the walk's subject (else its run key), so all legs
of one recording share a subject (`--holdout-by subject` holds them out together). On a
terrain with a navigation graph each leg also gets a route configuration
`<walk>-leg<k>` between the navpoints nearest to its first and last sample, when both lie
within `snap_m`; on a trace-only terrain the straight line is the first-to-last sample.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import psycopg

from service.errors import Conflict, InvalidInput
from service.measure.trace import load_traces
from service.terrains import terrain_id


@dataclass(frozen=True)
class LegOptions:
    leg_m: float = 400.0
    min_step_m: float = 5.0
    min_sl_m: float = 50.0
    snap_m: float = 30.0


@dataclass
class LegReport:
    walks: int = 0
    legs: int = 0
    skipped_loops: int = 0
    configs: int = 0
    runs: list[int] = field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        return {
            "walks": self.walks,
            "legs": self.legs,
            "skipped_loops": self.skipped_loops,
            "configs": self.configs,
            "runs": self.runs,
        }


def cut_points(xyz: np.ndarray, unit_m: float, opts: LegOptions) -> list[tuple[int, int]]:
    """Sample index ranges [a, b] of the legs of one trace (before skipping loops)."""
    if opts.leg_m <= 0 or opts.min_step_m < 0:
        raise InvalidInput("leg_m must be positive and min_step_m non-negative", field="leg_m")
    walked = np.zeros(len(xyz))
    anchor = xyz[0, :2]
    total = 0.0
    for i in range(1, len(xyz)):
        d = float(np.hypot(*(xyz[i, :2] - anchor))) * unit_m
        if d >= opts.min_step_m:
            total += d
            anchor = xyz[i, :2]
        walked[i] = total
    legs = []
    a = 0
    for i in range(1, len(xyz)):
        if walked[i] - walked[a] >= opts.leg_m:
            legs.append((a, i))
            a = i
    if a < len(xyz) - 1 and walked[-1] - walked[a] >= opts.leg_m / 2:
        legs.append((a, len(xyz) - 1))
    return legs


_INSERT_LEG = """
INSERT INTO iia.run (terrain_id, route_config_id, category, subject, source, ext_key, params,
                     start_id, dest_id, notes)
VALUES (%(tid)s, %(cfg)s, %(cat)s, %(subject)s, 'human', %(key)s, %(params)s, %(s)s, %(d)s,
        %(notes)s)
RETURNING id
"""

_COPY_SAMPLES = """
INSERT INTO iia.observation (run_id, seq, t_ms, geom, vx, vy, vz, yaw)
SELECT %(new)s, o.i - %(a)s, o.t_ms, o.geom, o.vx, o.vy, o.vz, o.yaw
FROM (SELECT *, (row_number() OVER (ORDER BY seq) - 1)::int AS i
      FROM iia.observation WHERE run_id = %(src)s) o
WHERE o.i BETWEEN %(a)s AND %(b)s
"""


def _snap(conn: psycopg.Connection, tid: int, x: float, y: float, limit: float) -> int | None:
    row = conn.execute("SELECT * FROM iia_api.nearest_navpoint(%s, %s, %s)", (tid, x, y)).fetchone()
    if row is None or float(row[2]) > limit:
        return None
    return int(row[0])


def cut_legs(
    conn: psycopg.Connection,
    terrain: str,
    from_category: str,
    category: str,
    opts: LegOptions = LegOptions(),
    *,
    replace: bool = False,
) -> LegReport:
    """Cut every run of `from_category` on `terrain` into legs stored as runs of `category`
    (one transaction; the caller commits). Conflict when legs of these walks exist, unless
    `replace`, which deletes them (and their route configurations) first."""
    from psycopg.types.json import Jsonb

    if from_category == category:
        raise InvalidInput("the legs need a category of their own", field="category")
    tid = terrain_id(conn, terrain)
    row = conn.execute(
        "SELECT unit_m, EXISTS (SELECT 1 FROM iia.navpoint WHERE terrain_id = t.id)"
        " FROM iia.terrain t WHERE id = %s",
        (tid,),
    ).fetchone()
    assert row is not None
    unit_m, has_graph = float(row[0]), bool(row[1])
    walks = conn.execute(
        "SELECT id, coalesce(subject, ext_key, 'run' || id) FROM iia.run"
        " WHERE terrain_id = %s AND category = %s ORDER BY id",
        (tid, from_category),
    ).fetchall()
    if not walks:
        raise InvalidInput(
            f"terrain {terrain!r} has no runs of category {from_category!r}", field="category"
        )
    traces = load_traces(conn, [int(w[0]) for w in walks])
    report = LegReport()
    for run_id, name in walks:
        prefix = f"{name}-leg"
        old = conn.execute(
            "SELECT id, route_config_id FROM iia.run WHERE terrain_id = %s AND category = %s"
            " AND params->>'leg_of' = %s",
            (tid, category, str(run_id)),
        ).fetchall()
        if old and not replace:
            raise Conflict(
                f"run {run_id} was cut into legs of category {category!r} already; use"
                " --replace to cut it again",
                field="category",
            )
        if old:
            conn.execute("DELETE FROM iia.run WHERE id = ANY(%s)", ([int(o[0]) for o in old],))
            cfgs = [int(o[1]) for o in old if o[1] is not None]
            conn.execute("DELETE FROM iia.route_config WHERE id = ANY(%s)", (cfgs,))
        trace = traces.get(int(run_id))
        if trace is None or len(trace) < 2:
            continue
        report.walks += 1
        for k, (a, b) in enumerate(cut_points(trace.xyz, unit_m, opts), start=1):
            p0, p1 = trace.xyz[a], trace.xyz[b]
            if math.dist(p0, p1) * unit_m < opts.min_sl_m:
                report.skipped_loops += 1
                continue
            start = dest = cfg = None
            if has_graph:
                start = _snap(conn, tid, float(p0[0]), float(p0[1]), opts.snap_m / unit_m)
                dest = _snap(conn, tid, float(p1[0]), float(p1[1]), opts.snap_m / unit_m)
                if start is not None and dest is not None and start != dest:
                    found = conn.execute(
                        "INSERT INTO iia.route_config (terrain_id, name, start_id, dest_id)"
                        " VALUES (%s, %s, %s, %s) ON CONFLICT (terrain_id, name) DO NOTHING"
                        " RETURNING id",
                        (tid, f"{prefix}{k}", start, dest),
                    ).fetchone()
                    if found is None:
                        raise Conflict(
                            f"route configuration {prefix}{k!s} exists already", field="config"
                        )
                    cfg = int(found[0])
                    report.configs += 1
                else:
                    start = dest = None
            params = {"leg_of": str(run_id), "leg": k, "samples": [a, b], **opts.__dict__}
            new = conn.execute(
                _INSERT_LEG,
                {
                    "tid": tid,
                    "cfg": cfg,
                    "cat": category,
                    "subject": str(name),
                    "key": f"{name}#leg{k}",
                    "params": Jsonb(params),
                    "s": start,
                    "d": dest,
                    "notes": f"leg {k} of run {run_id}",
                },
            ).fetchone()
            assert new is not None
            conn.execute(_COPY_SAMPLES, {"new": int(new[0]), "a": a, "b": b, "src": int(run_id)})
            report.legs += 1
            report.runs.append(int(new[0]))
    return report
