"""Batch route planning against single requests: IIA* routes/s on Altona over HTTP (a real
`iia serve`), single POST /routes against POST /routes/batch, with 1 and 4 clients, and the
per-route floor (the route's stored segment searches, pgr_aStar alone, re-run).

Runs on a throwaway database with the Altona OSM terrain; the same start, destination and
seeds for every variant; writes its section of BENCHMARKS.md.
Usage: .venv/bin/python bench/bench_batch.py
"""

from __future__ import annotations

import json
import statistics
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import httpx
import psycopg

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from bench.benchlib import machine, write_section  # noqa: E402
from loaders.osm import load_osm  # noqa: E402
from service.planner.queries import PlannerDb  # noqa: E402
from tests.support.database import fresh_database  # noqa: E402
from tests.support.service import live_service  # noqa: E402

ALTONA = ROOT / "data" / "osm" / "altona-walkable.overpass.json"
ROUTES = 32  # per client
CLIENTS = (1, 4)


def ends(conn: psycopg.Connection, tid: int) -> tuple[str, str]:
    """bench_planner's Altona pair: the south-west-most navpoint and one ~250 m from it."""
    a = conn.execute(
        "SELECT ext_id FROM iia.navpoint WHERE terrain_id = %s ORDER BY ST_X(geom) + ST_Y(geom),"
        " id LIMIT 1",
        (tid,),
    ).fetchone()
    assert a is not None
    b = conn.execute(
        "SELECT n.ext_id FROM iia.navpoint n, iia.navpoint s WHERE n.terrain_id = %s"
        " AND s.ext_id = %s AND s.terrain_id = n.terrain_id"
        " ORDER BY abs(ST_Distance(n.geom, s.geom) - 250), n.id LIMIT 1",
        (tid, a[0]),
    ).fetchone()
    assert b is not None
    return str(a[0]), str(b[0])


TIMINGS: list[tuple[float, float, float, int]] = []  # single: client ms, total, planning, queries


def single(base: str, bodies: list[dict[str, Any]]) -> list[int]:
    out = []
    with httpx.Client(timeout=300) as c:
        for body in bodies:
            t0 = time.perf_counter()
            r = c.post(f"{base}/terrains/altona/routes", json=body)
            client_ms = (time.perf_counter() - t0) * 1000
            r.raise_for_status()
            t = r.json()["timings"]
            TIMINGS.append((client_ms, t["total_ms"], t["planning_ms"], t["planning_queries"]))
            out.append(int(r.json()["run_id"]))
    return out


def batch(base: str, bodies: list[dict[str, Any]]) -> list[int]:
    with httpx.Client(timeout=300) as c:
        r = c.post(f"{base}/terrains/altona/routes/batch", json={"routes": bodies})
        r.raise_for_status()
        return [int(json.loads(line)["run_id"]) for line in r.text.splitlines()]


def load(base: str, fn: Any, a: str, b: str, clients: int) -> tuple[float, list[int]]:
    """routes/s of `clients` concurrent clients, each sending ROUTES routes (seeds disjoint)."""
    work = [
        [{"start": a, "destination": b, "seed": 1000 * k + s} for s in range(ROUTES)]
        for k in range(clients)
    ]
    t0 = time.perf_counter()
    with ThreadPoolExecutor(max_workers=clients) as pool:
        ids = [i for part in pool.map(lambda w: fn(base, w), work) for i in part]
    return clients * ROUTES / (time.perf_counter() - t0), ids


def same_routes(conn: psycopg.Connection, x: list[int], y: list[int]) -> bool:
    q = (
        "SELECT navpoints, (SELECT array_agg(s.walked::text ORDER BY s.k) FROM iia.run_segment s"
        " WHERE s.run_id = r.id) FROM iia.run r WHERE r.id = ANY(%s)"
        " ORDER BY array_position(%s, r.id)"
    )
    return conn.execute(q, (x, x)).fetchall() == conn.execute(q, (y, y)).fetchall()


def floor_ms(conn: psycopg.Connection, tid: int, run_ids: list[int]) -> tuple[float, float]:
    """Per route: the stored segment searches re-run (ms), and their count."""
    db = PlannerDb(conn, tid)
    per_route, counts = [], []
    for rid in run_ids:
        segs = conn.execute(
            "SELECT from_id, target_id, ST_XMin(box), ST_YMin(box), ST_XMax(box), ST_YMax(box)"
            " FROM iia.run_segment WHERE run_id = %s ORDER BY k",
            (rid,),
        ).fetchall()
        t0 = time.perf_counter()
        for f, t, *box in segs:
            db.astar(int(f), int(t), None if box[0] is None else tuple(box))
        per_route.append((time.perf_counter() - t0) * 1000)
        counts.append(len(segs))
    return statistics.mean(per_route), statistics.mean(counts)


def main() -> None:
    with fresh_database("iia_bench") as url:
        with psycopg.connect(url) as conn:
            load_osm(conn, "altona", ALTONA)
            conn.commit()
            row = conn.execute("SELECT id FROM iia.terrain WHERE name = 'altona'").fetchone()
            assert row is not None
            tid = int(row[0])
            a, b = ends(conn, tid)
        res: dict[tuple[str, int], tuple[float, list[int]]] = {}
        with live_service(url, ready="/ready", IIA_POOL_MAX_SIZE="16") as base:
            single(base, [{"start": a, "destination": b, "seed": 0}] * 2)  # warm up
            batch(base, [{"start": a, "destination": b, "seed": 0}] * 2)
            for c in CLIENTS:
                res["single", c] = load(base, single, a, b, c)
                res["batch", c] = load(base, batch, a, b, c)
                if c == 1:
                    one = [statistics.mean(col) for col in zip(*TIMINGS, strict=True)]
        with psycopg.connect(url) as conn:
            identical = all(
                same_routes(conn, res["single", c][1], res["batch", c][1]) for c in CLIENTS
            )
            floor, segs = floor_ms(conn, tid, res["batch", 1][1])
    lines = [
        "## Batch route planning (bench/bench_batch.py)",
        "",
        f"{machine()}; PostgreSQL 15, pgRouting; throwaway database; a real `iia serve` on"
        " 127.0.0.1, httpx clients. IIA* with the default parameters on Altona OSM (routes"
        f" ~250 m straight), {ROUTES} routes a client: single POST /terrains/altona/routes"
        " one after another, or one POST /terrains/altona/routes/batch of them. Other"
        " engineers' tests and benchmarks shared the 2 cores during the run.",
        "",
        "| clients | single routes/s | batch routes/s | batch / single |",
        "|---|---|---|---|",
    ]
    for c in CLIENTS:
        s, bt = res["single", c][0], res["batch", c][0]
        lines.append(f"| {c} | {s:.1f} | {bt:.1f} | **{bt / s:.2f}×** |")
    client, total, planning, queries = one
    lines += [
        "",
        "Where a single route's time goes (1 client, means): client latency"
        f" {client:.1f} ms = the service's `total_ms` {total:.1f} ms (of which planning queries"
        f" {planning:.1f} ms in {queries:.1f} round trips; the rest is the ends, the stored run,"
        f" its COMMIT with the metric flush and reading it back) + {client - total:.1f} ms of"
        " HTTP, pool checkout, validation and JSON.",
        "",
        f"Batch routes identical to the single routes for the same seeds: **{identical}**.",
        "",
        f"Per-route floor: the stored segment searches alone (pgr_aStar on the visible box,"
        f" {segs:.1f} per route, re-run one after another) take {floor:.1f} ms a route ="
        f" **{1000 / floor:.1f} routes/s**, {1000 / floor / res['batch', 1][0]:.2f}× the batch"
        " with 1 client. Draws whose target has no path in the box add searches the stored"
        " segments do not show (the batch skips those it knows unreachable), so the real"
        " floor is a little higher than this.",
    ]
    write_section("batch", lines)
    print("\n".join(lines))


if __name__ == "__main__":
    main()
