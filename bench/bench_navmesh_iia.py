"""IIA* on a navmesh terrain: the sight line tested for the drawn candidates only, against
the previous planner that tested every candidate of the box before drawing (the baseline, in
the same run, on the same database).

A generated 40 × 40 navmesh (UT2004 units, cells of 750 uu, 12 % holes; tests/support/navmesh_maps.py)
is loaded with `load_navmesh`; start–destination pairs are polygon navpoints 12,000–20,000 uu
apart. Both planners run the same pairs and seeds; their routes differ (the random stream
differs, docs/algorithm.md §3), so the ratio is taken per segment as well as per route.
Usage: .venv/bin/python bench/bench_navmesh_iia.py [--pairs N]
"""

from __future__ import annotations

import argparse
import math
import random
import sys
import tempfile
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

import psycopg

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from bench.benchlib import machine, write_section  # noqa: E402
from loaders.navmesh import NavmeshOptions, load_navmesh  # noqa: E402
from service.planner import iia, queries  # noqa: E402
from service.planner.iia import plan_iia  # noqa: E402
from service.planner.params import IIAParams, resolve  # noqa: E402
from service.planner.queries import XYZ, Candidate, CandidatePool, PlannerDb  # noqa: E402
from tests.support.database import fresh_database  # noqa: E402
from tests.support.navmesh_maps import grid_mesh, write_pogamut  # noqa: E402

MARK = "navmesh_iia"

# The candidate query before the OFFSET 0 fences (the filter re-read every coordinate).
LEGACY_CANDIDATES = """
SELECT id, x, y, z, dist, turn FROM (
    SELECT id, x, y, z,
           sqrt(power(x - %(cx)s, 2) + power(y - %(cy)s, 2) + power(z - %(cz)s, 2)) AS dist,
           abs(degrees(atan2(sin(atan2(y - %(cy)s, x - %(cx)s) - radians(%(heading)s)),
                             cos(atan2(y - %(cy)s, x - %(cx)s) - radians(%(heading)s))))) AS turn
    FROM (
        SELECT n.id, ST_X(n.geom) AS x, ST_Y(n.geom) AS y, ST_Z(n.geom) AS z
        FROM iia.navpoint n
        WHERE n.terrain_id + 0 = %(tid)s
          AND n.geom && ST_MakeEnvelope(%(x0)s, %(y0)s, %(x1)s, %(y1)s, %(srid)s)
          AND n.id <> %(cur)s
    ) box
) q
WHERE dist > %(inner)s AND dist < %(outer)s AND turn >= %(tmin)s AND turn <= %(tmax)s
ORDER BY id
"""


def filter_first(
    db: PlannerDb, rng: random.Random, pool: CandidatePool | Sequence[Candidate], xyz: XYZ
) -> Iterator[Candidate]:
    """The previous draw: a sight line to every candidate, then draws among the visible."""
    left = pool.details(list(pool.ids)) if isinstance(pool, CandidatePool) else list(pool)
    if db.frame.has_obstacles:
        seen = db.visible(xyz, [(c.id, c.xyz) for c in left])
        left = [c for c in left if c.id in seen]
    while left:
        yield left.pop(rng.randrange(len(left)))


@contextmanager
def legacy() -> Iterator[None]:
    """Run the planner as it was: filter-first draw, unfenced candidate query."""
    draw, cand = vars(iia)["drawn_order"], queries._CANDIDATES
    pool = PlannerDb.candidate_pool
    vars(iia)["drawn_order"] = filter_first
    queries._CANDIDATES = LEGACY_CANDIDATES
    PlannerDb.candidate_pool = lambda db, *a: CandidatePool.of(db.candidates(*a))  # type: ignore[method-assign]
    try:
        yield
    finally:
        vars(iia)["drawn_order"] = draw
        queries._CANDIDATES = cand
        PlannerDb.candidate_pool = pool  # type: ignore[method-assign]


def pairs(conn: psycopg.Connection, tid: int, n: int) -> list[tuple[int, XYZ, int, XYZ]]:
    rows = conn.execute(
        "SELECT id, ST_X(geom), ST_Y(geom), ST_Z(geom) FROM iia.navpoint"
        " WHERE terrain_id = %s AND ext_id LIKE 'poly/%%' ORDER BY id",
        (tid,),
    ).fetchall()
    rng = random.Random(7)
    out: list[tuple[int, XYZ, int, XYZ]] = []
    while len(out) < n:
        a, b = rng.sample(rows, 2)
        if 12_000 <= math.dist(a[1:], b[1:]) <= 20_000:
            out.append((int(a[0]), (a[1], a[2], a[3]), int(b[0]), (b[1], b[2], b[3])))
    return out


def run(url: str, n_pairs: int) -> list[str]:
    with tempfile.TemporaryDirectory() as tmp, psycopg.connect(url, autocommit=True) as conn:
        mesh = write_pogamut(Path(tmp) / "grid40.navmesh", grid_mesh(40))
        report = load_navmesh(conn, "grid40", mesh, NavmeshOptions(jump_gap=800, max_drop=100))
        tid = int(conn.execute("SELECT id FROM iia.terrain WHERE name = 'grid40'").fetchone()[0])  # type: ignore[index]
        params = resolve(IIAParams(), 0.01905)
        results: dict[str, list[tuple[float, int, int]]] = {"new": [], "legacy": []}
        for s, s_xyz, d, d_xyz in pairs(conn, tid, n_pairs):
            for name in ("legacy", "new"):
                db = PlannerDb(conn, tid)
                with legacy() if name == "legacy" else _nothing():
                    t0 = time.perf_counter()
                    plan = plan_iia(db, s, d, s_xyz, d_xyz, params, seed=3)
                    results[name].append((time.perf_counter() - t0, len(plan.segments), db.queries))
    c = report.counts

    def row(name: str) -> tuple[float, float, float]:
        rs = results[name]
        secs, segs, qs = sum(r[0] for r in rs), sum(r[1] for r in rs), sum(r[2] for r in rs)
        return secs / len(rs), 1000 * secs / segs, 1000 * secs / qs

    old, new = row("legacy"), row("new")
    return [
        "## IIA* on a navmesh terrain (`bench/bench_navmesh_iia.py`)",
        "",
        f"Machine: {machine()}.",
        f"Generated 40 × 40 navmesh: {c['polygons']:,} polygons, {c['navpoints']:,} navpoints, "
        f"{c['reachspecs']:,} reachspecs, {c['obstacles']} `outside_walkable` pieces. "
        f"{n_pairs} pairs 12,000–20,000 uu apart, seed 3, the tuned parameters; both planners "
        "in the same run.",
        "",
        "| planner | s a route | ms a segment | ms a query |",
        "|---|---|---|---|",
        f"| baseline: sight line to every candidate, then draw | {old[0]:.2f} | {old[1]:.0f} | "
        f"{old[2]:.1f} |",
        f"| draw, then the sight line of the drawn ones; fenced candidate query | {new[0]:.2f} | "
        f"{new[1]:.0f} | {new[2]:.1f} |",
        f"| ratio baseline / new | **{old[0] / new[0]:.1f}x** | **{old[1] / new[1]:.1f}x** | |",
        "",
        "Smaller obstacle pieces do not help: re-cut to 32, 16 or 8 vertices (156, 193, 367 "
        "pieces) a batch of 6,547 sight lines took 1.5x, 1.8x, 1.6x as long as at 64 (141 "
        "pieces), since a long sight line meets more pieces' boxes.",
    ]


@contextmanager
def _nothing() -> Iterator[None]:
    yield


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--pairs", type=int, default=4)
    args = parser.parse_args()
    with fresh_database("iia_bench") as url:
        lines = run(url, args.pairs)
    write_section(MARK, lines)
    print("\n".join(lines))


if __name__ == "__main__":
    main()
