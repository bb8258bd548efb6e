"""Route noise benchmark: what perceived edge costs (docs/algorithm.md#route-noise) cost the
planner, against the same plans without noise, in the same run.

On a throwaway database with the Altona OSM terrain: 60 seeded pairs of navpoints 300–800 m
apart, planned (in memory, nothing stored) by the A*-like walker (td beyond every pair: the
final A* at once) and by the default IIA* with patience (many segment A*s), each without
noise and with route_noise 0.3 (spatial field of 100 m, and independent edges); the rounds
interleaved, the median of 5. Also the edges query of the whole graph alone. Writes its
section of BENCHMARKS.md.

Usage: .venv/bin/python bench/bench_route_noise.py
"""

from __future__ import annotations

import math
import random
import statistics
import sys
import time
from pathlib import Path

import psycopg
from psycopg import sql

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from bench.benchlib import machine, write_section  # noqa: E402
from loaders.osm import load_osm  # noqa: E402
from service.planner.iia import plan_iia  # noqa: E402
from service.planner.noise import RouteNoise  # noqa: E402
from service.planner.params import IIAParams, resolve  # noqa: E402
from service.planner.queries import XYZ, PlannerDb  # noqa: E402
from tests.support.database import fresh_database  # noqa: E402

ALTONA = ROOT / "data" / "osm" / "altona-walkable.overpass.json"
PAIRS, ROUNDS = 60, 5
Pair = tuple[int, XYZ, int, XYZ]


def pairs(conn: psycopg.Connection, db: PlannerDb) -> list[Pair]:
    rows = conn.execute(
        "SELECT id, ST_X(geom), ST_Y(geom), ST_Z(geom) FROM iia.navpoint n WHERE terrain_id = %s"
        " AND EXISTS (SELECT 1 FROM iia.reachspec r WHERE r.source = n.id) ORDER BY id",
        (db.frame.id,),
    ).fetchall()
    rng, out = random.Random(1), list[Pair]()
    while len(out) < PAIRS:
        a, b = rng.sample(rows, 2)
        if 300 <= math.dist(a[1:3], b[1:3]) <= 800 and db.connected(a[0], b[0]):
            out.append((int(a[0]), (a[1], a[2], a[3]), int(b[0]), (b[1], b[2], b[3])))
    conn.commit()
    return out


def main() -> None:
    with fresh_database("iia_bench") as url, psycopg.connect(url) as conn:
        load_osm(conn, "altona", ALTONA)
        conn.commit()
        tid = conn.execute("SELECT id FROM iia.terrain WHERE name = 'altona'").fetchone()
        assert tid is not None
        db = PlannerDb(conn, int(tid[0]))
        ps = pairs(conn, db)
        walkers = {"A*-like (td 2 km)": {"td": 2000.0}, "IIA* (defaults, patience)": {}}
        noises = {"none": {}, "0.3, field 100 m": {"route_noise": 0.3}}
        noises["0.3, independent"] = {"route_noise": 0.3, "route_noise_length": 0.0}
        ms: dict[tuple[str, str], list[float]] = {}
        queries: dict[tuple[str, str], int] = {}
        cds: dict[tuple[str, str], float] = {}
        for _ in range(ROUNDS):
            for w, wp in walkers.items():
                for n, np_ in noises.items():
                    p = resolve(IIAParams(**wp, **np_), 1.0, real_world=True)  # type: ignore[arg-type]
                    q0, t0 = db.queries, time.perf_counter()
                    cd = []
                    for k, (s, a, d, b) in enumerate(ps):
                        plan = plan_iia(db, s, d, a, b, p, k)
                        cd.append(plan.length / math.dist(a[:2], b[:2]))
                    conn.rollback()
                    ms.setdefault((w, n), []).append((time.perf_counter() - t0) * 1000 / PAIRS)
                    queries[(w, n)] = db.queries - q0
                    cds[(w, n)] = statistics.mean(cd)
        edge_ms: dict[str, float] = {}
        for n, noise in {"none": None, "0.3, field 100 m": RouteNoise(0.3, 100.0, 7)}.items():
            sql_text = db.edges_sql(None, noise)
            t = []
            for _ in range(20):
                t0 = time.perf_counter()
                conn.execute(sql.SQL(sql_text)).fetchall()  # the planner composed it
                t.append((time.perf_counter() - t0) * 1000)
            edge_ms[n] = statistics.median(t)
        edges = conn.execute(
            "SELECT count(*) FROM iia.reachspec WHERE terrain_id = %s", (db.frame.id,)
        ).fetchone()
    assert edges is not None
    lines = [
        "## Route noise (bench/bench_route_noise.py)",
        "",
        f"{machine()}. Altona ({edges[0]} reachspecs), {PAIRS} pairs 300–800 m apart, planned"
        f" in memory; median of {ROUNDS} interleaved rounds. Baseline: the same walker without"
        " noise, same run.",
        "",
        "| walker | route_noise | ms / route | ratio | queries / route | mean CD |",
        "|---|---|---|---|---|---|",
    ]
    for w in walkers:
        base = statistics.median(ms[(w, "none")])
        for n in noises:
            m = statistics.median(ms[(w, n)])
            lines.append(
                f"| {w} | {n} | {m:.1f} | {m / base:.2f} | {queries[(w, n)] / PAIRS:.1f}"
                f" | {cds[(w, n)]:.3f} |"
            )
    lines += [
        "",
        f"The edges query of the whole graph alone: {edge_ms['none']:.1f} ms without noise,"
        f" {edge_ms['0.3, field 100 m']:.1f} ms with (ratio"
        f" {edge_ms['0.3, field 100 m'] / edge_ms['none']:.2f}).",
    ]
    write_section("route_noise", lines)
    print("\n".join(lines))


if __name__ == "__main__":
    main()
