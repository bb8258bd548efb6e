"""The project's OSM import against osm2pgrouting, the tool pgRouting users run, on the same
extract (data/osm/helsinki-centre.osm.pbf): time, node and edge counts, and how far the two
graphs' shortest paths agree.

osm2pgrouting reads .osm XML only, so the extract is converted with `osmium cat` first
(timed apart). It runs with its pedestrian map configuration into a throwaway database of
its own; `loaders.osm.load_osm` reads the .pbf into another (migrated) one. For 100 random
pairs of OSM nodes that are vertices of both graphs (osm2pgrouting keeps only the nodes
where ways meet or end), the shortest path lengths are compared: ours by pgr_dijkstra over
iia_api.routing_edge (UTM metres), theirs by pgr_dijkstra over `ways` with `length_m` both ways
(their `oneway` is the car's; walkers may go both ways unless a foot restriction says
otherwise, as ours do). Needs the Debian packages osm2pgrouting and osmium-tool.
Usage: .venv/bin/python bench/bench_osm2pgrouting.py
"""

from __future__ import annotations

import random
import statistics
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

import psycopg
from psycopg import sql
from psycopg.conninfo import conninfo_to_dict

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from bench.benchlib import machine, write_section  # noqa: E402
from loaders.osm import load_osm, walkable  # noqa: E402
from loaders.osm_read import read_pbf  # noqa: E402
from tests.support.database import fresh_database  # noqa: E402

PBF = ROOT / "data" / "osm" / "helsinki-centre.osm.pbf"
MAPCONFIG = Path("/usr/share/osm2pgrouting/mapconfig_for_pedestrian.xml")
PAIRS = 100

_OURS = """
SELECT coalesce(max(agg_cost), -1) FROM pgr_dijkstra(
    'SELECT id, source, target, cost, reverse_cost FROM iia_api.routing_edge WHERE terrain_id = '
    || %s::int, %s::bigint, %s::bigint, directed => true) WHERE edge = -1
"""
_THEIRS = """
SELECT coalesce(max(agg_cost), -1) FROM pgr_dijkstra(
    'SELECT gid AS id, source, target, length_m AS cost, length_m AS reverse_cost FROM ways',
    %s::bigint, %s::bigint, directed => true) WHERE edge = -1
"""
# Their graph restricted to the ways our pedestrian filter admits (loaders.osm.walkable on the
# way's tags; members of relations carry no highway tag of their own and drop out).
_THEIRS_AGREED = """
SELECT coalesce(max(agg_cost), -1) FROM pgr_dijkstra(
    'SELECT gid AS id, source, target, length_m AS cost, length_m AS reverse_cost FROM ways
      WHERE osm_id IN (SELECT osm_id FROM bench_walkable)',
    %s::bigint, %s::bigint, directed => true) WHERE edge = -1
"""
# The same without their stray edges (see mark_stray).
_THEIRS_CLEAN = """
SELECT coalesce(max(agg_cost), -1) FROM pgr_dijkstra(
    'SELECT gid AS id, source, target, length_m AS cost, length_m AS reverse_cost FROM ways
      WHERE osm_id IN (SELECT osm_id FROM bench_walkable)
        AND gid NOT IN (SELECT gid FROM bench_stray)',
    %s::bigint, %s::bigint, directed => true) WHERE edge = -1
"""


def osm2pgrouting(url: str, osm: Path) -> float:
    """osm2pgrouting with the pedestrian configuration, seconds. Debian's copy of that file
    has comments after its root element, which its own XML parser rejects: they are cut."""
    text = MAPCONFIG.read_text()
    end = text.index("</configuration>") + len("</configuration>")
    config = osm.with_name("mapconfig_for_pedestrian.xml")
    config.write_text(text[:end] + "\n")
    with psycopg.connect(url, autocommit=True) as c:
        c.execute("CREATE EXTENSION IF NOT EXISTS postgis")
        c.execute("CREATE EXTENSION IF NOT EXISTS pgrouting")
        c.execute("CREATE EXTENSION IF NOT EXISTS hstore")  # --tags
    p = conninfo_to_dict(url)
    cmd = ["osm2pgrouting", "-f", str(osm), "-c", str(config), "-d", str(p["dbname"]),
           "-U", str(p["user"]), "-h", str(p.get("host", "127.0.0.1")),
           "-p", str(p.get("port", 5432)), "-W", str(p.get("password", "")), "--clean",
           "--tags", "--addnodes"]  # fmt: skip
    t0 = time.perf_counter()
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=1800, check=False)
    if done.returncode != 0:
        raise RuntimeError(f"osm2pgrouting failed:\n{done.stdout[-2000:]}{done.stderr[-2000:]}")
    return time.perf_counter() - t0


def count(conn: psycopg.Connection, query: str, *args: object) -> int:
    row = conn.execute(query, args).fetchone()
    assert row is not None
    return int(row[0])


def main() -> None:
    res: dict[str, float] = {}
    with tempfile.TemporaryDirectory() as tmp, fresh_database("iia_bench") as ours_url:
        osm = Path(tmp) / "helsinki.osm"
        t0 = time.perf_counter()
        subprocess.run(["osmium", "cat", str(PBF), "-o", str(osm)], check=True, timeout=600)
        res["osmium_s"] = time.perf_counter() - t0
        with fresh_database("iia_bench", migrated=False) as theirs_url:
            res["theirs_s"] = osm2pgrouting(theirs_url, osm)
            with psycopg.connect(ours_url) as ours, psycopg.connect(theirs_url) as theirs:
                t0 = time.perf_counter()
                load_osm(ours, "helsinki", PBF)
                res["ours_s"] = time.perf_counter() - t0
                tid = count(ours, "SELECT id FROM iia.terrain WHERE name = 'helsinki'")
                res["ours_nodes"] = count(
                    ours, "SELECT count(*) FROM iia.navpoint WHERE terrain_id = %s", tid
                )
                res["ours_edges"] = count(
                    ours, "SELECT count(*) FROM iia.reachspec WHERE terrain_id = %s", tid
                )
                res["theirs_nodes"] = count(theirs, "SELECT count(*) FROM ways_vertices_pgr")
                res["theirs_edges"] = count(theirs, "SELECT count(*) FROM ways")
                ids: dict[str, int] = dict(
                    ours.execute(
                        "SELECT ext_id, id FROM iia.navpoint WHERE terrain_id = %s", (tid,)
                    ).fetchall()
                )
                shared = [
                    (int(v), ids[f"node/{o}"])
                    for v, o in theirs.execute(
                        "SELECT id, osm_id FROM ways_vertices_pgr ORDER BY id"
                    ).fetchall()
                    if f"node/{o}" in ids
                ]
                res["shared_vertices"] = len(shared)
                res["not_walkable_ways"], res["not_walkable_km"] = mark_walkable(theirs)
                stray, res["stray_km"] = mark_stray(theirs)
                res["stray_edges"] = sum(stray.values())
                for k in ("gap", "foreign point", "misjoined"):
                    res[f"stray {k}"] = stray[k]
                rng = random.Random(16)
                rel: list[float] = []
                agreed: list[float] = []
                clean: list[float] = []
                missing = {"ours": 0, "theirs": 0, "agreed": 0, "clean": 0}
                for _ in range(PAIRS):
                    (ta, oa), (tb, ob) = rng.sample(shared, 2)
                    d_ours = count_f(ours, _OURS, tid, oa, ob)
                    d_theirs = count_f(theirs, _THEIRS, ta, tb)
                    d_agreed = count_f(theirs, _THEIRS_AGREED, ta, tb)
                    d_clean = count_f(theirs, _THEIRS_CLEAN, ta, tb)
                    if d_ours < 0 or d_theirs < 0:
                        missing["ours" if d_ours < 0 else "theirs"] += 1
                        continue
                    rel.append((d_ours - d_theirs) / d_theirs)
                    if d_agreed < 0:
                        missing["agreed"] += 1
                    else:
                        agreed.append((d_ours - d_agreed) / d_agreed)
                    if d_clean < 0:
                        missing["clean"] += 1
                    else:
                        clean.append((d_ours - d_clean) / d_clean)
    write(res, rel, agreed, clean, missing)


def mark_walkable(theirs: psycopg.Connection) -> tuple[int, float]:
    """Table bench_walkable: the osm ids of their ways that our filter admits. Returns the
    count and kilometres of the others."""
    rows = theirs.execute(
        "SELECT w.osm_id, sum(w.length_m), hstore_to_array(max(o.tags::text)::hstore)"
        " FROM ways w LEFT JOIN osm_ways o ON o.osm_id = w.osm_id GROUP BY w.osm_id"
    ).fetchall()
    keep, dropped, km = [], 0, 0.0
    for osm_id, length, arr in rows:
        flat = list(arr or [])
        tags = dict(zip(flat[0::2], flat[1::2], strict=True))
        if walkable(tags):
            keep.append(int(osm_id))
        else:
            dropped, km = dropped + 1, km + float(length) / 1000
    id_table(theirs, "bench_walkable", "osm_id", keep)
    return dropped, km


def id_table(conn: psycopg.Connection, table: str, column: str, ids: list[int]) -> None:
    """A table of ids, committed."""
    name, col = sql.Identifier(table), sql.Identifier(column)
    conn.execute(sql.SQL("CREATE TABLE {} ({} bigint PRIMARY KEY)").format(name, col))
    with conn.cursor() as cur, cur.copy(sql.SQL("COPY {} FROM STDIN").format(name)) as cp:
        for i in ids:
            cp.write_row((i,))
    conn.commit()


def mark_stray(theirs: psycopg.Connection) -> tuple[Counter[str], float]:
    """Table bench_stray: their edges, on the ways both filters admit, that do not follow an
    OSM way. The extract is clipped at its bounding box, so some ways name nodes it does not
    hold. osm2pgrouting 2.3 leaves such nodes out and joins what remains by straight lines
    (pgRouting/osm2pgrouting#244), and misplaces points of clipped ways (#183). A point is
    matched to nodes by its coordinates (1e-7 degrees, as OSM stores them); an edge is stray
    when a point is at no node of a highway way (`foreign point`), or two consecutive points
    are no consecutive pair of a way: with only missing nodes between them (`gap`) or not
    (`misjoined`). Returns the stray edges' count by kind and their kilometres."""
    data = read_pbf(PBF)
    at: dict[tuple[int, int], set[int]] = {}
    for node, (lon, lat) in data.nodes.items():
        at.setdefault((round(lon * 1e7), round(lat * 1e7)), set()).add(node)
    steps: set[frozenset[int]] = set()
    gaps: set[frozenset[int]] = set()
    for way in data.ways:
        held = [n for n in way.nodes if n in data.nodes]
        steps.update(frozenset(p) for p in zip(way.nodes, way.nodes[1:], strict=False))
        gaps.update(frozenset(p) for p in zip(held, held[1:], strict=False))

    def kind(points: list[list[float]]) -> str | None:
        nodes = [at.get((round(x * 1e7), round(y * 1e7)), set()) for x, y in points]
        if not all(nodes):
            return "foreign point"
        found = None
        for a, b in zip(nodes, nodes[1:], strict=False):
            pairs = {frozenset((u, v)) for u in a for v in b}
            if pairs & steps:
                continue
            if not pairs & gaps:
                return "misjoined"
            found = "gap"
        return found

    rows = theirs.execute(
        "SELECT gid, length_m, (SELECT array_agg(ARRAY[st_x(g.geom), st_y(g.geom)] ORDER BY"
        " g.path) FROM st_dumppoints(the_geom) g) FROM ways"
        " WHERE osm_id IN (SELECT osm_id FROM bench_walkable)"
    ).fetchall()
    kinds: Counter[str] = Counter()
    stray, km = [], 0.0
    for gid, length, points in rows:
        if (k := kind(points)) is not None:
            kinds[k] += 1
            stray.append(int(gid))
            km += float(length) / 1000
    id_table(theirs, "bench_stray", "gid", stray)
    return kinds, km


def count_f(conn: psycopg.Connection, query: str, *args: object) -> float:
    row = conn.execute(query, args).fetchone()
    assert row is not None
    return float(row[0])


def spread(rel: list[float]) -> str:
    a = sorted(abs(r) for r in rel)
    longer = sum(r > 0.005 for r in rel)
    shorter = sum(r < -0.005 for r in rel)
    return (
        f"median {statistics.median(a):.3%}, 95th percentile"
        f" {a[min(len(a) - 1, int(0.95 * len(a)))]:.3%}, max {a[-1]:.3%}; within 0.5 %:"
        f" {len(a) - longer - shorter} of {len(a)} (ours longer: {longer}, shorter: {shorter})"
    )


def write(
    res: dict[str, float],
    rel: list[float],
    agreed: list[float],
    clean: list[float],
    missing: dict[str, int],
) -> None:
    lines = [
        "## OSM import against osm2pgrouting (bench/bench_osm2pgrouting.py)",
        "",
        f"{machine()}; PostgreSQL 15, pgRouting; throwaway databases; extract"
        f" data/osm/helsinki-centre.osm.pbf ({PBF.stat().st_size / 1e6:.1f} MB);"
        " osm2pgrouting 2.3 with mapconfig_for_pedestrian.xml. Other engineers' work shared"
        " the 2 cores.",
        "",
        "| | time s | nodes | edges |",
        "|---|---|---|---|",
        f"| `osmium cat` .pbf → .osm (osm2pgrouting reads XML only) | {res['osmium_s']:.1f} | | |",
        f"| osm2pgrouting (pedestrian; `--tags --addnodes` for the comparison below) | {res['theirs_s']:.1f} | {res['theirs_nodes']:,.0f} |"
        f" {res['theirs_edges']:,.0f} |",
        f"| `load_osm` (`iia load navgraph` on OSM), from the .pbf | {res['ours_s']:.1f} |"
        f" {res['ours_nodes']:,.0f} | {res['ours_edges']:,.0f} |",
        "",
        f"Time, ours / osm2pgrouting: **{res['ours_s'] / res['theirs_s']:.2f}** (with the"
        f" conversion theirs needs: {res['ours_s'] / (res['theirs_s'] + res['osmium_s']):.2f}).",
        "",
        f"Shortest paths between {PAIRS} random pairs of the {res['shared_vertices']:,.0f} OSM"
        f" nodes that are vertices of both graphs (no path in ours: {missing['ours']}, in"
        f" theirs: {missing['theirs']}), length difference (ours − theirs) / theirs:",
        "",
        f"* their whole graph: {spread(rel)};",
        f"* their graph without the {res['not_walkable_ways']:,.0f} ways ({res['not_walkable_km']:.1f}"
        f" km) our pedestrian filter refuses (no path: {missing['agreed']}): {spread(agreed)};",
        f"* the same without their {res['stray_edges']:,.0f} stray edges ({res['stray_km']:.1f}"
        f" km; below; no path: {missing['clean']}): {spread(clean)}.",
        "",
        "Why they differ: osm2pgrouting splits ways only where they meet (its vertices are the"
        " intersections and way ends, an edge keeps the inner nodes as geometry), ours has a"
        " navpoint at every node of a walkable way (a reachspec per consecutive pair) and keeps"
        " the largest component. Its pedestrian configuration admits ways by `highway` value"
        " alone: ways with `foot=no` or `access=private|no` (cycleways closed to walkers,"
        " private service roads), which ours refuses, and the outlines of multipolygon"
        " relations (pedestrian squares mapped as relations: their members carry no `highway`"
        " tag), which ours does not read as ways.",
        "",
        "The extract is clipped at its bounding box, so ways that leave it name nodes it does"
        " not hold. Ours drops the segments that touch a missing node (the load report counts"
        " them). osm2pgrouting 2.3 builds edges that follow no OSM way instead: of its edges on"
        " the ways both filters admit, the edges that join the nodes left on either side of"
        f" missing ones by a straight line (pgRouting/osm2pgrouting#244): {res['stray gap']:,.0f};"
        " that have a point at the coordinates of no highway node (a few metres from one:"
        f" another node's position): {res['stray foreign point']:,.0f}; that join points"
        f" that are no consecutive pair of any way (#183): {res['stray misjoined']:,.0f}."
        " Those shortcuts are why ours is longer on the"
        " agreed graph. Without them the median difference is the UTM projection's scale"
        " against their geodesic length; where theirs is longer, removing a stray edge also"
        " removed the real piece of way it stands for (not traced pair by pair).",
    ]
    write_section("osm2pgrouting", lines)
    print("\n".join(lines))


if __name__ == "__main__":
    main()
