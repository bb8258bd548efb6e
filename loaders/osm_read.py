"""Read OpenStreetMap data (Overpass JSON, `.osm.pbf`) into plain Python: nodes, ways, buildings.

Only what the OSM loader needs is kept: every node's position (lon, lat) and the tags of
tagged nodes, every way with a `highway` tag, and every building as a shapely geometry in
lon/lat (closed ways, and multipolygon relations assembled from their member ways).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import shapely
from shapely.geometry.base import BaseGeometry

from loaders.jsonstream import stream_object
from service.errors import LoadError

NODE_TAG_KEYS = ("highway", "entrance", "barrier", "crossing", "door")


@dataclass
class Way:
    id: int
    nodes: list[int]
    tags: dict[str, str]


@dataclass
class OsmData:
    """Nodes (id → (lon, lat)), tags of interesting nodes, highway ways, buildings."""

    nodes: dict[int, tuple[float, float]] = field(default_factory=dict)
    node_tags: dict[int, dict[str, str]] = field(default_factory=dict)
    ways: list[Way] = field(default_factory=list)
    buildings: list[tuple[str, BaseGeometry]] = field(default_factory=list)
    building_objects: int = 0  # ways and relations tagged building, assembled or not
    notes: list[str] = field(default_factory=list)


def _coord(value: Any) -> float | None:
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    try:
        v = float(value)
    except OverflowError:  # an integer beyond a double
        return None
    return v if math.isfinite(v) else None


def _node_tags(tags: dict[str, str]) -> dict[str, str] | None:
    kept = {k: v for k, v in tags.items() if k in NODE_TAG_KEYS}
    return kept or None


def read_overpass(path: Path) -> OsmData:
    """Parse Overpass API JSON (`out body` or `out geom`), element by element (bounded
    memory: `loaders.jsonstream`); a bad element is a LoadError with its line."""
    file = str(path)
    data = OsmData()
    way_nodes: dict[int, list[int]] = {}
    relations: list[dict[str, Any]] = []
    building_ways: list[tuple[int, list[int]]] = []
    has_elements = False
    for item in stream_object(path, {"elements"}):
        if item.key != "elements":
            continue
        if item.index is None:
            if not isinstance(item.value, list):
                raise LoadError(file, '"elements" must be a list', line=item.line)
            has_elements = True
            continue
        has_elements = True
        el, line = item.value, item.line
        where = item.where
        if not isinstance(el, dict):
            raise LoadError(file, "an element must be an object", line=line, record=where)
        kind, oid = el.get("type"), el.get("id")
        if kind in ("count", "area", "timeline"):
            continue
        if kind not in ("node", "way", "relation") or not isinstance(oid, int):
            raise LoadError(
                file,
                "an element needs a type (node/way/relation) and an integer id",
                line=line,
                record=where,
            )
        where = f"{kind}/{oid}"
        tags = el.get("tags") or {}
        if not isinstance(tags, dict):
            raise LoadError(file, "tags must be an object", line=line, record=where)
        if kind == "node":
            lon, lat = _coord(el.get("lon")), _coord(el.get("lat"))
            if lon is None or lat is None or abs(lat) > 90 or abs(lon) > 180:
                raise LoadError(file, "lat and lon must be numbers in range", line=line,
                                record=where)  # fmt: skip
            data.nodes[oid] = (lon, lat)
            if kept := _node_tags(tags):
                data.node_tags[oid] = kept
        elif kind == "way":
            nodes = el.get("nodes")
            if not isinstance(nodes, list) or not all(isinstance(n, int) for n in nodes):
                raise LoadError(file, "a way needs a list of integer node ids", line=line,
                                record=where)  # fmt: skip
            _geometry_nodes(data, nodes, el.get("geometry"))
            way_nodes[oid] = nodes
            if tags.get("highway"):
                data.ways.append(Way(oid, nodes, {str(k): str(v) for k, v in tags.items()}))
            if tags.get("building"):
                building_ways.append((oid, nodes))
        elif tags.get("building"):
            if not isinstance(el.get("members", []), list):
                raise LoadError(file, "members must be a list", line=line, record=where)
            relations.append(el)
    if not has_elements:
        raise LoadError(file, 'not Overpass JSON: no "elements" list')
    for oid, nodes in building_ways:
        data.building_objects += 1
        ring = _ring(data, nodes)
        if ring is not None:
            data.buildings.append((f"way/{oid}", shapely.Polygon(ring)))
    for rel in relations:
        data.building_objects += 1
        geom = _multipolygon(data, rel, way_nodes)
        if geom is not None:
            data.buildings.append((f"relation/{rel['id']}", geom))
    return data


def _geometry_nodes(data: OsmData, nodes: list[int], geometry: Any) -> None:
    """`out geom` puts the node positions on the way; record them like nodes."""
    if not isinstance(geometry, list) or len(geometry) != len(nodes):
        return
    for ref, pt in zip(nodes, geometry, strict=True):
        if isinstance(pt, dict):
            lon, lat = _coord(pt.get("lon")), _coord(pt.get("lat"))
            if lon is not None and lat is not None:
                data.nodes.setdefault(ref, (lon, lat))


def _ring(data: OsmData, nodes: list[int]) -> list[tuple[float, float]] | None:
    """The closed ring of a way, or None when it is open or has nodes outside the file."""
    if len(nodes) < 4 or nodes[0] != nodes[-1] or any(n not in data.nodes for n in nodes):
        return None
    return [data.nodes[n] for n in nodes]


def _multipolygon(
    data: OsmData, rel: dict[str, Any], way_nodes: dict[int, list[int]]
) -> BaseGeometry | None:
    """Outer minus inner rings, polygonized from the member ways; None when incomplete."""
    lines: dict[str, list[shapely.LineString]] = {"outer": [], "inner": []}
    for m in rel.get("members") or []:
        if not isinstance(m, dict) or m.get("type") != "way":
            continue
        role = "inner" if m.get("role") == "inner" else "outer"
        coords: list[tuple[float, float]] = []
        ref = m.get("ref")
        if isinstance(m.get("geometry"), list):
            points = [p for p in m["geometry"] if isinstance(p, dict)]
            pairs = [(_coord(p.get("lon")), _coord(p.get("lat"))) for p in points]
            if any(x is None or y is None for x, y in pairs):
                return None  # a member point without usable coordinates
            coords = [(float(x), float(y)) for x, y in pairs]  # type: ignore[arg-type]
        elif (
            isinstance(ref, int)
            and (nodes := way_nodes.get(ref))
            and all(n in data.nodes for n in nodes)
        ):
            coords = [data.nodes[n] for n in nodes]
        if len(coords) < 2:
            return None
        lines[role].append(shapely.LineString(coords))
    if not lines["outer"]:
        return None
    outer = shapely.union_all(list(shapely.polygonize(lines["outer"]).geoms))
    if outer.is_empty:
        return None
    if lines["inner"]:
        inner = shapely.union_all(list(shapely.polygonize(lines["inner"]).geoms))
        outer = outer.difference(inner)
    return outer


def read_pbf(path: Path) -> OsmData:
    """Read an `.osm.pbf` with pyosmium; buildings are assembled by osmium's area handler."""
    import osmium

    file = str(path)
    if path.stat().st_size == 0:
        raise LoadError(file, "the file is empty")
    data = OsmData()
    wkb = osmium.geom.WKBFactory()

    class Handler(osmium.SimpleHandler):
        def node(self, n: Any) -> None:
            if len(n.tags) and (kept := _node_tags({t.k: t.v for t in n.tags})):
                data.node_tags[n.id] = kept

        def way(self, w: Any) -> None:
            if "building" in w.tags:
                data.building_objects += 1
            if not w.tags.get("highway"):
                return
            refs = []
            for nd in w.nodes:
                refs.append(nd.ref)
                if nd.location.valid():
                    data.nodes[nd.ref] = (nd.location.lon, nd.location.lat)
            data.ways.append(Way(w.id, refs, {t.k: t.v for t in w.tags}))

        def relation(self, r: Any) -> None:
            if "building" in r.tags and r.tags.get("type") == "multipolygon":
                data.building_objects += 1

        def area(self, a: Any) -> None:
            if "building" not in a.tags:
                return
            try:
                geom = shapely.from_wkb(wkb.create_multipolygon(a))
            except RuntimeError:
                return
            kind = "way" if a.from_way() else "relation"
            data.buildings.append((f"{kind}/{a.orig_id()}", geom))

    try:
        Handler().apply_file(file, locations=True)
    except RuntimeError as exc:
        raise LoadError(file, f"not a readable OSM PBF file: {exc}") from exc
    return data
