"""A generated pathnode grid: the dissertation's hexagonal pattern (§4.2.3) over free space.

`build_hexgrid` replaces a terrain's navpoints and reachspecs by the lattice of
`sql/20_hexgrid.sql`: points `spacing` apart inside the terrain's extent (or a walkable
polygon), each at least `clearance` from every obstacle, joined to their six neighbours
where the segment keeps that clearance too. Obstacles stay. Route configurations are
re-snapped to the nearest new navpoint (and dropped when start and destination snap to one
navpoint), since the old navpoints go.
"""

from __future__ import annotations

import math
from contextlib import nullcontext
from pathlib import Path
from typing import Any

import psycopg
import shapely
from shapely.geometry import shape

from loaders.bulk import LoadReport, bulk_transaction, deferred_indexes, is_bulk
from loaders.jsonfile import read_json
from service.errors import InvalidInput, LoadError
from service.terrains import terrain_id

#: Upper bound on the lattice size, so a typo in --spacing cannot fill the disk.
MAX_NODES = 5_000_000

_EXTENT = """
SELECT ST_SetSRID(ST_Extent(g)::geometry, %(srid)s) FROM (
    SELECT geom AS g FROM iia.navpoint WHERE terrain_id = %(tid)s
    UNION ALL SELECT geom FROM iia.obstacle WHERE terrain_id = %(tid)s) s
"""

_BLOCKED = """
CREATE TEMP TABLE hex_blocked ON COMMIT DROP AS
SELECT iia_api.hexgrid_blocked(%(tid)s, %(area)s::geometry, %(clearance)s) AS g
"""

# Navpoint ids are drawn from the table's identity sequence up front, so the reachspecs can
# be built before the navpoints are inserted, without a join back on ext_id.
_NODES = """
CREATE TEMP TABLE hex_node ON COMMIT DROP AS
SELECT nextval(pg_get_serial_sequence('iia.navpoint', 'id')) AS id, n.i, n.j,
       ST_Force3D(n.geom) AS geom
FROM hex_blocked b,
     iia_api.hexgrid_nodes(%(area)s::geometry, b.g, %(spacing)s, %(rotation)s) n
"""

_EDGES = """
CREATE TEMP TABLE hex_edge ON COMMIT DROP AS
SELECT a.id AS source, b.id AS target, s.geom
FROM hex_node a
CROSS JOIN (VALUES (1, 0), (0, 1), (-1, 1)) AS d (di, dj)
JOIN hex_node b ON b.i = a.i + d.di AND b.j = a.j + d.dj
CROSS JOIN LATERAL (SELECT ST_MakeLine(a.geom, b.geom) AS geom) s
CROSS JOIN hex_blocked bl
WHERE ST_CoveredBy(s.geom, %(area)s::geometry)
  AND (bl.g IS NULL OR NOT ST_Intersects(bl.g, s.geom))
"""

_SAVE_CONFIGS = """
CREATE TEMP TABLE hex_config ON COMMIT DROP AS
SELECT c.id, c.name, s.geom AS start_geom, d.geom AS dest_geom
FROM iia.route_config c
JOIN iia.navpoint s ON s.id = c.start_id JOIN iia.navpoint d ON d.id = c.dest_id
WHERE c.terrain_id = %(tid)s
"""

_CLEAR_OLD = [
    "DELETE FROM iia.reachspec WHERE terrain_id = %(tid)s",
    # Navpoints that route configurations use stay (renamed) until those are re-snapped.
    """DELETE FROM iia.navpoint n WHERE n.terrain_id = %(tid)s AND NOT EXISTS (
         SELECT 1 FROM iia.route_config c WHERE c.terrain_id = %(tid)s
           AND n.id IN (c.start_id, c.dest_id))""",
    "UPDATE iia.navpoint SET ext_id = '~old/' || id WHERE terrain_id = %(tid)s",
]

_INSERT_NAVPOINTS = """
INSERT INTO iia.navpoint (id, terrain_id, ext_id, kind, flags, geom) OVERRIDING SYSTEM VALUE
SELECT id, %(tid)s, 'hex/' || i || '/' || j, 'pathnode', '{hexgrid}', geom FROM hex_node
ORDER BY id
"""

_INSERT_REACHSPECS = """
INSERT INTO iia.reachspec
    (terrain_id, source, target, length, cost_factor, collision_radius, two_way, geom)
SELECT %(tid)s, source, target, ST_3DLength(geom), 1, %(radius)s, true, geom FROM hex_edge
"""

_SNAP = """
SELECT c.id, c.name, s.id, s.ext_id, s.d, t.id, t.ext_id, t.d
FROM hex_config c
CROSS JOIN LATERAL (SELECT h.id, 'hex/' || h.i || '/' || h.j AS ext_id,
                           ST_Distance(h.geom, c.start_geom) AS d
                    FROM hex_node h ORDER BY h.geom <-> c.start_geom LIMIT 1) s
CROSS JOIN LATERAL (SELECT h.id, 'hex/' || h.i || '/' || h.j AS ext_id,
                           ST_Distance(h.geom, c.dest_geom) AS d
                    FROM hex_node h ORDER BY h.geom <-> c.dest_geom LIMIT 1) t
ORDER BY c.name
"""


def _walkable_area(path: Path) -> tuple[bytes, int | None]:
    """The union of a GeoJSON file's (multi)polygons as WKB, and the SRID its `crs` names."""
    file = str(path)
    doc = read_json(path)
    if not isinstance(doc, dict):
        raise LoadError(file, "not a GeoJSON object")
    if doc.get("type") == "FeatureCollection":
        geoms = [f.get("geometry") for f in doc.get("features") or [] if isinstance(f, dict)]
    elif doc.get("type") == "Feature":
        geoms = [doc.get("geometry")]
    else:
        geoms = [doc]
    polygons = []
    for k, g in enumerate(geoms):
        try:
            geom = shape(g)
        except (AttributeError, TypeError, ValueError, shapely.errors.GEOSException) as exc:
            raise LoadError(file, f"not a GeoJSON geometry: {exc}", record=f"feature {k}") from exc
        if geom.geom_type not in ("Polygon", "MultiPolygon"):
            raise LoadError(file, f"a walkable area is a (Multi)Polygon, not {geom.geom_type}",
                            record=f"feature {k}")  # fmt: skip
        polygons.append(geom)
    if not polygons:
        raise LoadError(file, "no polygons")
    srid = None
    name = ((doc.get("crs") or {}).get("properties") or {}).get("name", "")
    if isinstance(name, str) and name:
        code = name.rsplit(":", 1)[-1]
        if not code.isdigit():
            raise LoadError(file, f"unsupported crs {name!r}; use EPSG codes", record="crs")
        srid = int(code)
    return shapely.to_wkb(shapely.union_all(polygons)), srid


def _area(conn: psycopg.Connection, tid: int, srid: int, walkable: Path | None) -> Any:
    """The area to fill: the walkable polygon in the terrain's frame, or the extent."""
    if walkable is None:
        row = conn.execute(_EXTENT, {"tid": tid, "srid": srid}).fetchone()
        if row is None or row[0] is None:
            raise InvalidInput("the terrain has no navpoints or obstacles to take an extent "
                               "from; give a walkable polygon", field="walkable")  # fmt: skip
        return row[0]
    wkb, src = _walkable_area(Path(walkable))
    # RFC 7946 GeoJSON is lon/lat; on a game terrain (srid 0) it is taken in terrain units.
    src = src if src is not None else (4326 if srid else 0)
    area = conn.execute(
        "SELECT ST_Multi(ST_CollectionExtract(ST_MakeValid(CASE WHEN %(src)s = %(srid)s"
        " OR %(srid)s = 0 THEN ST_SetSRID(ST_GeomFromWKB(%(wkb)s), %(srid)s)"
        " ELSE ST_Transform(ST_SetSRID(ST_GeomFromWKB(%(wkb)s), %(src)s), %(srid)s) END), 3))",
        {"wkb": wkb, "src": src, "srid": srid},
    ).fetchone()
    assert area is not None
    return area[0]


def build_hexgrid(
    conn: psycopg.Connection,
    terrain: str,
    spacing: float,
    *,
    clearance: float | None = None,
    walkable: Path | None = None,
    rotation_deg: float = 0.0,
) -> LoadReport:
    """Replace the navigation graph of `terrain` by a hexagonal grid over its free space.

    `clearance` (terrain units, default 0: "does not touch") is kept by every navpoint and
    reachspec from every obstacle and stored as the reachspecs' collision radius. Runs in one
    `bulk_transaction` (commits when `conn` is idle); all or nothing.
    """
    if not (isinstance(spacing, int | float) and math.isfinite(spacing) and spacing > 0):
        raise InvalidInput("spacing must be a positive number", field="spacing")
    clear = 0.0 if clearance is None else float(clearance)
    if not (math.isfinite(clear) and clear >= 0):
        raise InvalidInput("clearance must be a number >= 0", field="clearance")
    report = LoadReport(terrain)
    with bulk_transaction(conn):
        tid = terrain_id(conn, terrain)
        row = conn.execute("SELECT srid FROM iia.terrain WHERE id = %s FOR UPDATE", (tid,))
        srid = int(row.fetchone()[0])  # type: ignore[index]
        area = _area(conn, tid, srid, walkable)
        size = conn.execute("SELECT ST_Area(ST_Envelope(%s::geometry)), ST_IsEmpty(%s::geometry)",
                            (area, area)).fetchone()  # fmt: skip
        assert size is not None
        if size[1]:
            raise InvalidInput("the walkable area is empty", field="walkable")
        if size[0] / (spacing * spacing * math.sqrt(3) / 2) > MAX_NODES:
            raise InvalidInput(f"spacing {spacing} gives more than {MAX_NODES} navpoints here",
                               field="spacing")  # fmt: skip
        p = {"tid": tid, "area": area, "spacing": float(spacing), "clearance": clear,
             "rotation": float(rotation_deg), "radius": clearance}  # fmt: skip
        conn.execute("SET LOCAL jit = off")  # its cost estimates of the lattice are far off
        with report.timed("lattice"):
            conn.execute(_BLOCKED, p)
            conn.execute(_NODES, p)
            conn.execute("ANALYZE hex_node")
            nodes = conn.execute("SELECT count(*) FROM hex_node").fetchone()
        if not nodes or not nodes[0]:
            raise InvalidInput("no free space for a grid: every lattice point is outside the "
                               "area or too close to an obstacle", field="spacing")  # fmt: skip
        with report.timed("edges"):
            edges = conn.execute(_EDGES, p).rowcount
        with report.timed("replace"):
            conn.execute(_SAVE_CONFIGS, p)
            for statement in _CLEAR_OLD:
                conn.execute(statement, p)
            report.counts["navpoints"] = conn.execute(_INSERT_NAVPOINTS, p).rowcount
            bulk = is_bulk(conn, "iia.reachspec", edges)
            with deferred_indexes(conn, "iia.reachspec") if bulk else nullcontext():
                report.counts["reachspecs"] = conn.execute(_INSERT_REACHSPECS, p).rowcount
        _resnap_configs(conn, report)
        conn.execute("DELETE FROM iia.navpoint WHERE terrain_id = %(tid)s AND ext_id LIKE '~old/%%'",
                     p)  # fmt: skip
        conn.execute("ANALYZE iia.navpoint")
        conn.execute("ANALYZE iia.reachspec")
        obstacles = conn.execute("SELECT count(*) FROM iia.obstacle WHERE terrain_id = %s", (tid,))
        report.counts["obstacles_kept"] = int(obstacles.fetchone()[0])  # type: ignore[index]
    return report


def _resnap_configs(conn: psycopg.Connection, report: LoadReport) -> None:
    """Point every route configuration at the new navpoints nearest its old ends."""
    kept = dropped = 0
    worst = 0.0
    for cid, name, s_id, s_ext, s_d, d_id, d_ext, d_d in conn.execute(_SNAP).fetchall():
        if s_id == d_id:
            conn.execute("DELETE FROM iia.route_config WHERE id = %s", (cid,))
            report.messages.append(f"route configuration {name!r} dropped: start and "
                                   f"destination both snap to {s_ext}")  # fmt: skip
            dropped += 1
            continue
        conn.execute("UPDATE iia.route_config SET start_id = %s, dest_id = %s WHERE id = %s",
                     (s_id, d_id, cid))  # fmt: skip
        report.messages.append(f"route configuration {name!r} re-snapped: start to {s_ext} "
                               f"({s_d:.3f} away), destination to {d_ext} ({d_d:.3f} away)")  # fmt: skip
        worst = max(worst, s_d, d_d)
        kept += 1
    report.counts["route_configs_resnapped"] = kept
    report.dropped["route_configs"] = dropped
    if kept:
        report.messages.append(f"largest re-snap distance {worst:.3f} (terrain units)")
