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
import os
import random
import statistics
import sys
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import psycopg
from psycopg import sql

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import service.planner.queries as queries
from bench.bench_load_navgraph import SPACING, write_graph
from bench.benchlib import machine, write_section
from loaders.navgraph import load_navgraph
from service.planner.queries import PlannerDb, square
from tests.support.database import fresh_database

MARK = "box_queries"
HALF = 2500.0  # box half-width (uu): rl 1500 + a reach of 1000, as in an IIA* segment
TERRAINS = 5
#: Index set and query form: the planner's queries filter the terrain after the GiST
#: (`terrain_id + 0 = …`); "eq" restores the plain `terrain_id = …` they had before 0008.
MODES = {
    "plain": (False, False),  # the schema and queries since 0008
    "plain, terrain_id =": (False, True),  # 0008's indexes with the old queries
    "composite, terrain_id =": (True, True),  # before 0008
}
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


@contextmanager
def _query_form(eq: bool) -> Iterator[None]:
    """With `eq`, the planner's box queries as before 0008 (`terrain_id = …`), for comparison."""
    saved = queries._CANDIDATES, queries._EDGES_BOX
    if eq:
        queries._CANDIDATES = saved[0].replace("terrain_id + 0 =", "terrain_id =")
        queries._EDGES_BOX = sql.SQL(
            saved[1].as_string(None).replace("terrain_id + 0 =", "terrain_id =")
        )
    try:
        yield
    finally:
        queries._CANDIDATES, queries._EDGES_BOX = saved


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
        "candidates": _plan_index(conn, queries._CANDIDATES, params),
        "edges": _plan_index(conn, db.edges_sql(box)),
    }
    return out


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--side", type=int, default=200, help="grid side of each terrain")
    parser.add_argument("--boxes", type=int, default=300)
    args = parser.parse_args()
    results: dict[str, Any] = {"load": os.getloadavg()}
    with tempfile.TemporaryDirectory() as tmp, fresh_database("iia_bench") as url:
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
                    for mode, (composite, eq) in MODES.items():
                        _set_indexes(conn, composite)
                        with _query_form(eq):
                            results[f"{k + 1}-{mode}"] = measure(
                                conn, tids[0], args.side, args.boxes
                            )
                        print(mode, k + 1, results[f"{k + 1}-{mode}"], flush=True)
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
        "`plain`: `gist (geom)` and the queries' `terrain_id + 0 = …` filter (the schema "
        "and queries since migration 0008); `plain, terrain_id =`: the same indexes with the "
        "queries' old `terrain_id = …` (the planner then reads the whole terrain through the "
        "`terrain_id` btree when terrains overlap); `composite, terrain_id =`: as before 0008, "
        "plus the btree_gist `gist (terrain_id, geom)` of migration 0002.",
        "",
        "| terrains in the frame | indexes | candidates ms | edges ms | A* ms | "
        "rows/box (candidates, edges) | index used (candidates; edges) |",
        "|---|---|---|---|---|---|---|",
    ]
    for k in (1, TERRAINS):
        for kind in MODES:
            x = r[f"{k}-{kind}"]
            lines.append(
                f"| {k} | {kind} | "
                + " | ".join(f"{x[q][0]:.2f} / {x[q][1]:.2f}" for q in ("candidates", "edges", "astar"))
                + f" | {x['rows']['candidates']:.0f}, {x['rows']['edges']:.0f}"
                + f" | {x['plans']['candidates']}; {x['plans']['edges']} |"
            )  # fmt: skip
    new, old = r[f"{TERRAINS}-plain"], r[f"{TERRAINS}-composite, terrain_id ="]
    lines += [
        "",
        f"Load average at the start (1, 5, 15 min): {', '.join(f'{x:.2f}' for x in r['load'])}.",
        "",
        f"With one terrain the three are the same. With {TERRAINS} terrains in one frame the "
        f"plain GiST returns {TERRAINS}× the rows of the box and the terrain filter drops the "
        f"others: the segment A* takes {new['astar'][0]:.1f} ms against "
        f"{old['astar'][0]:.1f} ms with the composite index "
        f"({new['astar'][0] / old['astar'][0] - 1:+.0%}), the edges query "
        f"{new['edges'][0]:.1f} against {old['edges'][0]:.1f} ms, the candidates "
        f"{new['candidates'][0]:.1f} against {old['candidates'][0]:.1f} ms. That is the price of "
        "dropping the composite indexes, which took most of a bulk load's index builds "
        "(bench:load_navgraph); the plain `terrain_id = …` form would cost far more once "
        "terrains overlap (the planner's cost model prefers the correlated terrain btree). "
        "Partitioning the graph tables by terrain would give each terrain its own GiST and "
        "remove the price; not done yet.",
        "",
    ]
    write_section(MARK, lines)


if __name__ == "__main__":
    main()
