"""IIA* on a large navmesh: where the time of a route goes, and the segment A*'s edge query
with the reachspec ends stored (migration 0022) against the view that read them from the
geometry per row (the baseline, recreated in the same database), in the same run.

A generated 93 × 93 navmesh (UT2004 units, cells of 750 uu, 12 % holes; tests/navmesh_maps.py:
10,000+ polygons, 50,000+ navpoints) is loaded with `load_navmesh`; start–destination pairs
are polygon navpoints 12,000–20,000 uu apart, the tuned parameters, seed 3. Both variants plan
the same pairs in alternating order and must return the same routes (the edges and their
order are the same; only where x1..y2 come from differs).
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
from bench.benchlib import machine, throwaway_database, write_section  # noqa: E402
from loaders.navmesh import load_navmesh  # noqa: E402
from service.planner import queries  # noqa: E402
from service.planner.iia import plan_iia  # noqa: E402
from service.planner.params import IIAParams, resolve  # noqa: E402
from service.planner.queries import PlannerDb  # noqa: E402
from tests.navmesh_maps import grid_mesh, write_pogamut  # noqa: E402

MARK = "iia_edges"
LEGACY_VIEW = """
CREATE VIEW iia.routing_edge_legacy AS
SELECT r.id, r.terrain_id, r.source, r.target, r.length * r.cost_factor AS cost,
       CASE WHEN r.two_way THEN r.length * r.cost_factor ELSE -1 END AS reverse_cost,
       ST_X(ST_StartPoint(r.geom)) AS x1, ST_Y(ST_StartPoint(r.geom)) AS y1,
       ST_X(ST_EndPoint(r.geom)) AS x2, ST_Y(ST_EndPoint(r.geom)) AS y2, r.geom
FROM iia.reachspec r
"""
TIMED = ("astar", "candidates", "visible", "connected", "position")


@contextmanager
def legacy(on: bool) -> Iterator[None]:
    """The segment A* reading the legacy view (x1..y2 from the geometry per row)."""
    box, whole = queries._EDGES_BOX, queries._EDGES_ALL
    if on:
        view = "FROM iia.routing_edge_legacy"
        queries._EDGES_BOX = sql.SQL(box.as_string().replace("FROM iia.routing_edge", view))
        queries._EDGES_ALL = sql.SQL(whole.as_string().replace("FROM iia.routing_edge", view))
    try:
        yield
    finally:
        queries._EDGES_BOX, queries._EDGES_ALL = box, whole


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
        secs: dict[str, dict[str, float]] = {
            v: collections.defaultdict(float) for v in ("legacy", "stored")
        }
        totals = {"legacy": 0.0, "stored": 0.0}
        queries_n = {"legacy": 0, "stored": 0}
        segments = 0
        for i, (s, s_xyz, d, d_xyz) in enumerate(pairs(conn, tid, n_pairs)):
            routes = {}
            order = ("legacy", "stored") if i % 2 == 0 else ("stored", "legacy")
            for name in order:
                db = PlannerDb(conn, tid)
                timed(db, secs[name])
                with legacy(name == "legacy"):
                    t0 = time.perf_counter()
                    plan = plan_iia(db, s, d, s_xyz, d_xyz, params, seed=3)
                    totals[name] += time.perf_counter() - t0
                queries_n[name] += db.queries
                routes[name] = plan.navpoints
            assert routes["legacy"] == routes["stored"], "the two variants planned other routes"
            segments += len(plan.segments)
    old, new = totals["legacy"], totals["stored"]
    share = {k: v / new for k, v in secs["stored"].items()}
    old_a, new_a = secs["legacy"]["astar"], secs["stored"]["astar"]
    return [
        "## IIA* on a large navmesh: the edge box stored (`bench/bench_iia_edges.py`)",
        "",
        f"Machine: {machine()}.",
        f"Generated {grid} × {grid} navmesh: {counts['polygons']:,} polygons, "
        f"{counts['navpoints']:,} navpoints, {counts['reachspecs']:,} reachspecs, "
        f"{counts['obstacles']} `outside_walkable` pieces. {n_pairs} pairs 12,000–20,000 uu "
        f"apart, seed 3, the tuned parameters: {segments} segments in all; both variants plan "
        "the same routes (checked), in alternating order, in the same run.",
        "",
        "Where a route's time goes (stored ends): "
        + ", ".join(f"{k} {100 * v:.0f} %" for k, v in sorted(share.items(), key=lambda kv: -kv[1]))
        + ". The reach grows by INC every segment, so a long route's late segments see boxes "
        "of most of the map: their candidate query and segment A* read tens of thousands of "
        "rows.",
        "",
        "| edges of the segment A* | s in all | s in segment A* | ms a segment |",
        "|---|---|---|---|",
        f"| baseline: x1..y2 read from the geometry per row (view) | {old:.1f} | {old_a:.1f} | "
        f"{1000 * old / segments:.0f} |",
        f"| x1..y2 stored with the reachspec (migration 0022) | {new:.1f} | {new_a:.1f} | "
        f"{1000 * new / segments:.0f} |",
        f"| ratio baseline / stored | **{old / new:.2f}x** | **{old_a / new_a:.2f}x** | |",
    ]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--pairs", type=int, default=4)
    parser.add_argument("--grid", type=int, default=93)
    args = parser.parse_args()
    with throwaway_database() as url:
        lines = run(url, args.pairs, args.grid)
    write_section(MARK, lines)
    print("\n".join(lines))


if __name__ == "__main__":
    main()
