"""Checks on the runs of a finished observation load that store nothing but warn.

- *Coverage*: a loaded run of a route configuration whose first sample lies far from the
  configuration's start, or whose last one far from its destination, covers only part of
  the route (its CD, CCD… then describe that part). Far: more than `GAP_FRACTION` of the
  start–destination straight line and more than `GAP_MIN_M` metres (docs/observations.md).
- *Category of a duplicate*: samples stored already as a run of another category are
  reported as such (the load keeps the stored run and its category).
"""

from __future__ import annotations

from collections.abc import Iterable

import psycopg

from loaders.observations import RunOutcome
from service.db import end_read

#: A gap between the trace's end and the configuration's end is reported above this share
#: of the configuration's straight-line distance…
GAP_FRACTION = 0.1
#: …and above this many metres (GPS noise, a spawn point beside the start navpoint).
GAP_MIN_M = 20.0

_GAPS = """
SELECT r.id, c.name, s.ext_id, d.ext_id, t.unit_m,
       ST_Distance(ST_Force2D(s.geom), ST_Force2D(d.geom)),
       ST_Distance(ST_Force2D(f.geom), ST_Force2D(s.geom)),
       ST_Distance(ST_Force2D(l.geom), ST_Force2D(d.geom))
FROM iia.run r
JOIN iia.terrain t ON t.id = r.terrain_id
JOIN iia.route_config c ON c.id = r.route_config_id
JOIN iia.navpoint s ON s.id = c.start_id
JOIN iia.navpoint d ON d.id = c.dest_id
CROSS JOIN LATERAL (SELECT o.geom FROM iia.observation o WHERE o.run_id = r.id
                    ORDER BY o.seq LIMIT 1) f
CROSS JOIN LATERAL (SELECT o.geom FROM iia.observation o WHERE o.run_id = r.id
                    ORDER BY o.seq DESC LIMIT 1) l
WHERE r.id = ANY(%s)
"""


def coverage_warnings(conn: psycopg.Connection, run_ids: Iterable[int]) -> dict[int, list[str]]:
    """Per run of a route configuration whose samples start or end far from its ends: what
    is far, with the distances (terrain units and metres)."""
    out: dict[int, list[str]] = {}
    for rid, config, start, dest, unit_m, line, gap_s, gap_d in conn.execute(
        _GAPS, (list(run_ids),)
    ):
        far = max(GAP_FRACTION * line, GAP_MIN_M / unit_m)
        for gap, sample, end, ext in ((gap_s, "first", "start", start),
                                      (gap_d, "last", "destination", dest)):  # fmt: skip
            if gap > far:
                out.setdefault(rid, []).append(
                    f"the {sample} sample is {gap:,.1f} units ({gap * unit_m:,.0f} m) from the "
                    f"{end} {ext} of route configuration {config!r}, whose ends are "
                    f"{line:,.1f} units apart: the run covers only part of the route"
                )
    return out


def other_category(conn: psycopg.Connection, run_id: int, category: str | None) -> str | None:
    """A note when stored run `run_id` is of another category than `category`."""
    row = conn.execute("SELECT category FROM iia.run WHERE id = %s", (run_id,)).fetchone()
    if row is None or category is None or row[0] == category:
        return None
    return (
        f"run {run_id} is of category {row[0]!r}, not {category!r}: these samples are stored"
        f" once, as run {run_id}"
    )


def annotate(conn: psycopg.Connection, outcomes: list[RunOutcome]) -> None:
    """Add the warnings of the checks above to the outcomes of a load (in place). They are
    advice: when the database went away during the load, the outcomes stay without them."""
    if conn.closed or conn.broken:
        return
    try:
        _annotate(conn, outcomes)
    except psycopg.OperationalError:
        return


def _annotate(conn: psycopg.Connection, outcomes: list[RunOutcome]) -> None:
    loaded = [o for o in outcomes if o.status == "loaded" and o.run_id is not None]
    gaps = coverage_warnings(conn, [o.run_id for o in loaded if o.run_id is not None])
    for o in loaded:
        for warning in gaps.get(o.run_id or 0, []):
            o.warn(warning)
    for o in outcomes:
        if o.status == "duplicate" and o.run_id is not None:
            note = other_category(conn, o.run_id, o.category)
            if note:
                o.warn(note)
    end_read(conn)
