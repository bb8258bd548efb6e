"""What the viewer draws besides the tiles: a terrain's frame (extent, projection, tile grid,
route configurations), a run's track (its samples or its planned path) and an IIA* run's
segments with the visible box of each step, all in the terrain's coordinates."""

from __future__ import annotations

import math
from typing import Any

import psycopg
from psycopg.rows import dict_row

from service.attribution import OSM_ATTRIBUTION, OSM_ATTRIBUTION_HTML, is_osm
from service.runs import no_run
from service.terrains import terrain_id, terrain_info
from service.viewer.tiles import DETAIL_EXTENT, MAX_ZOOM, TileCaps, TileGrid

#: Route configurations listed in a terrain's view, at most.
MAX_CONFIGS = 2000
#: Vertices of a track, at most (a longer trace is thinned evenly).
MAX_TRACK_POINTS = 20_000
TILE_PX = 512

_CONFIGS = """
SELECT c.name, s.ext_id AS start, ST_X(s.geom) AS sx, ST_Y(s.geom) AS sy,
       d.ext_id AS destination, ST_X(d.geom) AS dx, ST_Y(d.geom) AS dy
FROM iia.route_config c
JOIN iia.navpoint s ON s.id = c.start_id
JOIN iia.navpoint d ON d.id = c.dest_id
WHERE c.terrain_id = %s ORDER BY c.name LIMIT %s
"""


def terrain_view(conn: psycopg.Connection, name: str) -> dict[str, Any]:
    """The terrain's frame for the viewer: counts, extent, projection (proj4 text when
    georeferenced), the tile grid and its URL, the caps, configurations and categories."""
    info = terrain_info(conn, name, components=False)
    tid = terrain_id(conn, name)
    extent = info["extent"]
    grid = TileGrid.around(tuple(extent) if extent else None)
    proj4 = None
    if info["srid"]:
        row = conn.execute(
            "SELECT proj4text FROM spatial_ref_sys WHERE srid = %s", (info["srid"],)
        ).fetchone()
        proj4 = row[0].strip() if row and row[0] else None
    with conn.cursor(row_factory=dict_row) as cur:
        configs = cur.execute(_CONFIGS, (tid, MAX_CONFIGS)).fetchall()
        cats = cur.execute(
            "SELECT category, count(*) AS runs FROM iia.run WHERE terrain_id = %s"
            " GROUP BY category ORDER BY category",
            (tid,),
        ).fetchall()
    caps = TileCaps()
    # deeper than a centimetre per pixel shows nothing new
    px_m = grid.size * float(info["unit_m"]) / TILE_PX
    max_zoom = max(1, min(MAX_ZOOM, math.ceil(math.log2(max(px_m / 0.01, 2.0)))))
    osm = is_osm(info["source"], int(info["srid"]))
    return {
        **info,
        "proj4": proj4,
        "osm": osm,
        "attribution": OSM_ATTRIBUTION if osm else None,
        # OpenStreetMap's raster tiles behind a georeferenced terrain (the viewer's backdrop)
        "backdrop_attribution": OSM_ATTRIBUTION_HTML if proj4 else None,
        "origin": None if extent is None else [extent[0], extent[1]],
        "tiles": {
            "url": f"/terrains/{{name}}/tiles/{{z}}/{{x}}/{{y}}.mvt?grid={grid.as_param()}",
            "grid": [grid.x0, grid.y0, grid.size],
            "tile_px": TILE_PX,
            "extent": DETAIL_EXTENT,
            "max_zoom": max_zoom,
            "caps": {
                "reachspecs": caps.reachspecs,
                "scan": caps.scan,
                "navpoints": caps.navpoints,
                "obstacles": caps.obstacles,
            },
        },
        "configs": [
            {
                "name": c["name"],
                "start": {"navpoint": c["start"], "x": c["sx"], "y": c["sy"]},
                "destination": {"navpoint": c["destination"], "x": c["dx"], "y": c["dy"]},
            }
            for c in configs
        ],
        "configs_truncated": len(configs) == MAX_CONFIGS,
        "categories": [dict(c) for c in cats],
    }


_TRACK = """
WITH s AS (
    SELECT o.seq, o.geom FROM iia.observation o
    WHERE o.run_id = %(run)s AND (o.seq %% %(step)s = 0 OR o.seq = %(last)s)
)
SELECT ST_AsGeoJSON(ST_Force2D(ST_MakeLine(s.geom ORDER BY s.seq)))::json, count(*)
FROM s
"""


def run_track(
    conn: psycopg.Connection, run_id: int, max_points: int = MAX_TRACK_POINTS
) -> dict[str, Any]:
    """The run's samples as a 2-D line (`kind` observed), thinned evenly to at most
    `max_points` vertices (first and last kept); a run without samples gives its planned
    path (`kind` planned); neither: `geometry` null."""
    row = conn.execute(
        "SELECT r.id, r.category, (SELECT max(seq) FROM iia.observation o WHERE o.run_id = r.id),"
        " (SELECT count(*) FROM iia.observation o WHERE o.run_id = r.id),"
        " ST_AsGeoJSON(ST_Force2D(r.geom))::json, ST_NPoints(r.geom)"
        " FROM iia.run r WHERE r.id = %s",
        (run_id,),
    ).fetchone()
    if row is None:
        raise no_run(run_id)
    _, _, last, n, planned, planned_n = row
    if n:
        step = max(1, math.ceil(int(n) / max(2, max_points - 1)))
        geo, points = conn.execute(
            _TRACK, {"run": run_id, "step": step, "last": int(last)}
        ).fetchone()  # type: ignore[misc]
        return {
            "run_id": run_id,
            "kind": "observed",
            "samples": int(n),
            "points": int(points),
            "step": step,
            "geometry": geo,
        }
    return {
        "run_id": run_id,
        "kind": "planned" if planned is not None else None,
        "samples": 0,
        "points": int(planned_n or 0),
        "step": 1,
        "geometry": planned,
    }


_SEGMENTS = """
SELECT s.k, s.kind, s.reach, s.heading_deg, s.candidate_count, s.rejected, s.fallback,
       s.window_min, s.window_max, s.turn_min_deg, s.turn_max_deg, s.target_distance,
       s.target_turn_deg,
       CASE WHEN s.box IS NOT NULL THEN
           ARRAY[ST_XMin(s.box), ST_YMin(s.box), ST_XMax(s.box), ST_YMax(s.box)] END AS box,
       f.ext_id AS from_ext, ARRAY[ST_X(f.geom), ST_Y(f.geom)] AS from_xy,
       t.ext_id AS target_ext, ARRAY[ST_X(t.geom), ST_Y(t.geom)] AS target_xy,
       ARRAY(SELECT ARRAY[ST_X(n.geom), ST_Y(n.geom)]
             FROM unnest(s.path) WITH ORDINALITY AS p(id, ord)
             JOIN iia.navpoint n ON n.id = p.id ORDER BY p.ord) AS path_xy,
       ARRAY(SELECT ARRAY[ST_X(n.geom), ST_Y(n.geom)]
             FROM unnest(s.walked) WITH ORDINALITY AS p(id, ord)
             JOIN iia.navpoint n ON n.id = p.id ORDER BY p.ord) AS walked_xy
FROM iia.run_segment s
LEFT JOIN iia.navpoint f ON f.id = s.from_id
LEFT JOIN iia.navpoint t ON t.id = s.target_id
WHERE s.run_id = %s ORDER BY s.k
"""


def run_segments(conn: psycopg.Connection, run_id: int) -> dict[str, Any]:
    """Every stored IIA* segment of the run with coordinates: the visible box the candidates
    were drawn from, the walker's position and heading, the chosen target, the segment's
    A* path and the part of it walked."""
    exists = conn.execute("SELECT source FROM iia.run WHERE id = %s", (run_id,)).fetchone()
    if exists is None:
        raise no_run(run_id)
    with conn.cursor(row_factory=dict_row) as cur:
        rows = cur.execute(_SEGMENTS, (run_id,)).fetchall()
    segments = []
    for s in rows:
        segments.append(
            {
                "k": s["k"],
                "kind": s["kind"],
                "box": s["box"],
                "from": {"navpoint": s["from_ext"], "xy": s["from_xy"]},
                "target": {"navpoint": s["target_ext"], "xy": s["target_xy"]},
                "heading_deg": s["heading_deg"],
                "reach": s["reach"],
                "candidate_count": s["candidate_count"],
                "rejected": s["rejected"],
                "window": None if s["window_min"] is None else [s["window_min"], s["window_max"]],
                "turn_limits_deg": (
                    None if s["turn_min_deg"] is None else [s["turn_min_deg"], s["turn_max_deg"]]
                ),
                "target_distance": s["target_distance"],
                "target_turn_deg": s["target_turn_deg"],
                "fallback": s["fallback"],
                "path": s["path_xy"],
                "walked": s["walked_xy"],
            }
        )
    return {"run_id": run_id, "source": exists[0], "segments": segments}
