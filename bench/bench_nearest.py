"""Snapping a coordinate to the nearest navpoint (`iia.nearest_navpoint`, used by the route
configurations given by coordinates and by the routes API), against the form it had before:
`ST_Force2D(geom) <-> ST_SetSRID(…, ST_SRID(geom))`, which no index can serve, so every
call read and sorted the whole terrain.

A synthetic grid terrain (bench_load_navgraph's generator) is loaded, then a second one at
the same coordinates (terrains share a frame, as UT2004 maps do); the same random points
are snapped by both forms, one call each, and a whole batch of route configurations is
snapped in one LATERAL query as `iia load configs` does. Runs on a throwaway database;
writes its section of BENCHMARKS.md.

Usage: .venv/bin/python bench/bench_nearest.py [--side 300] [--points 300]
"""

from __future__ import annotations

import argparse
import os
import random
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import psycopg

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench.bench_load_navgraph import SPACING, write_graph
from bench.benchlib import machine, throwaway_database, write_section
from loaders.navgraph import load_navgraph

MARK = "nearest"

NEW = "SELECT navpoint_id FROM iia.nearest_navpoint(%s, %s, %s)"
# The function's body before this change, verbatim but for the names.
OLD = """
SELECT n.id FROM iia.navpoint n WHERE n.terrain_id = %s
ORDER BY ST_Force2D(n.geom) <-> ST_SetSRID(ST_MakePoint(%s, %s), ST_SRID(n.geom)) LIMIT 1
"""
BATCH_NEW = """
SELECT count(a.navpoint_id) FROM unnest(%s::float8[], %s::float8[]) AS s(x, y)
LEFT JOIN LATERAL iia.nearest_navpoint(%s, s.x, s.y) a ON true
"""
BATCH_OLD = """
SELECT count(a.id) FROM unnest(%s::float8[], %s::float8[]) AS s(x, y)
LEFT JOIN LATERAL (
    SELECT n.id FROM iia.navpoint n WHERE n.terrain_id = %s
    ORDER BY ST_Force2D(n.geom) <-> ST_SetSRID(ST_MakePoint(s.x, s.y), ST_SRID(n.geom))
    LIMIT 1
) a ON true
"""


def one_by_one(conn: psycopg.Connection, query: str, tid: int, pts: list[Any]) -> dict[str, Any]:
    """Median and p90 ms per call, and the navpoints found."""
    ms, found = [], []
    for x, y in pts:
        t0 = time.perf_counter()
        row = conn.execute(query, (tid, x, y)).fetchone()
        ms.append((time.perf_counter() - t0) * 1000.0)
        found.append(row[0] if row else None)
    ms.sort()
    return {"median": statistics.median(ms), "p90": ms[int(0.9 * len(ms))], "found": found}


def batch(conn: psycopg.Connection, query: str, tid: int, pts: list[Any]) -> float:
    xs, ys = [p[0] for p in pts], [p[1] for p in pts]
    t0 = time.perf_counter()
    n = conn.execute(query, (xs, ys, tid)).fetchone()[0]  # type: ignore[index]
    assert n == len(pts), n
    return time.perf_counter() - t0


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--side", type=int, default=300, help="grid side of each terrain")
    parser.add_argument("--points", type=int, default=300)
    args = parser.parse_args()
    r: dict[str, Any] = {"load": os.getloadavg()}
    rnd = random.Random(11)
    extent = (args.side - 1) * SPACING
    pts = [(rnd.uniform(0, extent), rnd.uniform(0, extent)) for _ in range(args.points)]
    with tempfile.TemporaryDirectory() as tmp, throwaway_database() as url:
        nav, n, _ = write_graph(Path(tmp), args.side)
        r["n"] = n
        with psycopg.connect(url, autocommit=True) as conn:
            for k in (1, 2):
                load_navgraph(conn, f"snap-{k}", nav)
            conn.execute("ANALYZE iia.navpoint")
            tid = int(conn.execute("SELECT id FROM iia.terrain WHERE name = 'snap-1'").fetchone()[0])  # type: ignore[index]  # fmt: skip
            plan = "\n".join(
                x[0] for x in conn.execute("EXPLAIN " + NEW, (tid, 1.0, 1.0)).fetchall()
            )
            r["new_plan"] = "navpoint_geom_gix" if "navpoint_geom_gix" in plan else "no GiST"
            r["new"] = one_by_one(conn, NEW, tid, pts)
            r["old"] = one_by_one(conn, OLD, tid, pts)
            r["same"] = r["new"]["found"] == r["old"]["found"]
            r["batch_new"] = batch(conn, BATCH_NEW, tid, pts)
            r["batch_old"] = batch(conn, BATCH_OLD, tid, pts)
    write(r, args.points)


def write(r: dict[str, Any], points: int) -> None:
    new, old = r["new"], r["old"]
    lines = [
        "## Snapping to the nearest navpoint (bench/bench_nearest.py)",
        "",
        f"{machine()}; local cluster; throwaway database. Two terrains, each the same "
        f"synthetic grid of {r['n']:,} navpoints ({SPACING:.0f} uu spacing) at the same "
        f"coordinates; {points} random points in the first one's extent, the same for both "
        "forms. Baseline: the function's previous body, `ORDER BY ST_Force2D(geom) <-> "
        "ST_SetSRID(ST_MakePoint(x, y), ST_SRID(geom))`, measured in the same run.",
        "",
        "| form | per call ms (median / p90) | batch of all points in one LATERAL query s |",
        "|---|---|---|",
        f"| `iia.nearest_navpoint` (`geom <-> point`, GiST KNN) | {new['median']:.2f} / "
        f"{new['p90']:.2f} | {r['batch_new']:.3f} |",
        f"| previous form (`ST_Force2D(geom) <-> …`) | {old['median']:.2f} / "
        f"{old['p90']:.2f} | {r['batch_old']:.3f} |",
        "",
        f"Ratio previous / now: **{old['median'] / new['median']:.0f}×** per call, "
        f"**{r['batch_old'] / r['batch_new']:.0f}×** for the batch. The plan of the function "
        f"uses {r['new_plan']}; both forms found the same navpoints: {r['same']}. "
        f"Load average at the start (1, 5, 15 min): {', '.join(f'{x:.2f}' for x in r['load'])}.",
        "",
    ]
    write_section(MARK, lines)


if __name__ == "__main__":
    main()
