"""Generated grid terrains for tests and benchmarks, inserted directly with SQL, and the
independent (networkx) view of a stored graph."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import networkx as nx
import psycopg

from service.terrains import UT2004_UNIT_M

_NAVPOINTS = """
INSERT INTO iia.navpoint (terrain_id, ext_id, geom)
SELECT %(tid)s, 'g' || i || '_' || j,
       ST_SetSRID(ST_MakePoint(%(x0)s + i * %(s)s, %(y0)s + j * %(s)s, 0), %(srid)s)
FROM generate_series(0, %(n)s - 1) AS i, generate_series(0, %(m)s - 1) AS j
WHERE NOT EXISTS (
    SELECT 1 FROM iia.obstacle o
    WHERE o.terrain_id = %(tid)s
      AND ST_Intersects(o.geom, ST_SetSRID(ST_MakePoint(%(x0)s + i * %(s)s, %(y0)s + j * %(s)s),
                                           %(srid)s)))
ORDER BY i, j
"""

_GRID_NODES = """
CREATE TEMP TABLE grid_node ON COMMIT DROP AS
SELECT id, geom, substring(ext_id FROM '^g([0-9]+)_')::int AS i,
       split_part(ext_id, '_', 2)::int AS j
FROM iia.navpoint WHERE terrain_id = %(tid)s
"""

# Each navpoint joins its right, upper (and, 8-neighbour, both diagonal) neighbours through
# the (i, j) index: linear in the grid size.
_REACHSPECS = """
INSERT INTO iia.reachspec (terrain_id, source, target, length, cost_factor, geom)
SELECT %(tid)s, a.id, b.id, ST_3DDistance(a.geom, b.geom), %(cf)s, ST_MakeLine(a.geom, b.geom)
FROM grid_node a
CROSS JOIN (VALUES (1, 0), (0, 1), (1, 1), (1, -1)) AS d (di, dj)
JOIN grid_node b ON b.i = a.i + d.di AND b.j = a.j + d.dj
WHERE (%(diag)s OR d.di * d.dj = 0)
  AND NOT EXISTS (
    SELECT 1 FROM iia.obstacle o
    WHERE o.terrain_id = %(tid)s AND ST_Intersects(o.geom, ST_MakeLine(a.geom, b.geom)))
ORDER BY a.id, b.id
"""


@dataclass(frozen=True)
class Grid:
    """A stored n × m grid terrain; navpoint (i, j) is `g{i}_{j}` at (x0 + i·s, y0 + j·s, 0)."""

    id: int
    name: str
    n: int
    m: int
    spacing: float
    origin: tuple[float, float] = (0.0, 0.0)

    @staticmethod
    def ext(i: int, j: int) -> str:
        return f"g{i}_{j}"

    @property
    def diameter(self) -> float:
        return float(((self.n - 1) ** 2 + (self.m - 1) ** 2) ** 0.5 * self.spacing)


def insert_grid(
    conn: psycopg.Connection,
    name: str,
    n: int,
    m: int,
    *,
    spacing: float = 200.0,
    neighbours: int = 4,
    obstacles: Sequence[str] = (),
    unit_m: float = UT2004_UNIT_M,
    srid: int = 0,
    origin: tuple[float, float] = (0.0, 0.0),
    cost_factor: float = 1.0,
) -> Grid:
    """Insert a grid terrain with 4- or 8-neighbour two-way reachspecs; obstacle polygons (WKT,
    terrain coordinates) are stored, and the navpoints inside them and the reachspecs through
    them are left out. Runs in the caller's transaction (commit to make it visible)."""
    assert neighbours in (4, 8)
    row = conn.execute(
        "INSERT INTO iia.terrain (name, srid, unit_m, walk_speed, source)"
        " VALUES (%s, %s, %s, %s, 'generated grid') RETURNING id",
        (name, srid, unit_m, 1.4 / unit_m),
    ).fetchone()
    assert row is not None
    tid = int(row[0])
    for wkt in obstacles:
        conn.execute(
            "INSERT INTO iia.obstacle (terrain_id, geom) VALUES (%s, ST_Multi(ST_GeomFromText(%s, %s)))",
            (tid, wkt, srid),
        )
    params = {
        "tid": tid,
        "n": n,
        "m": m,
        "s": spacing,
        "x0": origin[0],
        "y0": origin[1],
        "srid": srid,
        "cf": cost_factor,
        "diag": neighbours == 8,
    }
    conn.execute(_NAVPOINTS, params)
    conn.execute(_GRID_NODES, params)
    conn.execute("CREATE UNIQUE INDEX ON grid_node (i, j)")
    conn.execute("ANALYZE grid_node")
    conn.execute(_REACHSPECS, params)
    conn.execute("DROP TABLE grid_node")
    conn.execute("ANALYZE iia.navpoint")
    conn.execute("ANALYZE iia.reachspec")
    return Grid(tid, name, n, m, spacing, origin)


def graph(conn: psycopg.Connection, terrain_id: int) -> nx.DiGraph:
    """The terrain's reachspecs as a networkx DiGraph (weight: length × cost factor), read from
    the reachspec table itself, not from the planner's view."""
    g = nx.DiGraph()
    rows = conn.execute(
        "SELECT source, target, length * cost_factor, two_way FROM iia.reachspec"
        " WHERE terrain_id = %s",
        (terrain_id,),
    ).fetchall()
    for s, t, w, two_way in rows:
        for a, b in ((s, t), (t, s)) if two_way else ((s, t),):
            if not g.has_edge(a, b) or g[a][b]["weight"] > w:
                g.add_edge(a, b, weight=w)
    return g


def navpoint_ids(conn: psycopg.Connection, terrain_id: int) -> dict[str, int]:
    """ext_id → id of a terrain's navpoints."""
    rows = conn.execute(
        "SELECT ext_id, id FROM iia.navpoint WHERE terrain_id = %s", (terrain_id,)
    ).fetchall()
    return {str(e): int(i) for e, i in rows}


def ensure_grid(database_url: str, name: str, n: int, m: int, **kw: object) -> Grid:
    """The committed grid terrain `name`, inserted on first use (session fixtures share it)."""
    with psycopg.connect(database_url) as conn:
        conn.execute("SELECT pg_advisory_xact_lock(hashtext(%s))", (name,))
        row = conn.execute("SELECT id FROM iia.terrain WHERE name = %s", (name,)).fetchone()
        if row is None:
            grid = insert_grid(conn, name, n, m, **kw)  # type: ignore[arg-type]
            conn.commit()
            return grid
        spacing = float(kw.get("spacing", 200.0))  # type: ignore[arg-type]
        origin = kw.get("origin", (0.0, 0.0))
        return Grid(int(row[0]), name, n, m, spacing, origin)  # type: ignore[arg-type]


def ensure_altona(database_url: str, path: str, name: str = "altona-planner") -> int:
    """The committed Altona OSM terrain (loaded once with `loaders.osm.load_osm`); its id.
    Named apart from the loader tests' own "altona", so neither loads over the other."""
    from pathlib import Path

    from loaders.osm import load_osm

    with psycopg.connect(database_url) as conn:
        conn.execute("SELECT pg_advisory_xact_lock(hashtext(%s))", (name,))
        found = conn.execute("SELECT id FROM iia.terrain WHERE name = %s", (name,)).fetchone()
        if found is None:
            load_osm(conn, name, Path(path))
            conn.commit()
            found = conn.execute("SELECT id FROM iia.terrain WHERE name = %s", (name,)).fetchone()
        assert found is not None
        return int(found[0])


def navpoint_positions(
    conn: psycopg.Connection, terrain_id: int
) -> dict[str, tuple[float, float, float]]:
    """ext_id → (x, y, z) of a terrain's navpoints."""
    rows = conn.execute(
        "SELECT ext_id, ST_X(geom), ST_Y(geom), ST_Z(geom) FROM iia.navpoint WHERE terrain_id = %s",
        (terrain_id,),
    ).fetchall()
    return {str(r[0]): (float(r[1]), float(r[2]), float(r[3])) for r in rows}


#: Where the georeferenced test grids lie: UTM zone 32N, in Hamburg.
UTM_SRID, UTM_ORIGIN = 32632, (560000.0, 5930000.0)


def ensure_utm_grid(database_url: str, name: str, n: int, m: int, spacing: float = 20.0) -> Grid:
    """A committed metre grid in UTM 32N: a real-world terrain (walked by the human walker,
    planned with patience by default)."""
    return ensure_grid(
        database_url, name, n, m, spacing=spacing, unit_m=1.0, srid=UTM_SRID, origin=UTM_ORIGIN
    )
