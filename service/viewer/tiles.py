"""Vector tiles (Mapbox Vector Tile, `ST_AsMVT`) of a terrain's reachspecs, navpoints and
obstacles, in the terrain's own planar coordinates.

The tile grid is square, laid over the terrain by the viewer (`TileGrid`: the south-west
corner and the side of zoom level 0) and named in the tile URL, so the service keeps no
state per terrain. Tile (z, x, y) is the x-th column from the west and the y-th row from the
north of the 2^z × 2^z tiles of the grid, as OpenLayers' XYZ grids count them.

Each layer is selected by the planner's primary filter, `geom && envelope` on the GiST index,
and bounded (`TileCaps`): a tile whose envelope holds at most `reachspecs` edges carries them
all at full resolution (extent 4096, with id, two-way flag and cost factor); a denser tile —
a coarse zoom over a large graph, where edges are shorter than a pixel — carries the edges
quantised to a coarse lattice (extent 128) and de-duplicated, which draws the same picture
with a bounded number of features; at most `scan` edges are read for it. Navpoints come
only when at most `navpoints` lie in the tile (so they appear on zoom); obstacles up to
`obstacles`. The response headers say what was cut.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import psycopg
from psycopg import sql

from service.errors import InvalidInput, NotFound

MAX_ZOOM = 22
DETAIL_EXTENT = 4096
COARSE_EXTENT = 128
MAX_COORD = 1e10


@dataclass(frozen=True)
class TileCaps:
    """Per-tile bounds (documented in docs/viewer.md)."""

    reachspecs: int = 20_000  # above this, the tile is generalised
    scan: int = 400_000  # edges read at most for a generalised tile
    navpoints: int = 2_000  # above this, the tile has no navpoint layer
    obstacles: int = 5_000


@dataclass(frozen=True)
class TileGrid:
    """Zoom level 0: one square tile with south-west corner (x0, y0) and side `size`."""

    x0: float
    y0: float
    size: float

    @staticmethod
    def parse(text: str) -> TileGrid:
        """`x0,y0,size` (terrain units), as the view endpoint writes it into the tile URL."""
        try:
            x0, y0, size = (float(v) for v in text.split(","))
        except ValueError:
            raise InvalidInput("grid must be three numbers: x0,y0,size", field="grid") from None
        if not all(math.isfinite(v) and abs(v) <= MAX_COORD for v in (x0, y0, size)):
            raise InvalidInput("grid values must be finite and at most 1e10", field="grid")
        if size <= 0:
            raise InvalidInput("the grid size must be positive", field="grid")
        return TileGrid(x0, y0, size)

    @staticmethod
    def around(extent: tuple[float, float, float, float] | None) -> TileGrid:
        """A grid whose level-0 tile holds the extent with a 5 % margin."""
        if extent is None:
            return TileGrid(-1.0, -1.0, 2.0)
        xmin, ymin, xmax, ymax = extent
        side = max(xmax - xmin, ymax - ymin) or 1.0
        size = side * 1.1
        cx, cy = (xmin + xmax) / 2, (ymin + ymax) / 2
        return TileGrid(cx - size / 2, cy - size / 2, size)

    def as_param(self) -> str:
        return f"{self.x0!r},{self.y0!r},{self.size!r}"

    def bounds(self, z: int, x: int, y: int) -> tuple[float, float, float, float]:
        """xmin, ymin, xmax, ymax of tile (z, x, y); row 0 is the northernmost."""
        if not 0 <= z <= MAX_ZOOM:
            raise InvalidInput(f"zoom must lie in 0..{MAX_ZOOM}", field="z")
        n = 1 << z
        if not (0 <= x < n and 0 <= y < n):
            raise InvalidInput(f"tile x and y must lie in 0..{n - 1} at zoom {z}", field="x")
        side = self.size / n
        top = self.y0 + self.size
        return (self.x0 + x * side, top - (y + 1) * side, self.x0 + (x + 1) * side, top - y * side)


@dataclass(frozen=True)
class Tile:
    """An encoded tile and what it holds."""

    data: bytes
    reachspecs: int
    navpoints: int | None  # None: left out (too many in the tile)
    obstacles: int
    generalised: bool
    truncated: bool  # a cap cut a layer


_SRIDS = """
SELECT (SELECT ST_SRID(geom) FROM iia.navpoint WHERE terrain_id = t.id LIMIT 1),
       (SELECT ST_SRID(geom) FROM iia.obstacle WHERE terrain_id = t.id LIMIT 1)
FROM iia.terrain t WHERE t.id = %s
"""

# The primary filter of every layer: the GiST index on geom, the terrain a filter
# (`terrain_id + 0` keeps the planner off the terrain_id btree, as in the IIA* box queries).
_IN_TILE = (
    "{a}.terrain_id + 0 = %(tid)s"
    " AND {a}.geom && ST_MakeEnvelope(%(fx0)s, %(fy0)s, %(fx1)s, %(fy1)s, %({srid})s)"
)
_TILE_GEOM = (
    "ST_AsMVTGeom(ST_Force2D({a}.geom), ST_MakeBox2D(ST_Point(%(x0)s, %(y0)s),"
    " ST_Point(%(x1)s, %(y1)s)), {extent}, {buffer}, true) AS g"
)


def _count(table: str, alias: str) -> sql.Composed:
    """At most %(limit)s rows of `table` in the tile, counted."""
    where = sql.SQL(_IN_TILE).format(a=sql.Identifier(alias), srid=sql.SQL("srid"))
    return sql.SQL(
        "SELECT count(*) FROM (SELECT 1 FROM iia.{} {} WHERE {} LIMIT %(limit)s) c"
    ).format(sql.Identifier(table), sql.Identifier(alias), where)


def _layer_query(
    layer: str, table: str, alias: str, columns: tuple[str, ...], *, srid: str = "srid",
    limit: bool = True,
) -> sql.Composed:  # fmt: skip
    """One layer of the tile at full resolution as (ST_AsMVT bytes, feature count)."""
    a = sql.Identifier(alias)
    geom = sql.SQL(_TILE_GEOM).format(
        a=a, extent=sql.Literal(DETAIL_EXTENT), buffer=sql.Literal(64)
    )
    cols = sql.SQL("").join(sql.SQL("{}.{}, ").format(a, sql.Identifier(c)) for c in columns)
    inner = sql.SQL("SELECT {cols}{geom} FROM iia.{table} {a} WHERE {where}{limit}").format(
        cols=cols,
        geom=geom,
        table=sql.Identifier(table),
        a=a,
        where=sql.SQL(_IN_TILE).format(a=a, srid=sql.SQL(srid)),
        limit=sql.SQL(" LIMIT %(limit)s" if limit else ""),
    )
    return sql.SQL(
        "SELECT ST_AsMVT(q, {layer}, 4096, 'g', 'id'), count(*) FROM ({inner}) q"
        " WHERE q.g IS NOT NULL"
    ).format(layer=sql.Literal(layer), inner=inner)


# A generalised tile: every edge (at most %(limit)s read) snapped to the coarse lattice of
# the tile (step %(cell)s, aligned with its corner), edges that collapse to a point dropped,
# coinciding ones kept once. ST_AsMVTGeom alone would drop every edge shorter than a step.
_EDGES_COARSE = sql.SQL(
    "SELECT ST_AsMVT(q, 'reachspec', {extent}, 'g'), count(*) FROM ("
    " SELECT ST_AsMVTGeom(s.snapped, ST_MakeBox2D(ST_Point(%(x0)s, %(y0)s),"
    "   ST_Point(%(x1)s, %(y1)s)), {extent}, 2, true) AS g FROM ("
    "  SELECT DISTINCT ST_SnapToGrid(ST_Force2D(r.geom), %(x0)s, %(y0)s, %(cell)s, %(cell)s)"
    "   AS snapped FROM (SELECT r.geom FROM iia.reachspec r WHERE {where}"
    "   LIMIT %(limit)s) r) s"
    " WHERE ST_NPoints(s.snapped) >= 2) q WHERE q.g IS NOT NULL"
).format(
    extent=sql.Literal(COARSE_EXTENT),
    where=sql.SQL(_IN_TILE).format(a=sql.Identifier("r"), srid=sql.SQL("srid")),
)


_COUNT_EDGES = _count("reachspec", "r")
_COUNT_NAVPOINTS = _count("navpoint", "n")
_EDGES_DETAIL = _layer_query("reachspec", "reachspec", "r", ("id", "two_way", "cost_factor"))
_NAVPOINTS = _layer_query("navpoint", "navpoint", "n", ("id", "ext_id", "kind"), limit=False)
# obstacles may carry their own SRID
_OBSTACLES = _layer_query("obstacle", "obstacle", "o", ("id", "kind"), srid="osrid")


def _layer(
    conn: psycopg.Connection, query: sql.Composed, params: dict[str, object]
) -> tuple[bytes, int]:
    row = conn.execute(query, params).fetchone()
    assert row is not None
    return bytes(row[0] or b""), int(row[1])


def render_tile(
    conn: psycopg.Connection,
    terrain_id: int,
    grid: TileGrid,
    z: int,
    x: int,
    y: int,
    caps: TileCaps = TileCaps(),
) -> Tile:
    """The tile (z, x, y) of the terrain on `grid`: layers reachspec, navpoint (when few
    enough), obstacle; an empty tile is zero bytes."""
    x0, y0, x1, y1 = grid.bounds(z, x, y)
    pad = (x1 - x0) * 64 / DETAIL_EXTENT  # the features' buffer, so lines join across tiles
    row = conn.execute(_SRIDS, (terrain_id,)).fetchone()
    if row is None:
        raise NotFound(f"no terrain with id {terrain_id}", field="terrain")
    if row[0] is None:  # no navpoints, so no reachspecs either
        return Tile(b"", 0, 0, 0, False, False)
    params: dict[str, object] = {
        "tid": terrain_id,
        "srid": int(row[0]),
        "osrid": int(row[1] or 0),
        "x0": x0,
        "y0": y0,
        "x1": x1,
        "y1": y1,
        "fx0": x0 - pad,
        "fy0": y0 - pad,
        "fx1": x1 + pad,
        "fy1": y1 + pad,
    }
    edges_row = conn.execute(_COUNT_EDGES, {**params, "limit": caps.reachspecs + 1}).fetchone()
    generalised = edges_row is not None and int(edges_row[0]) > caps.reachspecs
    if generalised:
        cell = (x1 - x0) / COARSE_EXTENT
        edges, n_edges = _layer(conn, _EDGES_COARSE, {**params, "limit": caps.scan, "cell": cell})
        scanned = conn.execute(_COUNT_EDGES, {**params, "limit": caps.scan + 1}).fetchone()
        truncated = scanned is not None and int(scanned[0]) > caps.scan
    else:
        edges, n_edges = _layer(conn, _EDGES_DETAIL, {**params, "limit": caps.reachspecs})
        truncated = False
    nav_row = conn.execute(_COUNT_NAVPOINTS, {**params, "limit": caps.navpoints + 1}).fetchone()
    navs, n_navs = b"", None
    if nav_row is not None and int(nav_row[0]) <= caps.navpoints:
        navs, n_navs = _layer(conn, _NAVPOINTS, params)
    obstacles, n_obst = b"", 0
    if row[1] is not None:
        obstacles, n_obst = _layer(conn, _OBSTACLES, {**params, "limit": caps.obstacles + 1})
    if n_obst > caps.obstacles:
        obstacles, n_obst = _layer(conn, _OBSTACLES, {**params, "limit": caps.obstacles})
        truncated = True
    # Layers of a vector tile are fields of one message: concatenated they are one tile.
    return Tile(edges + navs + obstacles, n_edges, n_navs, n_obst, generalised, truncated)
