"""Stored runs: the one check that a run exists (`require_run`), creating an empty run,
writing a planned route (run + run_segment rows), reading runs back, deleting them."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import psycopg
from psycopg import sql
from psycopg.rows import dict_row
from psycopg.types.json import Jsonb

from service.errors import InvalidInput, NotFound
from service.terrains import find_terrain, route_config_id

if TYPE_CHECKING:
    from service.planner.iia import Plan, Segment


def no_run(run_id: int) -> NotFound:
    """The error of an unknown run id (raise it where a query found no run)."""
    return NotFound(f"no run with id {run_id}", field="run_id")


def no_observations_hint(conn: psycopg.Connection, run_id: int) -> str:
    """Why a run has no observations, and how to give it some."""
    row = conn.execute("SELECT source FROM iia.run WHERE id = %s", (run_id,)).fetchone()
    if row is not None and row[0] in ("iia", "astar"):
        return (
            f"run {run_id} has no observations: it is a planned route that was never followed;"
            f" `iia follow --run {run_id}` (POST /runs/{run_id}/follow) samples it"
        )
    return (
        f"run {run_id} has no observations yet: load its log with `iia load observations`"
        f" (POST /runs/{run_id}/observations)"
    )


def require_run(conn: psycopg.Connection, run_id: int, *, observed: bool = False) -> int:
    """The terrain id of run `run_id`; NotFound when there is no such run and, with
    `observed`, also when it has no observations (a 404 for whatever is measured of it:
    its metrics, its assessment, its export)."""
    row = conn.execute(
        "SELECT r.terrain_id, EXISTS (SELECT 1 FROM iia.observation o WHERE o.run_id = r.id)"
        " FROM iia.run r WHERE r.id = %s",
        (run_id,),
    ).fetchone()
    if row is None:
        raise no_run(run_id)
    if observed and not row[1]:
        raise NotFound(no_observations_hint(conn, run_id), field="run_id")
    return int(row[0])


def create_empty_run(
    conn: psycopg.Connection,
    terrain: str,
    *,
    category: str,
    subject: str | None = None,
    config: str | None = None,
    source: str = "human",
    ext_key: str | None = None,
    notes: str | None = None,
) -> int:
    """Create an empty run (its observations are stored afterwards) on `terrain`, optionally
    of its route configuration `config`; returns its id. NotFound naming `name` or `config`."""
    tid = find_terrain(conn, terrain, field="name").id
    config_id = None
    if config is not None:
        config_id = route_config_id(conn, tid, config)
        if config_id is None:
            raise NotFound(
                f"no route configuration named {config!r} on {terrain!r}", field="config"
            )
    row = conn.execute(
        "INSERT INTO iia.run (terrain_id, route_config_id, category, subject, source, ext_key,"
        " notes) VALUES (%s, %s, %s, %s, %s, %s, %s) RETURNING id",
        (tid, config_id, category, subject, source, ext_key, notes),
    ).fetchone()
    assert row is not None
    return int(row[0])


_INSERT_RUN = """
INSERT INTO iia.run (terrain_id, route_config_id, category, source, params, seed, start_id,
                     dest_id, navpoints, geom, length, cost)
SELECT %(tid)s, %(config)s, %(category)s, %(source)s, %(params)s, %(seed)s, %(start)s, %(dest)s,
       %(nav)s::bigint[],
       (SELECT ST_MakeLine(n.geom ORDER BY o.ord)
          FROM unnest(%(nav)s::bigint[]) WITH ORDINALITY AS o(id, ord)
          JOIN iia.navpoint n ON n.id = o.id),
       %(length)s, %(cost)s
RETURNING id
"""


@dataclass(frozen=True)
class NewRun:
    """A planned route to store as a run."""

    terrain_id: int
    srid: int
    category: str
    source: str
    route_config_id: int | None
    params: dict[str, Any]
    seed: int | None
    plan: Plan


def _run_row(run: NewRun) -> dict[str, Any]:
    return {
        "tid": run.terrain_id,
        "config": run.route_config_id,
        "category": run.category,
        "source": run.source,
        "params": Jsonb(run.params),
        "seed": run.seed,
        "start": run.plan.navpoints[0],
        "dest": run.plan.navpoints[-1],
        "nav": run.plan.navpoints,
        "length": run.plan.length,
        "cost": run.plan.cost,
    }


_SEGMENT_COLUMNS = (
    "run_id", "k", "from_id", "target_id", "kind", "reach", "box", "heading_deg",
    "candidate_count", "path", "walked", "fallback", "window_min", "window_max",
    "turn_min_deg", "turn_max_deg", "target_distance", "target_turn_deg", "rejected",
)  # fmt: skip
_COPY_SEGMENTS = sql.SQL("COPY iia.run_segment ({}) FROM STDIN").format(
    sql.SQL(", ").join(map(sql.Identifier, _SEGMENT_COLUMNS))
)


def _envelope(box: tuple[float, float, float, float] | None, srid: int) -> str | None:
    """The box as EWKT of the polygon ST_MakeEnvelope makes (the same ring, exact doubles)."""
    if box is None:
        return None
    x0, y0, x1, y1 = (repr(float(v)) for v in box)
    return f"SRID={srid};POLYGON(({x0} {y0},{x0} {y1},{x1} {y1},{x1} {y0},{x0} {y0}))"


def _segment_row(run_id: int, srid: int, s: Segment) -> tuple[Any, ...]:
    window, turns = s.window or (None, None), s.turn_limits or (None, None)
    return (
        run_id, s.k, s.from_id, s.target_id, s.kind, s.reach, _envelope(s.box, srid),
        s.heading_deg, s.candidate_count, s.path, s.walked, s.fallback, window[0], window[1],
        turns[0], turns[1], s.target_distance, s.target_turn_deg, s.rejected,
    )  # fmt: skip


def copy_segments(cur: psycopg.Cursor[Any], runs: Sequence[tuple[int, NewRun]]) -> None:
    """COPY the segments of the stored runs (run id, run) into iia.run_segment."""
    with cur.copy(_COPY_SEGMENTS) as copy:
        for run_id, r in runs:
            for s in r.plan.segments:
                copy.write_row(_segment_row(run_id, r.srid, s))


def store_run(
    conn: psycopg.Connection,
    *,
    terrain_id: int,
    srid: int,
    category: str,
    source: str,
    route_config_id: int | None,
    params: dict[str, Any],
    seed: int | None,
    plan: Plan,
) -> int:
    """Insert the run and its segments; returns the run id (the caller owns the transaction)."""
    run = NewRun(terrain_id, srid, category, source, route_config_id, params, seed, plan)
    row = conn.execute(_INSERT_RUN, _run_row(run)).fetchone()
    assert row is not None
    run_id = int(row[0])
    with conn.cursor() as cur:
        copy_segments(cur, [(run_id, run)])
    return run_id


# A run as it is answered: its columns, the names it refers to and its paths (GeoJSON in
# the terrain's frame and in WGS 84), from `r` (iia.run, or the rows an INSERT returned).
RUN_OUT = """
SELECT r.id AS run_id, t.name AS terrain, t.srid AS terrain_srid, r.category, r.source,
       c.name AS route_config, r.subject, r.params, r.seed, r.start_id, r.dest_id, r.navpoints,
       r.length, r.cost, r.created_at,
       ST_3DDistance(s.geom, d.geom) AS straight_line_distance,
       ST_AsGeoJSON(r.geom)::json AS path,
       CASE WHEN t.srid <> 0 AND r.geom IS NOT NULL
                 AND EXISTS (SELECT 1 FROM spatial_ref_sys WHERE srid = t.srid)
            THEN ST_AsGeoJSON(ST_Transform(
           CASE WHEN ST_SRID(r.geom) = 0 THEN ST_SetSRID(r.geom, t.srid) ELSE r.geom END,
           4326))::json END AS path_wgs84
FROM {runs} r
JOIN iia.terrain t ON t.id = r.terrain_id
LEFT JOIN iia.route_config c ON c.id = r.route_config_id
LEFT JOIN iia.navpoint s ON s.id = r.start_id
LEFT JOIN iia.navpoint d ON d.id = r.dest_id
"""
_RUN = sql.SQL(RUN_OUT + "WHERE r.id = ANY(%s)").format(runs=sql.SQL("iia.run"))

_SEGMENTS = """
SELECT run_id, k, kind, from_id, target_id, reach, heading_deg, candidate_count, path, walked,
       fallback, window_min, window_max, turn_min_deg, turn_max_deg, target_distance,
       target_turn_deg, rejected,
       CASE WHEN box IS NOT NULL THEN
           ARRAY[ST_XMin(box), ST_YMin(box), ST_XMax(box), ST_YMax(box)] END AS box
FROM iia.run_segment WHERE run_id = ANY(%s) ORDER BY run_id, k
"""


def ext_ids(conn: psycopg.Connection, ids: set[int]) -> dict[int, str]:
    if not ids:
        return {}
    rows = conn.execute(
        "SELECT id, ext_id FROM iia.navpoint WHERE id = ANY(%s)", (sorted(ids),)
    ).fetchall()
    return {int(r[0]): str(r[1]) for r in rows}


def _segment_out(s: dict[str, Any], ext: dict[int, str]) -> dict[str, Any]:
    out = {
        "k": s["k"],
        "kind": s["kind"],
        "from": ext.get(s["from_id"]),
        "target": ext.get(s["target_id"]),
        "reach": s["reach"],
        "box": s["box"],
        "heading_deg": s["heading_deg"],
        "candidate_count": s["candidate_count"],
        "window": None if s["window_min"] is None else [s["window_min"], s["window_max"]],
        "turn_limits_deg": (
            None if s["turn_min_deg"] is None else [s["turn_min_deg"], s["turn_max_deg"]]
        ),
        "target_distance": s["target_distance"],
        "target_turn_deg": s["target_turn_deg"],
        "rejected": s["rejected"],
        "fallback": s["fallback"],
        "path": [ext.get(i) for i in s["path"]],
        "walked": [ext.get(i) for i in s["walked"]],
    }
    return out


def get_run(conn: psycopg.Connection, run_id: int) -> dict[str, Any]:
    """A stored run: parameters, navpoint sequence (ext ids), GeoJSON path, segments."""
    found = get_runs(conn, [run_id])
    if not found:
        raise no_run(run_id)
    return found[0]


def get_runs(conn: psycopg.Connection, run_ids: Sequence[int]) -> list[dict[str, Any]]:
    """The stored runs of `run_ids` (as `get_run` answers each), in that order, in three
    queries whatever their number; ids that are not runs are left out."""
    with conn.cursor(row_factory=dict_row) as cur:
        runs = {r["run_id"]: r for r in cur.execute(_RUN, (list(run_ids),)).fetchall()}
        segments: dict[int, list[dict[str, Any]]] = {i: [] for i in runs}
        for s in cur.execute(_SEGMENTS, (list(runs),)).fetchall():
            segments[s["run_id"]].append(s)
    ids: set[int] = set()
    for run in runs.values():
        ids.update(run["navpoints"] or [])
        ids.update(i for i in (run["start_id"], run["dest_id"]) if i is not None)
    for s in (s for group in segments.values() for s in group):
        ids.update(s["path"])
        ids.update((s["from_id"], s["target_id"]))
    ext = ext_ids(conn, ids)
    return [run_out(runs[i], segments[i], ext) for i in run_ids if i in runs]


def run_out(
    run: dict[str, Any], segments: list[dict[str, Any]], ext: dict[int, str]
) -> dict[str, Any]:
    out = {
        k: run[k]
        for k in (
            "run_id",
            "terrain",
            "category",
            "source",
            "route_config",
            "subject",
            "params",
            "seed",
            "length",
            "cost",
            "straight_line_distance",
            "path",
            "path_wgs84",
        )
    }
    out["created_at"] = run["created_at"].isoformat()
    out["start"] = ext.get(run["start_id"]) if run["start_id"] is not None else None
    out["destination"] = ext.get(run["dest_id"]) if run["dest_id"] is not None else None
    out["navpoint_ids"] = run["navpoints"]
    out["navpoints"] = [ext.get(i) for i in run["navpoints"] or []]
    out["segments"] = [_segment_out(s, ext) for s in segments]
    fallbacks: dict[str, int] = {}
    for s in segments:
        for label in (s["fallback"] or "").split("+"):
            if label:
                fallbacks[label] = fallbacks.get(label, 0) + 1
    out["fallbacks"] = fallbacks
    return out


def list_runs(
    conn: psycopg.Connection,
    *,
    terrain_id: int | None,
    category: str | None,
    limit: int,
    offset: int,
    config: str | None = None,
) -> list[dict[str, Any]]:
    """Run summaries, newest first, optionally of one terrain, category and/or route
    configuration (by name); `observations` says whether the run has samples."""
    # SQLAlchemy Core (service/models.py) builds only the filters asked for; imported here,
    # not at the top, so that the CLI's commands that store runs do not load it
    from sqlalchemy import exists, func, select

    from service.models import fetch_dicts, observation, route_config, run, terrain

    query = (
        select(
            run.c.id.label("run_id"),
            terrain.c.name.label("terrain"),
            run.c.category,
            run.c.source,
            run.c.seed,
            run.c.length,
            func.cardinality(run.c.navpoints).label("navpoint_count"),
            route_config.c.name.label("route_config"),
            run.c.subject,
            exists().where(observation.c.run_id == run.c.id).label("observations"),
            run.c.created_at,
        )
        .join_from(run, terrain)
        .outerjoin(route_config, route_config.c.id == run.c.route_config_id)
        .order_by(run.c.id.desc())
        .limit(limit)
        .offset(offset)
    )
    if terrain_id is not None:
        query = query.where(run.c.terrain_id == terrain_id)
    if category is not None:
        query = query.where(run.c.category == category)
    if config is not None:
        query = query.where(route_config.c.name == config)
    rows = fetch_dicts(conn, query)
    for r in rows:
        r["created_at"] = r["created_at"].isoformat()
    return rows


#: Runs one `delete_runs` call takes at most (the CLI's list; HTTP deletes one).
MAX_DELETE = 10_000


def delete_runs(conn: psycopg.Connection, run_ids: list[int]) -> dict[str, int]:
    """Delete runs with their observations, segments and stored metrics, in one transaction;
    all or nothing: NotFound (naming them) when any id is not a run. Returns the counts."""
    ids = sorted(set(run_ids))
    if not ids or len(ids) > MAX_DELETE:
        raise InvalidInput(f"give 1 to {MAX_DELETE} run ids", field="run_id")
    with conn.transaction():
        found = {
            int(r[0])
            for r in conn.execute(
                "SELECT id FROM iia.run WHERE id = ANY(%s) FOR UPDATE", (ids,)
            ).fetchall()
        }
        missing = [i for i in ids if i not in found]
        if missing:
            listed = ", ".join(map(str, missing[:10])) + (" …" if len(missing) > 10 else "")
            word = "id" if len(missing) == 1 else "ids"
            raise NotFound(f"no run with {word} {listed}; nothing deleted", field="run_id")
        counts: dict[str, int] = {"runs": len(ids)}
        for key, table in (
            ("observations", "observation"),
            ("segments", "run_segment"),
            ("metrics", "run_metric_store"),
        ):
            row = conn.execute(
                sql.SQL("SELECT count(*) FROM {} WHERE run_id = ANY(%s)").format(
                    sql.Identifier("iia", table)
                ),
                (ids,),
            ).fetchone()
            counts[key] = int(row[0]) if row else 0
        # run_segment and run_metric_store go by ON DELETE CASCADE, the observations by the
        # statement trigger of iia.run (migration 0003).
        conn.execute("DELETE FROM iia.run WHERE id = ANY(%s)", (ids,))
    return counts
