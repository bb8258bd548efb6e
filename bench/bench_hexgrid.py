"""Hex-grid benchmark: load the Helsinki OSM extract, build a 5 m hexagonal pathnode grid over
its free space; beside it, in the same run, the grid's navpoint test done per point against
the obstacles' GiST index (the baseline the one prepared obstacle union replaced).

Runs on a throwaway database (created and dropped here); writes its section of BENCHMARKS.md.
Usage: .venv/bin/python bench/bench_hexgrid.py
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Any

import psycopg

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench.benchlib import ROOT, machine, write_section
from loaders.hexgrid import build_hexgrid
from loaders.osm import load_osm
from service.attribution import OSM_ATTRIBUTION
from tests.support.database import fresh_database

MARK = "hexgrid"
HELSINKI = ROOT / "data" / "osm" / "helsinki-centre.osm.pbf"
SPACING = 5.0

_AREA = (
    "SELECT ST_SetSRID(ST_Extent(geom)::geometry, 32635) FROM iia.navpoint WHERE terrain_id = %s"
)
_PREPARED = """
SELECT count(*) FROM iia_api.hexgrid_nodes(%(area)s::geometry,
    iia_api.hexgrid_blocked(%(tid)s, %(area)s::geometry, 0), %(s)s, 0)
"""
_PROBE = """
SELECT count(*) FROM iia_api.hexgrid_lattice(%(area)s::geometry, %(s)s, 0) l
WHERE NOT EXISTS (SELECT 1 FROM iia.obstacle o
                  WHERE o.terrain_id = %(tid)s AND ST_Intersects(o.geom, l.geom))
"""


def timed(conn: psycopg.Connection, query: str, params: dict[str, Any]) -> tuple[float, int]:
    start = time.perf_counter()
    row = conn.execute(query, params).fetchone()
    return time.perf_counter() - start, int(row[0]) if row else 0


def main() -> None:
    r: dict[str, Any] = {}
    with fresh_database("iia_bench") as url, psycopg.connect(url) as conn:
        start = time.perf_counter()
        load = load_osm(conn, "helsinki", HELSINKI)
        r["load"] = time.perf_counter() - start
        r["osm"] = load.counts
        tid = conn.execute("SELECT id FROM iia.terrain WHERE name = 'helsinki'").fetchone()[0]  # type: ignore[index]
        area = conn.execute(_AREA, (tid,)).fetchone()[0]  # type: ignore[index]
        conn.commit()
        conn.execute("SET jit = off")
        p = {"tid": tid, "area": area, "s": SPACING}
        r["prepared"], n1 = timed(conn, _PREPARED, p)
        r["probe"], n2 = timed(conn, _PROBE, p)
        assert n1 == n2, (n1, n2)  # the two tests agree on every lattice point
        conn.commit()
        start = time.perf_counter()
        grid = build_hexgrid(conn, "helsinki", SPACING)
        r["build"] = time.perf_counter() - start
        r["grid"], r["phases"] = grid.counts, grid.seconds
    print(r)
    write(r)


def write(r: dict[str, Any]) -> None:
    lines = [
        "## Hex grid (bench/bench_hexgrid.py)",
        "",
        f"{machine()}; PostgreSQL 15 + PostGIS 3, local cluster shared with other work; "
        f"throwaway database. `helsinki-centre.osm.pbf` ({OSM_ATTRIBUTION}).",
        "",
        "| step | seconds | result |",
        "|---|---|---|",
        f"| load the extract (`load_osm`) | {r['load']:.1f} | {r['osm']['navpoints']:,} navpoints, "
        f"{r['osm']['reachspecs']:,} reachspecs, {r['osm']['obstacles']} obstacles |",
        f"| build a {SPACING:g} m hex grid (`build_hexgrid`, one transaction) | {r['build']:.1f} | "
        f"{r['grid']['navpoints']:,} navpoints, {r['grid']['reachspecs']:,} reachspecs |",
        f"| **load + build** | **{r['load'] + r['build']:.1f}** | |",
        "",
        "Build phases (s): "
        + ", ".join(f"{k} {v:.1f}" for k, v in r["phases"].items())
        + " (`lattice`: points and their obstacle test; `edges`: neighbour segments and their "
        "test; `replace`: old graph out, new navpoints and reachspecs in, with the indexes).",
        "",
        "Navpoint test of the same lattice, same run: against one prepared union of the "
        f"obstacles {r['prepared']:.2f} s, per point against the obstacles' GiST index "
        f"{r['probe']:.2f} s (ratio **{r['probe'] / r['prepared']:.2f}**).",
        "",
    ]
    write_section(MARK, lines)


if __name__ == "__main__":
    main()
