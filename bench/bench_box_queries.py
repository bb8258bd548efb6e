"""Planner box queries with overlapping terrains: plain `gist (geom)` plus a terrain filter
(the schema since migration 0008) against the `gist (terrain_id, geom)` btree_gist indexes
that 0002 had added (and 0008 dropped, because they dominated a bulk load's index builds).

UT2004 maps all sit around the origin, so terrains share a coordinate frame: with plain
GiST indexes a box query also visits the other terrains' rows in the box. Here 1 and then
5 identical grid terrains are loaded at the same coordinates, and the planner's own queries
(`PlannerDb.candidates`, the box edges query pgr_aStar runs, a segment A* in the box) are
timed over the same random boxes with either index set.

Runs on a throwaway database; writes its section of BENCHMARKS.md.
Usage: .venv/bin/python bench/bench_box_queries.py [--side 200] [--boxes 300]
"""

from __future__ import annotations

import argparse
import random
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import psycopg

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench.bench_load_navgraph import SPACING, write_graph  # noqa: E402
from bench.benchlib import machine, throwaway_database, write_section  # noqa: E402
from loaders.navgraph import load_navgraph  # noqa: E402
from service.planner.queries import _CANDIDATES, PlannerDb, square  # noqa: E402

MARK = "box_queries"
HALF = 2500.0  # box half-width (uu): rl 1500 + a reach of 1000, as in an IIA* segment
TERRAINS = 5
COMPOSITE = (
    "CREATE INDEX bench_navpoint_tg ON iia.navpoint USING gist (terrain_id, geom)",
    "CREATE INDEX bench_reachspec_tg ON iia.reachspec USING gist (terrain_id, geom)",
)


def _set_indexes(conn: psycopg.Connection, composite: bool) -> None:
    conn.execute(
        "DROP INDEX IF EXISTS iia.bench_navpoint_tg, iia.bench_reachspec_tg,"
        " iia.navpoint_terrain_geom_gix, iia.reachspec_terrain_geom_gix"  # before 0008
    )
    if composite:
        conn.execute("CREATE EXTENSION IF NOT EXISTS btree_gist")
        for ddl in COMPOSITE:
            conn.execute(ddl)
    conn.execute("ANALYZE iia.navpoint")
    conn.execute("ANALYZE iia.reachspec")


def _plan_index(conn: psycopg.Connection, query: str, params: Any = None) -> str:
    """The index names an EXPLAIN of `query` mentions."""
    plan = "\n".join(r[0] for r in conn.execute("EXPLAIN " + query, params).fetchall())
    names = [n for n in ("bench_navpoint_tg", "bench_reachspec_tg", "navpoint_geom_gix",
                         "reachspec_geom_gix", "reachspec_terrain_idx") if n in plan]  # fmt: skip
    return "+".join(names) or "seq scan"


def measure(conn: psycopg.Connection, tid: int, side: int, boxes: int) -> dict[str, Any]:
    """Median and p90 ms of the three box queries over `boxes` random boxes of terrain tid."""
    db = PlannerDb(conn, tid)
    ids = [
        int(r[0])
        for r in conn.execute(
            "SELECT id FROM iia.navpoint WHERE terrain_id = %s ORDER BY id", (tid,)
        ).fetchall()
    ]
    rnd = random.Random(7)
    times: dict[str, list[float]] = {"candidates": [], "edges": [], "astar": []}
    rows = {"candidates": 0, "edges": 0}
    margin = int(HALF / SPACING) + 1
    for _ in range(boxes):
        i, j = rnd.randrange(margin, side - margin), rnd.randrange(margin, side - margin)
        cur = ids[j * side + i]
        goal = ids[(j + margin // 2) * side + i + margin // 2]
        xyz = db.position(cur)
        box = square(xyz, HALF)
        t0 = time.perf_counter()
        found = db.candidates(cur, xyz, box, (1500, HALF), 0, (0, 180))
        t1 = time.perf_counter()
        got = conn.execute(db.edges_sql(box)).fetchall()
        t2 = time.perf_counter()
        db.astar(cur, goal, box)
        t3 = time.perf_counter()
        for name, ms in (("candidates", t1 - t0), ("edges", t2 - t1), ("astar", t3 - t2)):
            times[name].append(ms * 1000.0)
        rows["candidates"] += len(found)
        rows["edges"] += len(got)
    out: dict[str, Any] = {}
    for name, values in times.items():
        values.sort()
        out[name] = (statistics.median(values), values[int(0.9 * len(values))])
    out["rows"] = {k: v / boxes for k, v in rows.items()}
    x, y, _ = db.position(ids[(side // 2) * side + side // 2])
    box = (x - HALF, y - HALF, x + HALF, y + HALF)
    params = dict(tid=tid, cur=0, cx=x, cy=y, cz=0, x0=box[0], y0=box[1], x1=box[2], y1=box[3],
                  srid=0, inner=1500, outer=HALF, heading=0, tmin=0, tmax=180)  # fmt: skip
    out["plans"] = {
        "candidates": _plan_index(conn, _CANDIDATES, params),
        "edges": _plan_index(conn, db.edges_sql(box)),
    }
    return out


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--side", type=int, default=200, help="grid side of each terrain")
    parser.add_argument("--boxes", type=int, default=300)
    args = parser.parse_args()
    results: dict[str, Any] = {}
    with tempfile.TemporaryDirectory() as tmp, throwaway_database() as url:
        nav, n, m = write_graph(Path(tmp), args.side)
        results.update(n=n, m=m)
        with psycopg.connect(url, autocommit=True) as conn:
            tids = []
            for k in range(TERRAINS):
                load_navgraph(conn, f"overlap-{k}", nav)
                tids.append(int(conn.execute(
                    "SELECT id FROM iia.terrain WHERE name = %s", (f"overlap-{k}",)
                ).fetchone()[0]))  # type: ignore[index]  # fmt: skip
                if k in (0, TERRAINS - 1):
                    for composite in (False, True):
                        _set_indexes(conn, composite)
                        key = f"{k + 1}-{'composite' if composite else 'plain'}"
                        results[key] = measure(conn, tids[0], args.side, args.boxes)
                        print(key, results[key], flush=True)
                    _set_indexes(conn, False)
    write(results, args.boxes)


def write(r: dict[str, Any], boxes: int) -> None:
    lines = [
        "## Planner box queries with overlapping terrains (bench/bench_box_queries.py)",
        "",
        f"{machine()}; local cluster shared with other work; throwaway database. Each terrain "
        f"is the same synthetic grid of {r['n']:,} navpoints and {r['m']:,} reachspecs "
        f"({SPACING:.0f} uu spacing) at the same coordinates, as UT2004 maps share the frame "
        f"around the origin. {boxes} random boxes of {2 * HALF:.0f} × {2 * HALF:.0f} uu on "
        "the first terrain, the same boxes for every row; per query the median and 90th "
        "percentile in ms (client round trip included): `candidates` = "
        "`PlannerDb.candidates` (window 1500–2500 uu, any turn), `edges` = the box edges "
        "query pgr_aStar runs (all rows fetched), `A*` = a segment `pgr_aStar` in the box. "
        "`plain`: `gist (geom)` plus a `terrain_id` filter (the schema since migration 0008); "
        "`composite`: plus the btree_gist `gist (terrain_id, geom)` of migration 0002.",
        "",
        "| terrains in the frame | indexes | candidates ms | edges ms | A* ms | "
        "rows/box (candidates, edges) | index used (candidates; edges) |",
        "|---|---|---|---|---|---|---|",
    ]
    for k in (1, TERRAINS):
        for kind in ("plain", "composite"):
            x = r[f"{k}-{kind}"]
            lines.append(
                f"| {k} | {kind} | "
                + " | ".join(f"{x[q][0]:.2f} / {x[q][1]:.2f}" for q in ("candidates", "edges", "astar"))
                + f" | {x['rows']['candidates']:.0f}, {x['rows']['edges']:.0f}"
                + f" | {x['plans']['candidates']}; {x['plans']['edges']} |"
            )  # fmt: skip
    lines.append("")
    write_section(MARK, lines)


if __name__ == "__main__":
    main()
