"""OpenStreetMap → a walkable terrain: navpoints at the nodes of pedestrian ways, reachspecs
between consecutive nodes, buildings as obstacles, projected to the data's UTM zone.

Rules (see docs/navgraph-format.md):
- a way is walkable when it has a `highway` value other than motorway, trunk and their
  links (those only with `foot=yes`), not `proposed`/`construction`, and neither `foot` nor
  `access` is `no`/`private` (`access=no` with `foot=yes|designated|permissive` is walkable);
- a reachspec is one-way only where walkers are restricted (`oneway:foot`,
  `foot:forward=no`, `foot:backward=no`); a car `oneway` does not bind walkers;
- the largest connected component is kept unless `all_components`.
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import numpy as np
import psycopg
import shapely
from pyproj import Transformer

from loaders.bulk import LoadReport, bulk_transaction, copy_rows
from loaders.graph import (
    FLAG_SEPARATOR,
    NAVPOINT_STAGE,
    OBSTACLE_STAGE,
    REACHSPEC_STAGE,
    Origin,
    create_graph_staging,
    merge_graph,
)
from loaders.osm_read import OsmData, read_overpass, read_pbf
from loaders.terrain import HUMAN_WALK_SPEED_M_S, TerrainMeta, create_terrain
from service.attribution import OSM_ATTRIBUTION
from service.errors import LoadError

CAR_ONLY = {"motorway", "trunk", "motorway_link", "trunk_link"}
NOT_BUILT = {"proposed", "construction", "abandoned", "razed", "disused"}
FORBIDDEN = {"no", "private"}
FOOT_ALLOWED = {"yes", "designated", "permissive", "official"}
TRUE = {"yes", "true", "1"}

Edge = tuple[int, int]  # (a, b) with a < b


def walkable(tags: dict[str, str]) -> bool:
    """May a pedestrian use a way with these tags?"""
    highway, foot, access = tags.get("highway", ""), tags.get("foot", ""), tags.get("access", "")
    if not highway or highway in NOT_BUILT or foot in FORBIDDEN:
        return False
    if highway in CAR_ONLY and foot != "yes":
        return False
    return not (access in FORBIDDEN and foot not in FOOT_ALLOWED)


def foot_direction(tags: dict[str, str]) -> int:
    """0: two-way for walkers; 1: only along the way's node order; -1: only against it."""
    oneway = tags.get("oneway:foot", "")
    if oneway in TRUE or tags.get("foot:backward") == "no":
        return 1
    if oneway == "-1" or tags.get("foot:forward") == "no":
        return -1
    return 0


def way_flags(tags: dict[str, str]) -> list[str]:
    flags = []
    if tags.get("highway") == "steps":
        flags.append("steps")
    if tags.get("footway") == "crossing":
        flags.append("crossing")
    for key in ("bridge", "tunnel", "indoor"):
        if tags.get(key, "no") not in ("no", ""):
            flags.append(key)
    return flags


def node_flags(tags: dict[str, str] | None) -> list[str]:
    if not tags:
        return []
    flags = []
    if tags.get("highway") in ("crossing", "traffic_signals", "elevator"):
        flags.append(tags["highway"])
    for key in ("entrance", "barrier", "door"):
        if key in tags:
            flags.append(key)
    return flags


class _Edges:
    """Reachspecs keyed by their unordered node pair; two-way wins over one-way duplicates."""

    def __init__(self) -> None:
        self.direction: dict[Edge, int] = {}  # 0 two-way, 1 a→b, -1 b→a
        self.flags: dict[Edge, list[str]] = {}

    def add(self, u: int, v: int, direction: int, flags: list[str]) -> None:
        key, d = ((u, v), direction) if u < v else ((v, u), -direction)
        old = self.direction.get(key)
        if old is None:
            self.direction[key], self.flags[key] = d, flags
        elif old != d:
            self.direction[key] = 0


def build_edges(data: OsmData, report: LoadReport) -> _Edges:
    edges = _Edges()
    dropped = Counter[str]()
    for way in data.ways:
        if not walkable(way.tags):
            dropped["ways_not_walkable"] += 1
            continue
        direction, flags = foot_direction(way.tags), way_flags(way.tags)
        for u, v in zip(way.nodes, way.nodes[1:], strict=False):
            if u not in data.nodes or v not in data.nodes:
                dropped["segments_with_missing_nodes"] += 1
            elif u != v:
                edges.add(u, v, direction, flags)
    report.dropped.update(dropped)
    return edges


def components(edges: _Edges) -> dict[int, int]:
    """Union-find over the (undirected) edges: node → root."""
    parent: dict[int, int] = {}

    def find(x: int) -> int:
        root = x
        while parent.setdefault(root, root) != root:
            root = parent[root]
        while parent[x] != root:
            parent[x], x = root, parent[x]
        return root

    for a, b in edges.direction:
        ra, rb = find(a), find(b)
        if ra != rb:
            parent[max(ra, rb)] = min(ra, rb)
    return {n: find(n) for n in parent}


def utm_epsg(lon: float, lat: float) -> int:
    """EPSG code of the WGS 84 / UTM zone containing (lon, lat): 326zz north, 327zz south."""
    zone = min(int((lon + 180) // 6) + 1, 60)
    return (32600 if lat >= 0 else 32700) + zone


def read_osm(path: Path) -> OsmData:
    name = path.name.lower()
    if name.endswith(".pbf"):
        return read_pbf(path)
    if name.endswith(".json"):
        return read_overpass(path)
    raise LoadError(str(path), "unknown OSM format: expected .osm.pbf or Overpass .json")


def load_osm(
    conn: psycopg.Connection,
    terrain: str,
    path: Path,
    *,
    replace: bool = False,
    all_components: bool = False,
) -> LoadReport:
    """Load an OSM extract as terrain `terrain` (projected to UTM, metres, 1.4 m/s).

    Runs in one `bulk_transaction`: commits when `conn` is idle, else joins the caller's
    transaction as a savepoint. Nothing is stored when anything fails.
    """
    path = Path(path)
    if not path.is_file():
        raise LoadError(str(path), "no such file")
    data = read_osm(path)
    report = LoadReport(terrain)
    edges = build_edges(data, report)
    if not edges.direction:
        raise LoadError(str(path), "no walkable ways (highway=*) with known nodes")
    roots = components(edges)
    sizes = Counter(roots.values())
    keep_root = max(sizes, key=lambda r: (sizes[r], -r))
    if all_components:
        keep = set(roots)
    else:
        keep = {n for n, r in roots.items() if r == keep_root}
        report.dropped["components"] = len(sizes) - 1
        report.dropped["navpoints_in_smaller_components"] = len(roots) - len(keep)
        report.dropped["reachspecs_in_smaller_components"] = sum(
            1 for a, _ in edges.direction if a not in keep
        )
    report.counts["components_in_data"] = len(sizes)

    node_ids = sorted(keep)
    lonlat = np.array([data.nodes[n] for n in node_ids])
    epsg = utm_epsg(float(lonlat[:, 0].mean()), float(lonlat[:, 1].mean()))
    to_utm = Transformer.from_crs(4326, epsg, always_xy=True)
    xs, ys = to_utm.transform(lonlat[:, 0], lonlat[:, 1])
    meta = TerrainMeta(
        srid=epsg,
        unit_m=1.0,
        walk_speed=HUMAN_WALK_SPEED_M_S,
        description=f"OpenStreetMap extract {path.name}, EPSG:{epsg}",
        source=f"osm:{path.name} ({OSM_ATTRIBUTION})",
    )
    with bulk_transaction(conn):
        tid, messages = create_terrain(conn, terrain, meta, replace=replace)
        report.messages += messages
        create_graph_staging(conn, obstacles=True)
        copy_rows(
            conn,
            NAVPOINT_STAGE,
            ["ext_id", "kind", "x", "y", "z", "flags"],
            (
                (
                    f"node/{n}",
                    "pathnode",
                    float(x),
                    float(y),
                    0.0,
                    FLAG_SEPARATOR.join(node_flags(data.node_tags.get(n))),
                )
                for n, x, y in zip(node_ids, xs, ys, strict=True)
            ),
        )
        copy_rows(
            conn,
            REACHSPEC_STAGE,
            ["from_id", "to_id", "flags", "one_way"],
            (
                (f"node/{a}", f"node/{b}", FLAG_SEPARATOR.join(edges.flags[(a, b)]), d != 0)
                if d >= 0
                else (f"node/{b}", f"node/{a}", FLAG_SEPARATOR.join(edges.flags[(a, b)]), True)
                for (a, b), d in edges.direction.items()
                if a in keep
            ),
        )
        staged = copy_rows(
            conn,
            OBSTACLE_STAGE,
            ["ext_id", "kind", "wkb"],
            (
                (
                    ext,
                    "building",
                    shapely.to_wkb(
                        shapely.transform(
                            geom, lambda c: np.column_stack(to_utm.transform(c[:, 0], c[:, 1]))
                        )
                    ),
                )
                for ext, geom in data.buildings
            ),
        )
        origin = Origin(str(path), str(path))
        merge_graph(conn, tid, epsg, origin, report, obstacles=True)
    report.dropped["buildings_not_assembled"] = data.building_objects - len(data.buildings)
    report.dropped["obstacles_empty_or_invalid"] = staged - report.counts["obstacles"]
    report.counts["srid"] = epsg
    if not all_components and report.dropped["components"]:
        report.messages.append(
            f"kept the largest connected component ({len(keep)} navpoints); dropped "
            f"{report.dropped['components']} smaller ones with "
            f"{report.dropped['navpoints_in_smaller_components']} navpoints"
        )
    return report
