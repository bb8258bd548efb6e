"""Stage a terrain's navigation graph (navpoints, reachspecs, obstacles) and merge it.

Every graph loader (navgraph dump, OSM) fills the same three staging tables, by COPY, and
calls `merge_graph`: the rows are checked set-wise in SQL (so a bad record is named before
anything is written), then moved into `iia.navpoint`, `iia.reachspec` and `iia.obstacle`
with one INSERT … SELECT each. Navpoints are referred to by their external id; the
reachspecs' database ids, lengths (3-D distance unless given) and LineStringZ geometries
are derived in the merge.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from contextlib import nullcontext
from dataclasses import dataclass

import psycopg
from psycopg import sql

from loaders.bulk import LoadReport, analyze, create_staging, deferred_indexes, is_bulk
from service.errors import LoadError

NAVPOINT_STAGE = "stage_navpoint"
REACHSPEC_STAGE = "stage_reachspec"
OBSTACLE_STAGE = "stage_obstacle"

#: Staging columns; flags are one text value, `|`-separated.
NAVPOINT_COLUMNS = [
    ("ext_id", "text"),
    ("kind", "text"),
    ("x", "float8"),
    ("y", "float8"),
    ("z", "float8"),
    ("flags", "text"),
]
REACHSPEC_COLUMNS = [
    ("from_id", "text"),
    ("to_id", "text"),
    ("length", "float8"),
    ("cost_factor", "float8"),
    ("collision_radius", "float8"),
    ("flags", "text"),
    ("one_way", "boolean"),
]
OBSTACLE_COLUMNS = [("ext_id", "text"), ("kind", "text"), ("wkb", "bytea")]

FLAG_SEPARATOR = "|"


@dataclass(frozen=True)
class Origin:
    """Where staged rows came from, to name a bad one: its file and line, or its record."""

    navpoints: str
    reachspecs: str
    by_line: bool = False  # CSV: pos + 1 is the line (after the header); else a record index

    def error(self, table: str, pos: int, what: str, reason: str) -> LoadError:
        file = self.navpoints if table == "navpoint" else self.reachspecs
        if self.by_line:
            return LoadError(file, reason, line=pos + 1, record=what)
        return LoadError(file, reason, record=f"{table}s[{pos - 1}] {what}")


def create_graph_staging(conn: psycopg.Connection, *, obstacles: bool = False) -> None:
    create_staging(conn, NAVPOINT_STAGE, NAVPOINT_COLUMNS)
    create_staging(conn, REACHSPEC_STAGE, REACHSPEC_COLUMNS)
    if obstacles:
        create_staging(conn, OBSTACLE_STAGE, OBSTACLE_COLUMNS)


_NAVPOINT_CHECK = """
SELECT pos, coalesce(ext_id, ''), CASE
    WHEN ext_id IS NULL OR ext_id = '' THEN 'the navpoint id is missing'
    WHEN length(ext_id) > 500 THEN 'the navpoint id is longer than 500 characters'
    WHEN x IS NULL OR y IS NULL THEN 'x and y are required'
    WHEN NOT (abs(x) <= 1e10 AND abs(y) <= 1e10 AND abs(coalesce(z, 0)) <= 1e10) THEN 'a coordinate is not a finite number within ±1e10'
    WHEN length(kind) NOT BETWEEN 1 AND 100 THEN 'kind has 1 to 100 characters'
    END
FROM stage_navpoint
WHERE ext_id IS NULL OR ext_id = '' OR length(ext_id) > 500 OR x IS NULL OR y IS NULL
   OR NOT (abs(x) <= 1e10 AND abs(y) <= 1e10 AND abs(coalesce(z, 0)) <= 1e10) OR length(kind) NOT BETWEEN 1 AND 100
ORDER BY pos LIMIT 1
"""

_DUPLICATE_CHECK = """
SELECT max(pos), ext_id, min(pos) FROM stage_navpoint
GROUP BY ext_id HAVING count(*) > 1 ORDER BY min(pos) LIMIT 1
"""

_REACHSPEC_CHECK = """
SELECT pos, coalesce(from_id, '') || ' -> ' || coalesce(to_id, ''), CASE
    WHEN from_id IS NULL OR to_id IS NULL THEN 'from and to are required'
    WHEN from_id = to_id THEN 'a reachspec cannot join a navpoint to itself'
    WHEN cost_factor < 1 OR cost_factor IN ('NaN', 'Infinity', '-Infinity') THEN 'cost_factor must be a number >= 1'
    WHEN collision_radius < 0 OR collision_radius IN ('NaN', 'Infinity', '-Infinity')
        THEN 'collision_radius must be a number >= 0'
    WHEN length < 0 OR length IN ('NaN', 'Infinity', '-Infinity') THEN 'length must be a number >= 0'
    END
FROM stage_reachspec
WHERE from_id IS NULL OR to_id IS NULL OR from_id = to_id OR cost_factor < 1
   OR cost_factor IN ('NaN', 'Infinity', '-Infinity') OR collision_radius < 0 OR collision_radius IN ('NaN', 'Infinity', '-Infinity')
   OR length < 0 OR length IN ('NaN', 'Infinity', '-Infinity')
ORDER BY pos LIMIT 1
"""

_UNKNOWN_CHECK = """
SELECT r.pos, r.from_id || ' -> ' || r.to_id,
       CASE WHEN a.ext_id IS NULL THEN r.from_id ELSE r.to_id END
FROM stage_reachspec r
LEFT JOIN stage_navpoint a ON a.ext_id = r.from_id
LEFT JOIN stage_navpoint b ON b.ext_id = r.to_id
WHERE a.ext_id IS NULL OR b.ext_id IS NULL
ORDER BY r.pos LIMIT 1
"""

_INSERT_NAVPOINTS = """
INSERT INTO iia.navpoint (terrain_id, ext_id, kind, flags, geom)
SELECT %(tid)s, ext_id, coalesce(kind, 'pathnode'),
       coalesce(string_to_array(nullif(flags, ''), '|'), '{}'),
       ST_SetSRID(ST_MakePoint(x, y, coalesce(z, 0)), %(srid)s)
FROM stage_navpoint ORDER BY pos
"""

_INSERT_REACHSPECS = """
INSERT INTO iia.reachspec
    (terrain_id, source, target, length, cost_factor, collision_radius, flags, two_way, geom)
SELECT %(tid)s, a.id, b.id, coalesce(r.length, ST_3DDistance(a.geom, b.geom)),
       coalesce(r.cost_factor, 1), r.collision_radius,
       coalesce(string_to_array(nullif(r.flags, ''), '|'), '{}'),
       NOT coalesce(r.one_way, false), ST_MakeLine(a.geom, b.geom)
FROM stage_reachspec r
JOIN iia.navpoint a ON a.terrain_id = %(tid)s AND a.ext_id = r.from_id
JOIN iia.navpoint b ON b.terrain_id = %(tid)s AND b.ext_id = r.to_id
ORDER BY r.pos
"""

_INSERT_OBSTACLES = """
INSERT INTO iia.obstacle (terrain_id, ext_id, kind, geom)
SELECT %(tid)s, ext_id, coalesce(kind, 'building'), g
FROM (SELECT pos, ext_id, kind,
             ST_Multi(ST_UnaryUnion(ST_CollectionExtract(ST_MakeValid(
                 ST_SetSRID(ST_Force2D(ST_GeomFromWKB(wkb)), %(srid)s)), 3))) AS g
      FROM stage_obstacle) s
WHERE NOT ST_IsEmpty(g) AND ST_IsValid(g)
ORDER BY pos
"""


def check_graph(conn: psycopg.Connection, origin: Origin, report: LoadReport) -> None:
    """Raise a LoadError naming the first bad staged record; nothing has been written yet.

    Unknown navpoints are found after the reachspec insert (its joins drop them: fewer rows
    than staged), which spares the success path an anti-join.
    """
    with report.timed("check_navpoints"):
        analyze(conn, NAVPOINT_STAGE)
        row = conn.execute(_NAVPOINT_CHECK).fetchone()
        if row is not None:
            raise origin.error("navpoint", row[0], f"id {row[1]!r}", row[2])
        row = conn.execute(_DUPLICATE_CHECK).fetchone()
        if row is not None:
            first = f"line {row[2] + 1}" if origin.by_line else f"navpoints[{row[2] - 1}]"
            what = f"duplicate id (first at {first})"
            raise origin.error("navpoint", row[0], f"id {row[1]!r}", what)
    with report.timed("check_reachspecs"):
        analyze(conn, REACHSPEC_STAGE)
        row = conn.execute(_REACHSPEC_CHECK).fetchone()
        if row is not None:
            raise origin.error("reachspec", row[0], row[1], row[2])


def _raise_unknown(conn: psycopg.Connection, origin: Origin) -> None:
    row = conn.execute(_UNKNOWN_CHECK).fetchone()
    assert row is not None, "a reachspec was not inserted, but all its navpoints exist"
    raise origin.error("reachspec", row[0], row[1], f"unknown navpoint {row[2]!r}")


def _staged(conn: psycopg.Connection, stage: str) -> int:
    row = conn.execute(sql.SQL("SELECT count(*) FROM {}").format(sql.Identifier(stage))).fetchone()
    return int(row[0]) if row else 0


def load_table(
    conn: psycopg.Connection,
    terrain_id: int,
    name: str,
    rows: int,
    fill: Callable[[], int],
    report: LoadReport,
    short: Callable[[], None] | None = None,
) -> None:
    """Fill `iia.navpoint` or `iia.reachspec` of terrain `terrain_id` (`name`: navpoints, reachspecs) with `rows` rows
    by `fill` (it returns the count stored; `short` raises the error of a short count).

    A bulk load (see `is_bulk`) re-builds the table's plain indexes, primary key, the
    external-id unique key and the foreign keys once at the end instead of maintaining them
    row by row: ids come from the sequence, the ext_ids were checked unique, the terrain is
    new; (terrain_id, id) stays, other tables' foreign keys need it. The reachspec insert
    trigger, which would only clear this terrain's component cache, is dropped so that it
    does not capture every new row; its work is done here after the insert.
    """
    table = f"iia.{name[:-1]}"
    bulk = is_bulk(conn, table, rows)
    start = time.perf_counter()
    triggers = name == "reachspecs"  # only the trigger whose work is known and done below
    deferred = deferred_indexes(conn, table, unique=True, insert_triggers=triggers)
    with deferred if bulk else nullcontext():
        with report.timed(f"insert_{name}"):
            report.counts[name] = fill()
        if short is not None and report.counts[name] < rows:
            short()
    if bulk and name == "reachspecs":
        conn.execute("DELETE FROM iia.component_cache WHERE terrain_id = %s", (terrain_id,))
    conn.execute(sql.SQL("ANALYZE {}").format(sql.SQL(table)))
    elapsed = time.perf_counter() - start - report.seconds[f"insert_{name}"]
    report.seconds[f"index_{name}"] = elapsed  # re-building indexes and keys, analyze


def merge_graph(
    conn: psycopg.Connection,
    terrain_id: int,
    srid: int,
    origin: Origin,
    report: LoadReport,
    *,
    obstacles: bool = False,
) -> None:
    """Check the staged graph, then insert it into terrain `terrain_id` (`load_table`).

    Row counts and phase timings go into `report`.
    """
    check_graph(conn, origin, report)
    params = {"tid": terrain_id, "srid": srid}
    # The reachspec insert hashes the terrain's navpoints twice (by external id): in memory.
    conn.execute("SET LOCAL work_mem = '256MB'")
    for name, stage, query in (
        ("navpoints", NAVPOINT_STAGE, _INSERT_NAVPOINTS),
        ("reachspecs", REACHSPEC_STAGE, _INSERT_REACHSPECS),
    ):
        load_table(
            conn,
            terrain_id,
            name,
            _staged(conn, stage),
            lambda q=query: conn.execute(q, params).rowcount,  # type: ignore[misc]
            report,
            (lambda: _raise_unknown(conn, origin)) if name == "reachspecs" else None,
        )
    if obstacles:
        with report.timed("insert_obstacles"):
            report.counts["obstacles"] = conn.execute(_INSERT_OBSTACLES, params).rowcount
