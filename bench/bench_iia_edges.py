"""IIA* on a large navmesh: where the time of a route goes, and the two fixes against the
baseline in the same run: the segment A*'s edges with the reachspec ends stored (migration
0023) instead of the view that read them from the geometry per row (recreated here), and
the candidate pool read as an array of ids with the rows of the drawn candidates only,
instead of a row per candidate.

A generated 93 × 93 navmesh (UT2004 units, cells of 750 uu, 12 % holes; tests/navmesh_maps.py:
10,000+ polygons, 50,000+ navpoints) is loaded with `load_navmesh`; start–destination pairs
are polygon navpoints 12,000–20,000 uu apart, the tuned parameters, seed 3. Both variants plan
the same pairs in rotating order and must return the same routes (the same edges in the same
order, the same pool in the same order, the same values).
Usage: .venv/bin/python bench/bench_iia_edges.py [--pairs N] [--grid 93]
"""

from __future__ import annotations

import argparse
import collections
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import psycopg
from psycopg import sql

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from bench.bench_navmesh_iia import pairs  # noqa: E402
from bench.benchlib import machine, write_section  # noqa: E402
from loaders.navmesh import load_navmesh  # noqa: E402
from service.planner import queries  # noqa: E402
from service.planner.iia import plan_iia  # noqa: E402
from service.planner.params import IIAParams, resolve  # noqa: E402
from service.planner.queries import CandidatePool, PlannerDb  # noqa: E402
from tests.support.database import fresh_database  # noqa: E402
from tests.support.navmesh_maps import grid_mesh, write_pogamut  # noqa: E402

MARK = "iia_edges"
LEGACY_VIEW = """
CREATE VIEW iia.routing_edge_legacy AS
SELECT r.id, r.terrain_id, r.source, r.target, r.length * r.cost_factor AS cost,
       CASE WHEN r.two_way THEN r.length * r.cost_factor ELSE -1 END AS reverse_cost,
       ST_X(ST_StartPoint(r.geom)) AS x1, ST_Y(ST_StartPoint(r.geom)) AS y1,
       ST_X(ST_EndPoint(r.geom)) AS x2, ST_Y(ST_EndPoint(r.geom)) AS y2, r.geom
FROM iia.reachspec r
"""
TIMED = ("astar", "candidate_pool", "visible", "connected", "position")


VARIANTS = {"baseline": (True, True), "stored ends": (False, True), "both": (False, False)}


@contextmanager
def legacy(edges: bool, rows: bool) -> Iterator[None]:
    """`edges`: the segment A* reads the legacy view (x1..y2 from the geometry per row);
    `rows`: the candidate pool is read a row per candidate."""
    box, whole, pool = queries._EDGES_BOX, queries._EDGES_ALL, PlannerDb.candidate_pool
    if edges:
        view = "FROM iia.routing_edge_legacy"
        queries._EDGES_BOX = sql.SQL(box.as_string().replace("FROM iia_api.routing_edge", view))
        queries._EDGES_ALL = sql.SQL(whole.as_string().replace("FROM iia_api.routing_edge", view))
    if rows:
        PlannerDb.candidate_pool = lambda db, *a: CandidatePool.of(db.candidates(*a))  # type: ignore[method-assign]
    try:
        yield
    finally:
        queries._EDGES_BOX, queries._EDGES_ALL = box, whole
        PlannerDb.candidate_pool = pool  # type: ignore[method-assign]


def timed(db: PlannerDb, into: dict[str, float]) -> None:
    """Accumulate the seconds of each kind of query into `into`."""
    for name in TIMED:
        orig: Callable[..., Any] = getattr(db, name)

        def wrap(*a: Any, _o: Callable[..., Any] = orig, _n: str = name, **k: Any) -> Any:
            t0 = time.perf_counter()
            try:
                return _o(*a, **k)
            finally:
                into[_n] += time.perf_counter() - t0

        setattr(db, name, wrap)


def run(url: str, n_pairs: int, grid: int) -> list[str]:
    with tempfile.TemporaryDirectory() as tmp, psycopg.connect(url, autocommit=True) as conn:
        mesh = write_pogamut(Path(tmp) / "grid.navmesh", grid_mesh(grid))
        counts = load_navmesh(conn, "big", mesh).counts
        conn.execute(LEGACY_VIEW)
        tid = int(conn.execute("SELECT id FROM iia.terrain WHERE name = 'big'").fetchone()[0])  # type: ignore[index]
        params = resolve(IIAParams(), 0.01905)
        names = list(VARIANTS)
        secs: dict[str, collections.defaultdict[str, float]] = {
            v: collections.defaultdict(float) for v in names
        }
        totals = dict.fromkeys(names, 0.0)
        segments = 0
        for i, (s, s_xyz, d, d_xyz) in enumerate(pairs(conn, tid, n_pairs)):
            routes = {}
            for name in names[i % 3 :] + names[: i % 3]:
                with legacy(*VARIANTS[name]):
                    db = PlannerDb(conn, tid)
                    timed(db, secs[name])  # wraps the methods as patched
                    t0 = time.perf_counter()
                    plan = plan_iia(db, s, d, s_xyz, d_xyz, params, seed=3)
                    totals[name] += time.perf_counter() - t0
                routes[name] = plan.navpoints
            assert len({tuple(r) for r in routes.values()}) == 1, (
                "the variants planned other routes"
            )
            segments += len(plan.segments)
    base = totals["baseline"]
    share = {k: v / totals["baseline"] for k, v in secs["baseline"].items()}
    rows = [
        ("baseline: x1..y2 read per row (view), a row per candidate", "baseline"),
        ("x1..y2 stored with the reachspec (migration 0023)", "stored ends"),
        ("and the pool as an array of ids, rows of the drawn only", "both"),
    ]
    lines = [
        "## IIA* on a large navmesh: edge ends stored, candidate ids (`bench/bench_iia_edges.py`)",
        "",
        f"Machine: {machine()}.",
        f"Generated {grid} × {grid} navmesh: {counts['polygons']:,} polygons, "
        f"{counts['navpoints']:,} navpoints, {counts['reachspecs']:,} reachspecs, "
        f"{counts['obstacles']} `outside_walkable` pieces. {n_pairs} pairs 12,000–20,000 uu "
        f"apart, seed 3, the tuned parameters: {segments} segments in all; every variant plans "
        "the same routes (checked), in rotating order, in the same run.",
        "",
        "Where the baseline's time goes: "
        + ", ".join(f"{k} {100 * v:.0f} %" for k, v in sorted(share.items(), key=lambda kv: -kv[1]))
        + " (`astar`: the segment A\\*; `candidate_pool`: the candidate query). The reach grows by INC "
        "every segment, so a long route's late segments see boxes of most of the map: their "
        "pool and their segment A\\* read tens of thousands of rows.",
        "",
        "| variant | s in all | s in segment A\\* | s in the pool query | ms a segment | baseline / variant |",
        "|---|---|---|---|---|---|",
    ]
    for label, name in rows:
        t, sec = totals[name], secs[name]
        lines.append(
            f"| {label} | {t:.1f} | {sec['astar']:.1f} | {sec['candidate_pool']:.1f} | "
            f"{1000 * t / segments:.0f} | **{base / t:.2f}x** |"
        )
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--pairs", type=int, default=4)
    parser.add_argument("--grid", type=int, default=93)
    args = parser.parse_args()
    with fresh_database("iia_bench") as url:
        lines = run(url, args.pairs, args.grid)
    write_section(MARK, lines)
    print("\n".join(lines))


if __name__ == "__main__":
    main()
