"""Load a navigation mesh as a terrain (docs/navmesh.md): its navgraph, its walkable area,
and everything outside the area as sight-line obstacles.

The mesh is read and turned into a navgraph in Python (`loaders.navmesh_read`,
`loaders.navmesh_graph`), streamed through COPY into the graph loaders' staging tables and
merged by `loaders.graph.merge_graph`, in one transaction: a bad file stores nothing.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import psycopg
import shapely

from loaders.bulk import LoadReport, bulk_transaction, copy_rows, create_staging
from loaders.graph import NAVPOINT_STAGE, REACHSPEC_STAGE, Origin, create_graph_staging, merge_graph
from loaders.navmesh_graph import Link, build_graph, plane_z, polygon_shapes
from loaders.navmesh_read import Mesh, detect_format, read_mesh
from loaders.terrain import HUMAN_WALK_SPEED_M_S, UT2004_WALK_SPEED, TerrainMeta, create_terrain
from service.errors import InvalidInput, LoadError
from service.terrains import UT2004_UNIT_M

#: The default join tolerance, relative to the diagonal of the mesh's extent.
RELATIVE_TOLERANCE = 1e-5
LINK_COLUMNS = ("from_x", "from_y", "from_z", "to_x", "to_y", "to_z")
MAX_LINKS = 100_000
WALKABLE_STAGE = "stage_walkable"


@dataclass(frozen=True)
class NavmeshOptions:
    """How a mesh becomes a terrain; distances in the file's units (None: the default)."""

    fmt: str | None = None
    unit_m: float = UT2004_UNIT_M
    up: str | None = None  # "z" (Pogamut) or "y" (OBJ) by default
    tolerance: float | None = None
    links: Path | None = None
    jump_gap: float | None = None
    max_drop: float = 0.0
    max_climb: float = 0.0
    #: keep only the largest strongly connected component's navpoints
    largest_only: bool = False
    #: unwalkable space narrower than this does not block sight lines (0: all of it does)
    sight_gap: float = 0.0

    def __post_init__(self) -> None:
        for name in ("unit_m", "tolerance", "jump_gap", "max_drop", "max_climb", "sight_gap"):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value >= 0):
                raise InvalidInput(f"{name} must be a finite number >= 0", field=name)
        if self.unit_m <= 0:
            raise InvalidInput("unit_m must be a positive number", field="unit_m")


def read_links(path: Path, mesh: Mesh, shapes: list[shapely.Polygon], tol: float) -> list[Link]:
    """Off-mesh links from a CSV file: from_x,from_y,from_z,to_x,to_y,to_z[,two_way], in the
    mesh file's coordinates; each end must lie on a polygon (within the tolerance)."""
    file = str(path)
    if not path.is_file():
        raise LoadError(file, "no such file")
    tree = shapely.STRtree(shapes)
    links: list[Link] = []
    with open(path, encoding="utf-8-sig", newline="") as stream:
        rows = csv.reader(stream)
        header = [h.strip() for h in next(rows, [])]
        if header[:6] != list(LINK_COLUMNS) or header[6:] not in ([], ["two_way"]):
            raise LoadError(file, f"the header must be {','.join(LINK_COLUMNS)}[,two_way]", line=1)
        for number, row in enumerate(rows, start=2):
            if not row:
                continue
            if len(links) >= MAX_LINKS:
                raise LoadError(file, f"more than {MAX_LINKS} links", line=number)
            links.append(_link(file, number, row, len(header), mesh, shapes, tree, tol))
    return links


def _link(
    file: str, number: int, row: list[str], width: int, mesh: Mesh,
    shapes: list[shapely.Polygon], tree: shapely.STRtree, tol: float,
) -> Link:  # fmt: skip
    if len(row) != width:
        raise LoadError(file, f"expected {width} values, found {len(row)}", line=number)
    try:
        values = [float(v) for v in row[:6]]
    except ValueError as exc:
        raise LoadError(file, "a coordinate is not a number", line=number) from exc
    if not all(math.isfinite(v) for v in values):
        raise LoadError(file, "a coordinate is not a finite number", line=number)
    two_way = width == 7 and row[6].strip().lower() in ("1", "true", "yes")
    if width == 7 and row[6].strip().lower() not in ("0", "1", "true", "false", "yes", "no", ""):
        raise LoadError(file, "two_way must be true or false", line=number, field="two_way")
    ends = []
    for label, (x, y, z) in (("from", values[:3]), ("to", values[3:])):
        if mesh.up == "y":
            x, y, z = x, -z, y
        hits = tree.query(shapely.Point(x, y), predicate="dwithin", distance=tol)
        if not len(hits):
            raise LoadError(file, f"the {label} point ({x:g}, {y:g}) lies on no polygon",
                            line=number)  # fmt: skip
        k = min((int(h) for h in hits), key=lambda h: abs(plane_z(mesh, h, x, y) - z))
        ends.append((k, (x, y, z)))
    return Link(ends[0][0], ends[1][0], ends[0][1], ends[1][1], two_way, "file")


_INSERT_WALKABLE = """
INSERT INTO iia.walkable_area (terrain_id, polygon, geom)
SELECT %(tid)s, polygon, ST_SetSRID(ST_GeomFromWKB(wkb), %(srid)s) FROM stage_walkable ORDER BY pos
"""
# Everything outside the walkable area, within the mesh's extent, opened by the sight gap
# (eroded by half of it, dilated back: what is narrower than the gap vanishes; clipped to
# the outside again, since the buffers' polygonal arcs may reach past a convex corner of the
# area), eroded by the tolerance (so that a sight line along the area's edge, or to a portal
# at a vertex contact, passes), cut into small pieces for the obstacle GiST.
_INSERT_OUTSIDE = """
INSERT INTO iia.obstacle (terrain_id, ext_id, kind, geom)
SELECT %(tid)s, 'outside_walkable/' || row_number() OVER (), 'outside_walkable', ST_Multi(g)
FROM (
    SELECT ST_CollectionExtract(ST_MakeValid(ST_Subdivide(ST_Buffer(
               CASE WHEN %(half_gap)s > 0
                    THEN ST_CollectionExtract(ST_Intersection(ST_Buffer(
                             ST_Buffer(o, -%(half_gap)s, 'quad_segs=2'), %(half_gap)s,
                             'quad_segs=2'), o), 3)
                    ELSE o END, -%(erode)s), 64)), 3) AS g
    FROM (SELECT ST_Difference(ST_Expand(ST_Envelope(u), %(margin)s), u) AS o
          FROM (SELECT ST_UnaryUnion(ST_Collect(ST_MakeValid(ST_Force2D(geom)))) AS u
                FROM iia.walkable_area WHERE terrain_id = %(tid)s) s) d
) q
WHERE NOT ST_IsEmpty(g)
"""


def load_navmesh(
    conn: psycopg.Connection,
    terrain: str,
    path: Path,
    options: NavmeshOptions | None = None,
    *,
    replace: bool = False,
) -> LoadReport:
    """Load a navmesh file as terrain `terrain` (one transaction; nothing stored on error)."""
    opts = options or NavmeshOptions()
    path = Path(path)
    if not path.is_file():
        raise LoadError(str(path), "no such file")
    fmt = detect_format(path, opts.fmt)
    mesh = read_mesh(path, fmt, opts.up or ("z" if fmt == "pogamut" else "y"))
    extent = float(np.linalg.norm(np.ptp(mesh.vertices, axis=0)))
    tol = opts.tolerance if opts.tolerance is not None else RELATIVE_TOLERANCE * extent
    if opts.sight_gap > extent:
        raise InvalidInput(
            f"sight_gap {opts.sight_gap:g} is wider than the mesh's extent ({extent:g} file"
            " units, its bounding box's diagonal)",
            field="sight_gap",
        )
    shapes = polygon_shapes(mesh)
    links = read_links(opts.links, mesh, shapes, tol) if opts.links else []
    graph = build_graph(
        mesh, shapes, tol, links, opts.jump_gap, opts.max_drop, opts.max_climb, opts.largest_only
    )
    report = LoadReport(terrain)
    report.dropped.update(mesh.dropped)
    report.counts.update(
        polygons=len(mesh.polygons), portals=len(graph.portals), vertex_contacts=graph.contacts,
        links_from_file=len(links), links_generated=len(graph.links) - len(links),
        components_before_links=graph.components_before,
        components_after_links=graph.components_after,
    )  # fmt: skip
    if graph.kept is not None:
        report.dropped["polygons_outside_largest_strong_component"] = int((~graph.kept).sum())
    ut = math.isclose(opts.unit_m, UT2004_UNIT_M)
    meta = TerrainMeta(
        unit_m=opts.unit_m,
        walk_speed=UT2004_WALK_SPEED if ut else HUMAN_WALK_SPEED_M_S / opts.unit_m,
        description=f"navigation mesh {path.name} ({fmt}, {len(mesh.polygons)} polygons"
        + (f"; sight gap {opts.sight_gap:g})" if opts.sight_gap else ")"),
        source=f"navmesh:{path.name}",
    )
    with bulk_transaction(conn):
        tid, report.messages = create_terrain(conn, terrain, meta, replace=replace)
        create_graph_staging(conn)
        copy_rows(conn, NAVPOINT_STAGE, ["ext_id", "kind", "x", "y", "z"],
                  graph.navpoints(mesh.ids))  # fmt: skip
        copy_rows(conn, REACHSPEC_STAGE, ["from_id", "to_id", "flags", "one_way"],
                  graph.reachspecs(mesh.ids))  # fmt: skip
        merge_graph(conn, tid, meta.srid, Origin(str(path), str(path)), report)
        create_staging(conn, WALKABLE_STAGE, [("polygon", "integer"), ("wkb", "bytea")])
        copy_rows(conn, WALKABLE_STAGE, ["polygon", "wkb"],
                  ((mesh.ids[k], shapely.to_wkb(shapely.Polygon(mesh.vertices[p])))
                   for k, p in enumerate(mesh.polygons)))  # fmt: skip
        params = {"tid": tid, "srid": meta.srid}
        report.counts["walkable_polygons"] = conn.execute(_INSERT_WALKABLE, params).rowcount
        erode = max(tol, 1e-9 * extent)
        # the frame beyond the extent stays wider than the gap: the world outside the map
        margin = max(0.01 * extent, opts.sight_gap) + 2 * erode
        outside = {"tid": tid, "margin": margin, "erode": erode, "half_gap": opts.sight_gap / 2}
        report.counts["obstacles"] = conn.execute(_INSERT_OUTSIDE, outside).rowcount
    if opts.sight_gap:
        report.messages.append(
            f"sight gap {opts.sight_gap:g}: unwalkable space narrower than that does not block"
            " sight lines"
        )
    if graph.links or graph.components_before > 1:
        report.messages.append(
            f"{graph.components_before} components before links; {len(links)} links from "
            f"the file and {len(graph.links) - len(links)} generated; "
            f"{graph.components_after} after"
        )
    if graph.kept is not None:
        report.messages.append(
            f"kept the largest strongly connected component: {int(graph.kept.sum())} of "
            f"{len(mesh.polygons)} polygons have navpoints (all stay walkable for sight lines)"
        )
    return report
