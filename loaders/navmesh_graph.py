"""A navigation mesh → a navgraph: centroids, portals, reachspecs and jump links (docs/navmesh.md).

- One navpoint per polygon, at its area centroid (on the polygon's plane; a point on its
  surface when a non-convex polygon's centroid falls outside).
- Two polygons are neighbours when an edge of one runs along an edge of the other for more
  than `tol` (a shared edge, or a T-junction: the edges overlap only in part), or, failing
  that, when they touch within `tol` in 3-D (a vertex-only contact). Each neighbouring pair
  gets one portal navpoint, at the midpoint of their longest common stretch (the contact
  point for a vertex-only contact), and two two-way reachspecs: centroid → portal → centroid.
- Jump/drop links join components: the closest pair of points on the boundary edges of two
  components whose horizontal gap is at most `jump_gap` and whose drop is at most
  `max_drop`; one link per pair of components; two-way when the rise is at most
  `max_climb`, else one-way downwards.
- With `largest_only`, only the polygons of the largest strongly connected component are
  kept as navpoints (portals two-way, links one-way unless two-way): on a game map whose
  pieces are joined by drops, the others are places a walker can fall into but not leave.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np
import shapely
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from loaders.navmesh_read import Mesh

XYZ = tuple[float, float, float]


@dataclass
class Link:
    """An off-mesh link between two polygons: from a point on one to a point on the other."""

    a: int  # polygon (position in Mesh.polygons)
    b: int
    a_xyz: XYZ
    b_xyz: XYZ
    two_way: bool
    source: str  # "file" | "generated"


@dataclass
class NavGraph:
    """What is staged: the polygons' centroids, portals between neighbours, links."""

    centroids: np.ndarray  # polygons × 3
    portals: dict[tuple[int, int], XYZ]  # (a, b) with a < b → the portal's position
    contacts: int  # of the portals, how many are vertex-only contacts
    links: list[Link] = field(default_factory=list)
    components_before: int = 0
    components_after: int = 0
    #: the polygons that get navpoints (None: all); see `keep_largest_strong`
    kept: np.ndarray | None = None

    def _keeps(self, *polygons: int) -> bool:
        return self.kept is None or all(self.kept[k] for k in polygons)

    def navpoints(self, ids: list[int]) -> Iterator[tuple[str, str, float, float, float]]:
        for k, (x, y, z) in enumerate(self.centroids):
            if self._keeps(k):
                yield f"poly/{ids[k]}", "polygon", float(x), float(y), float(z)
        for (a, b), (x, y, z) in self.portals.items():
            if self._keeps(a, b):
                yield f"portal/{ids[a]}/{ids[b]}", "portal", x, y, z
        for n, link in enumerate(self.links):
            if self._keeps(link.a, link.b):
                yield f"link/{n}/from", "link", *link.a_xyz
                yield f"link/{n}/to", "link", *link.b_xyz

    def reachspecs(self, ids: list[int]) -> Iterator[tuple[str, str, str, bool]]:
        """(from, to, flags, one_way): two-way unless one_way."""
        for a, b in self.portals:
            if not self._keeps(a, b):
                continue
            portal = f"portal/{ids[a]}/{ids[b]}"
            yield f"poly/{ids[a]}", portal, "", False
            yield portal, f"poly/{ids[b]}", "", False
        for n, link in enumerate(self.links):
            if not self._keeps(link.a, link.b):
                continue
            yield f"poly/{ids[link.a]}", f"link/{n}/from", "", False
            yield f"link/{n}/from", f"link/{n}/to", "jump", not link.two_way
            yield f"link/{n}/to", f"poly/{ids[link.b]}", "", False


def polygon_shapes(mesh: Mesh) -> list[shapely.Polygon]:
    """The polygons seen from above (2-D), made valid."""
    return [shapely.make_valid(shapely.Polygon(mesh.vertices[p, :2])) for p in mesh.polygons]


def plane_z(mesh: Mesh, k: int, x: float, y: float) -> float:
    """The height of polygon k's best-fit plane at (x, y)."""
    v = mesh.vertices[mesh.polygons[k]]
    coef, *_ = np.linalg.lstsq(np.column_stack([v[:, :2], np.ones(len(v))]), v[:, 2], rcond=None)
    return float(coef[0] * x + coef[1] * y + coef[2])


def centroids(mesh: Mesh, shapes: list[shapely.Polygon]) -> np.ndarray:
    out = np.empty((len(shapes), 3))
    for k, shape in enumerate(shapes):
        c = shape.centroid
        if not shape.contains(c):
            c = shape.point_on_surface()
        out[k] = (c.x, c.y, plane_z(mesh, k, c.x, c.y))
    return out


def _edges(mesh: Mesh) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every polygon edge: start points, end points (n × 3) and owning polygon."""
    starts, ends, owner = [], [], []
    for k, poly in enumerate(mesh.polygons):
        idx = np.array(poly)
        starts.append(mesh.vertices[idx])
        ends.append(mesh.vertices[np.roll(idx, -1)])
        owner.append(np.full(len(idx), k))
    return np.vstack(starts), np.vstack(ends), np.concatenate(owner)


def _point_segment(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distance from points p to segments a–b (rows), and the closest points."""
    d = b - a
    t = np.clip(np.einsum("ij,ij->i", p - a, d) / np.maximum(np.einsum("ij,ij->i", d, d), 1e-300),
                0.0, 1.0)  # fmt: skip
    q = a + t[:, None] * d
    return np.linalg.norm(p - q, axis=1), q


def neighbours(mesh: Mesh, tol: float) -> tuple[dict[tuple[int, int], XYZ], int, np.ndarray]:
    """Portals between neighbouring polygons, how many are contacts, and which edges are
    boundary edges (no overlap with another polygon's edge)."""
    p0, p1, owner = _edges(mesh)
    lines = shapely.linestrings(np.stack([p0[:, :2], p1[:, :2]], axis=1))
    tree = shapely.STRtree(lines)
    i, j = tree.query(lines, predicate="dwithin", distance=tol)
    keep = (i < j) & (owner[i] != owner[j])
    i, j = i[keep], j[keep]
    # The longer edge of each pair is the reference line (its direction is the surer).
    len_i = np.linalg.norm(p1[i] - p0[i], axis=1)
    len_j = np.linalg.norm(p1[j] - p0[j], axis=1)
    ref, oth = np.where(len_i >= len_j, i, j), np.where(len_i >= len_j, j, i)
    a, b, c, d = p0[ref], p1[ref], p0[oth], p1[oth]
    length = np.maximum(np.linalg.norm(b - a, axis=1), 1e-300)
    u = (b - a) / length[:, None]
    tc, td = np.einsum("ij,ij->i", c - a, u), np.einsum("ij,ij->i", d - a, u)
    off_c = np.linalg.norm(c - a - tc[:, None] * u, axis=1)
    off_d = np.linalg.norm(d - a - td[:, None] * u, axis=1)
    lo, hi = np.maximum(0.0, np.minimum(tc, td)), np.minimum(length, np.maximum(tc, td))
    overlap = np.where((off_c <= tol) & (off_d <= tol), hi - lo, 0.0)
    mid = a + ((lo + hi) / 2)[:, None] * u
    # Vertex contacts: an endpoint of one edge within tol of the other edge, in 3-D.
    dists, points = [], []
    for pt, s0, s1 in ((c, a, b), (d, a, b), (a, c, d), (b, c, d)):
        dist, q = _point_segment(pt, s0, s1)
        dists.append(dist)
        points.append((pt + q) / 2)
    dist_all = np.stack(dists)
    nearest = np.argmin(dist_all, axis=0)
    contact_d = dist_all[nearest, np.arange(len(nearest))]
    contact_p = np.stack(points)[nearest, np.arange(len(nearest))]
    best: dict[tuple[int, int], tuple[float, XYZ]] = {}
    shared = np.zeros(len(owner), dtype=bool)
    for n in np.flatnonzero((overlap > tol) | (contact_d <= tol)):
        pa, pb = int(owner[ref[n]]), int(owner[oth[n]])
        key = (min(pa, pb), max(pa, pb))
        score, where = (float(overlap[n]), mid[n]) if overlap[n] > tol else (0.0, contact_p[n])
        if overlap[n] > tol:
            shared[ref[n]] = shared[oth[n]] = True
        if key not in best or score > best[key][0]:
            best[key] = (score, (float(where[0]), float(where[1]), float(where[2])))
    contacts = sum(1 for score, _ in best.values() if score == 0.0)
    return {k: v[1] for k, v in sorted(best.items())}, contacts, ~shared


def component_labels(n: int, pairs: list[tuple[int, int]]) -> tuple[int, np.ndarray]:
    """Connected components of n polygons joined by `pairs` (undirected)."""
    rows = np.array([p[0] for p in pairs], dtype=np.int64)
    cols = np.array([p[1] for p in pairs], dtype=np.int64)
    graph = coo_matrix((np.ones(len(pairs)), (rows, cols)), shape=(n, n))
    count, labels = connected_components(graph, directed=False)
    return int(count), labels


def keep_largest_strong(graph: NavGraph, n: int) -> int:
    """Keep only the polygons of the largest strongly connected component (ties: the one
    holding the lowest polygon); the number of polygons left without navpoints."""
    rows = [a for a, b in graph.portals] + [b for a, b in graph.portals]
    cols = [b for a, b in graph.portals] + [a for a, b in graph.portals]
    for link in graph.links:
        rows.append(link.a)
        cols.append(link.b)
        if link.two_way:
            rows.append(link.b)
            cols.append(link.a)
    edges = coo_matrix(
        (np.ones(len(rows)), (np.array(rows, dtype=np.int64), np.array(cols, dtype=np.int64))),
        shape=(n, n),
    )
    _, labels = connected_components(edges, directed=True, connection="strong")
    sizes = np.bincount(labels)
    first = int(np.flatnonzero(sizes[labels] == sizes.max())[0])  # the lowest such polygon
    graph.kept = labels == labels[first]
    return int(n - graph.kept.sum())


def generated_links(
    mesh: Mesh, boundary: np.ndarray, labels: np.ndarray, jump_gap: float, max_drop: float,
    max_climb: float,
) -> list[Link]:  # fmt: skip
    """The shortest admissible link between each pair of components (see the module doc)."""
    p0, p1, owner = _edges(mesh)
    idx = np.flatnonzero(boundary)
    p0, p1, owner = p0[idx], p1[idx], owner[idx]
    lines = shapely.linestrings(np.stack([p0[:, :2], p1[:, :2]], axis=1))
    i, j = shapely.STRtree(lines).query(lines, predicate="dwithin", distance=jump_gap)
    keep = (i < j) & (labels[owner[i]] != labels[owner[j]])
    i, j = i[keep], j[keep]
    if not len(i):
        return []
    short = shapely.get_coordinates(shapely.shortest_line(lines[i], lines[j])).reshape(-1, 2, 2)
    za = _z_along(short[:, 0], p0[i], p1[i])
    zb = _z_along(short[:, 1], p0[j], p1[j])
    gap = np.linalg.norm(short[:, 0] - short[:, 1], axis=1)
    drop = np.abs(za - zb)
    ok = (gap <= jump_gap) & (drop <= max_drop)
    best: dict[tuple[int, int], tuple[float, Link]] = {}
    for n in np.flatnonzero(ok):
        a, b = int(owner[i[n]]), int(owner[j[n]])
        pa = (float(short[n, 0, 0]), float(short[n, 0, 1]), float(za[n]))
        pb = (float(short[n, 1, 0]), float(short[n, 1, 1]), float(zb[n]))
        if pa[2] < pb[2]:  # from the upper point: a drop is always possible
            a, b, pa, pb = b, a, pb, pa
        key = tuple(sorted((int(labels[a]), int(labels[b]))))
        length = float(np.hypot(gap[n], drop[n]))
        if key not in best or length < best[key][0]:
            link = Link(a, b, pa, pb, bool(drop[n] <= max_climb), "generated")
            best[(key[0], key[1])] = (length, link)
    return [v[1] for _, v in sorted(best.items())]


def _z_along(xy: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Heights of points `xy` lying on the 2-D projections of segments a–b."""
    d = b[:, :2] - a[:, :2]
    t = np.einsum("ij,ij->i", xy - a[:, :2], d) / np.maximum(np.einsum("ij,ij->i", d, d), 1e-300)
    t = np.clip(t, 0.0, 1.0)
    return np.asarray(a[:, 2] + t * (b[:, 2] - a[:, 2]))


def build_graph(
    mesh: Mesh,
    shapes: list[shapely.Polygon],
    tol: float,
    file_links: list[Link],
    jump_gap: float | None,
    max_drop: float,
    max_climb: float,
    largest_only: bool = False,
) -> NavGraph:
    """The navgraph of a mesh (see the module doc); `jump_gap` None: no generated links."""
    portals, contacts, boundary = neighbours(mesh, tol)
    graph = NavGraph(centroids(mesh, shapes), portals, contacts, list(file_links))
    n = len(mesh.polygons)
    pairs = list(portals)
    graph.components_before, labels = component_labels(n, pairs)
    pairs += [(link.a, link.b) for link in file_links]
    if jump_gap is not None and jump_gap > 0:
        _, labels = component_labels(n, pairs)
        graph.links += generated_links(mesh, boundary, labels, jump_gap, max_drop, max_climb)
        pairs += [(link.a, link.b) for link in graph.links]
    graph.components_after, _ = component_labels(n, pairs)
    if largest_only:
        keep_largest_strong(graph, n)
    return graph
