"""Snapping a coordinate to the nearest navpoint (`iia_api.nearest_navpoint`, used by the route
configurations given by coordinates and by the routes API), against the form it had before:
one KNN walk by `geom <-> point`, whose exact recheck ran before the terrain filter and so
failed with mixed SRIDs as soon as the walk met another terrain's navpoints. The function
now walks by `<#>` (box distance, no recheck) to 16 candidates and takes the exact nearest
of them (a box query when they cannot decide); this measures what that costs.

A synthetic grid terrain (bench_load_navgraph's generator) is loaded, then a second one at
the same coordinates (terrains share a frame, as UT2004 maps do; both srid 0, so that the
previous form works); the same random points are snapped by both forms, one call each,
and a whole batch of route configurations is snapped in one LATERAL query as `iia load
configs` does; then points far outside the terrain (the ring is widest there). Runs on a
throwaway database; writes its section of BENCHMARKS.md.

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
from bench.benchlib import machine, write_section
from loaders.navgraph import load_navgraph
from tests.support.database import fresh_database

MARK = "nearest"

NEW = "SELECT navpoint_id FROM iia_api.nearest_navpoint(%(tid)s, %(x)s, %(y)s)"
# The function's body before this change, verbatim but for the names.
OLD = """
SELECT n.id FROM iia.navpoint n WHERE n.terrain_id = %(tid)s
ORDER BY n.geom <-> ST_SetSRID(ST_MakePoint(%(x)s, %(y)s),
                               (SELECT ST_SRID(m.geom) FROM iia.navpoint m
                                WHERE m.terrain_id = %(tid)s LIMIT 1))
LIMIT 1
"""
BATCH_NEW = """
SELECT count(a.navpoint_id) FROM unnest(%(xs)s::float8[], %(ys)s::float8[]) AS s(x, y)
LEFT JOIN LATERAL iia_api.nearest_navpoint(%(tid)s, s.x, s.y) a ON true
"""
BATCH_OLD = """
SELECT count(a.id) FROM unnest(%(xs)s::float8[], %(ys)s::float8[]) AS s(x, y)
LEFT JOIN LATERAL (
    SELECT n.id FROM iia.navpoint n WHERE n.terrain_id = %(tid)s
    ORDER BY n.geom <-> ST_SetSRID(ST_MakePoint(s.x, s.y),
                                   (SELECT ST_SRID(m.geom) FROM iia.navpoint m
                                    WHERE m.terrain_id = %(tid)s LIMIT 1))
    LIMIT 1
) a ON true
"""


def one_by_one(
    conn: psycopg.Connection, queries: dict[str, str], tid: int, pts: list[Any]
) -> dict[str, dict[str, Any]]:
    """Per form: median and p90 ms per call, and the navpoints found. The forms take turns
    point by point, so that a busy machine weighs on both alike."""
    ms: dict[str, list[float]] = {k: [] for k in queries}
    found: dict[str, list[Any]] = {k: [] for k in queries}
    for x, y in pts:
        for name, query in queries.items():
            t0 = time.perf_counter()
            row = conn.execute(query, {"tid": tid, "x": x, "y": y}).fetchone()
            ms[name].append((time.perf_counter() - t0) * 1000.0)
            found[name].append(row[0] if row else None)
    out = {}
    for name, times in ms.items():
        times.sort()
        out[name] = {"median": statistics.median(times), "p90": times[int(0.9 * len(times))],
                     "found": found[name]}  # fmt: skip
    return out


def batch(conn: psycopg.Connection, query: str, tid: int, pts: list[Any]) -> float:
    xs, ys = [p[0] for p in pts], [p[1] for p in pts]
    t0 = time.perf_counter()
    n = conn.execute(query, {"xs": xs, "ys": ys, "tid": tid}).fetchone()[0]  # type: ignore[index]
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
    # far outside (as longitude/latitude sent to a UTM terrain is): every navpoint of the
    # terrain lies within the first candidate's distance box
    far = [(rnd.uniform(-1e6, -9e5), rnd.uniform(-1e6, -9e5)) for _ in range(args.points // 10)]
    with tempfile.TemporaryDirectory() as tmp, fresh_database("iia_bench") as url:
        nav, n, _ = write_graph(Path(tmp), args.side)
        r["n"] = n
        with psycopg.connect(url, autocommit=True) as conn:
            for k in (1, 2):
                load_navgraph(conn, f"snap-{k}", nav)
            conn.execute("ANALYZE iia.navpoint")
            tid = int(conn.execute("SELECT id FROM iia.terrain WHERE name = 'snap-1'").fetchone()[0])  # type: ignore[index]  # fmt: skip
            plan = "\n".join(x[0] for x in conn.execute(
                "EXPLAIN " + NEW, {"tid": tid, "x": 1.0, "y": 1.0}).fetchall())  # fmt: skip
            knn = "Order By: (geom <#>" in plan and "Seq Scan" not in plan
            r["new_plan"] = "the KNN walk of navpoint_geom_gix" if knn else "NO KNN WALK"
            forms = {"new": NEW, "old": OLD}
            one_by_one(conn, forms, tid, pts[:20])  # warm-up: caches, prepared statements
            r.update(one_by_one(conn, forms, tid, pts))
            far_r = one_by_one(conn, forms, tid, far)
            r["far_new"], r["far_old"] = far_r["new"], far_r["old"]
            r["same"] = (r["new"]["found"] == r["old"]["found"]
                         and r["far_new"]["found"] == r["far_old"]["found"])  # fmt: skip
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
        f"forms, and {points // 10} points about 10⁶ units outside it. Baseline: the "
        "function's previous body, one KNN walk `ORDER BY geom <-> point` (which failed with "
        "mixed SRIDs when the walk met another terrain's navpoints), measured in the same run.",
        "",
        "| form | per call ms (median / p90) | batch of all points in one LATERAL query s | "
        "far points, per call ms (median / p90) |",
        "|---|---|---|---|",
        f"| `iia_api.nearest_navpoint` (`<#>` KNN walk to 16 candidates, the exact nearest of them) | "
        f"{new['median']:.2f} / {new['p90']:.2f} | {r['batch_new']:.3f} | "
        f"{r['far_new']['median']:.2f} / {r['far_new']['p90']:.2f} |",
        f"| previous form (`geom <-> point` KNN walk) | {old['median']:.2f} / "
        f"{old['p90']:.2f} | {r['batch_old']:.3f} | "
        f"{r['far_old']['median']:.2f} / {r['far_old']['p90']:.2f} |",
        "",
        f"Ratio now / previous: **{new['median'] / old['median']:.2f}×** per call, "
        f"**{r['batch_new'] / r['batch_old']:.2f}×** for the batch, "
        f"**{r['far_new']['median'] / r['far_old']['median']:.2f}×** far outside. The plan of "
        f"the function uses {r['new_plan']}; both forms found the same navpoints: "
        f"{r['same']}. Load average at the start (1, 5, 15 min): "
        f"{', '.join(f'{x:.2f}' for x in r['load'])}.",
        "",
    ]
    write_section(MARK, lines)


if __name__ == "__main__":
    main()
