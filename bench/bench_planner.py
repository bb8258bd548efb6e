"""Planner benchmark: IIA* over HTTP (a real uvicorn on 127.0.0.1), the visible-box segment A*
against the whole graph, 100k- against 10k-navpoint grids, pgRouting A* against networkx.

Runs on a throwaway database (created and dropped here) with the Altona OSM terrain and
generated grids of 10,000 and 100,000 navpoints; writes its section of BENCHMARKS.md.
Usage: .venv/bin/python bench/bench_planner.py
"""

from __future__ import annotations

import datetime as dt
import json
import math
import os
import platform
import re
import statistics
import sys
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from functools import partial
from pathlib import Path
from typing import Any

import httpx
import networkx as nx
import psycopg

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from loaders.osm import load_osm  # noqa: E402
from service.planner.astar import shortest_path  # noqa: E402
from service.planner.params import astar_margin  # noqa: E402
from service.planner.queries import PlannerDb  # noqa: E402
from tests.support.database import fresh_database  # noqa: E402
from tests.support.graphs import graph, insert_grid  # noqa: E402
from tests.support.service import live_service  # noqa: E402

ALTONA = ROOT / "data" / "osm" / "altona-walkable.overpass.json"
MARK = "planner"
CLIENTS = (1, 4, 16)


def pct(values: list[float], q: float) -> float:
    xs = sorted(values)
    return xs[min(len(xs) - 1, max(0, math.ceil(q * len(xs)) - 1))]


def http_load(
    base: str, terrain: str, bodies: list[dict[str, Any]], clients: int
) -> dict[str, Any]:
    """Post every body once with `clients` concurrent clients: latency p50/p95, routes/s."""
    latencies: list[float] = []
    segments: list[int] = []
    lengths: list[float] = []

    def one(body: dict[str, Any]) -> None:
        with httpx.Client(timeout=300) as c:
            t0 = time.perf_counter()
            r = c.post(f"{base}/terrains/{terrain}/routes", json=body)
            latencies.append((time.perf_counter() - t0) * 1000)
            r.raise_for_status()
            segments.append(len(r.json()["segments"]))
            lengths.append(r.json()["length"])

    t0 = time.perf_counter()
    with ThreadPoolExecutor(max_workers=clients) as pool:
        list(pool.map(one, bodies))
    wall = time.perf_counter() - t0
    return {
        "p50": pct(latencies, 0.5),
        "p95": pct(latencies, 0.95),
        "rps": len(bodies) / wall,
        "n": len(bodies),
        "segments": statistics.mean(segments),
        "length": statistics.mean(lengths),
    }


def timed(fn: Callable[[], object], repeat: int = 3) -> float:
    """Best of `repeat` wall times of fn(), in ms."""
    best = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, (time.perf_counter() - t0) * 1000)
    return best


def segment_ratio(url: str, tid: int, limit: int = 12) -> dict[str, float]:
    """Stored IIA* segments re-run: pgr_aStar on the visible box against the whole graph."""
    with psycopg.connect(url) as conn:
        rows = conn.execute(
            "SELECT s.from_id, s.target_id, ST_XMin(s.box), ST_YMin(s.box), ST_XMax(s.box),"
            " ST_YMax(s.box) FROM iia.run_segment s JOIN iia.run r ON r.id = s.run_id"
            " WHERE r.terrain_id = %s AND s.kind = 'explore' ORDER BY s.run_id, s.k LIMIT %s",
            (tid, limit),
        ).fetchall()
        db = PlannerDb(conn, tid)
        box_ms, all_ms = [], []
        for f, t, *box in rows:
            box_ms.append(timed(partial(db.astar, f, t, tuple(box))))
            all_ms.append(timed(partial(db.astar, f, t, None)))
    return {
        "box": statistics.median(box_ms),
        "whole": statistics.median(all_ms),
        "ratio": statistics.median(all_ms) / statistics.median(box_ms),
        "n": len(rows),
    }


def astar_vs_networkx(url: str, tid: int, pairs: list[tuple[str, str]]) -> dict[str, float]:
    """A* through pgRouting (certified box, whole-graph fallback) against networkx A* in memory."""
    with psycopg.connect(url) as conn:
        g = graph(conn, tid)
        pos = {
            int(i): (x, y)
            for i, x, y in conn.execute(
                "SELECT id, ST_X(geom), ST_Y(geom) FROM iia.navpoint WHERE terrain_id = %s", (tid,)
            )
        }
        ids: dict[str, int] = dict(
            conn.execute(
                "SELECT ext_id, id FROM iia.navpoint WHERE terrain_id = %s", (tid,)
            ).fetchall()
        )
        db = PlannerDb(conn, tid)
        margin = astar_margin(db.frame.unit_m)
        pg_ms, nx_ms = [], []
        for a, b in pairs:
            s, t = int(ids[a]), int(ids[b])
            pa, pb = db.position(s), db.position(t)
            pg_ms.append(timed(partial(shortest_path, db, s, t, pa, pb, margin)))

            def h(u: int, v: int) -> float:
                return math.dist(pos[u], pos[v])

            nx_ms.append(timed(partial(nx.astar_path, g, s, t, heuristic=h)))
    return {
        "pg": statistics.median(pg_ms),
        "nx": statistics.median(nx_ms),
        "ratio": statistics.median(pg_ms) / statistics.median(nx_ms),
        "n": len(pairs),
    }


GRID_PARAMS = {"fov_deg": 60.0, "goal_weight": 0.5, "max_segments": 60}


def grid_bodies(off: int, n: int) -> list[dict[str, Any]]:
    """The same routes on every grid: 30 × 30 cells diagonally (8485 uu straight) from the same
    local neighbourhood; goal_weight 0.5 keeps the walker near the straight line, so a route
    does not depend on how far the grid extends and the routes are the same on both grids."""
    return [
        {
            "start": f"g{off}_{off}",
            "destination": f"g{off + 30}_{off + 30}",
            "seed": s,
            "params": GRID_PARAMS,
        }
        for s in range(n)
    ]


def main() -> None:
    results: dict[str, Any] = {}
    with fresh_database("iia_bench") as url:
        with psycopg.connect(url) as conn:
            load_osm(conn, "altona", ALTONA)
            conn.commit()
            g10 = insert_grid(conn, "grid10k", 100, 100)
            g100 = insert_grid(conn, "grid100k", 317, 316)
            conn.commit()
            altona = conn.execute("SELECT id FROM iia.terrain WHERE name = 'altona'").fetchone()
            assert altona is not None
            a = conn.execute(
                "SELECT ext_id FROM iia.navpoint WHERE terrain_id = %s ORDER BY ST_X(geom) + ST_Y(geom),"
                " id LIMIT 1",
                (altona[0],),
            ).fetchone()
            b = conn.execute(
                "SELECT n.ext_id FROM iia.navpoint n, iia.navpoint s WHERE n.terrain_id = %s"
                " AND s.ext_id = %s AND s.terrain_id = n.terrain_id"
                " ORDER BY abs(ST_Distance(n.geom, s.geom) - 250), n.id LIMIT 1",
                (altona[0], a[0] if a else None),
            ).fetchone()
            assert a is not None and b is not None
        terrains = {
            "altona": (
                int(altona[0]),
                [{"start": a[0], "destination": b[0], "seed": s} for s in range(16)],
            ),
            "grid10k": (g10.id, grid_bodies(35, 24)),
            "grid100k": (g100.id, grid_bodies(143, 24)),
        }
        with live_service(url, ready="/ready", IIA_POOL_MAX_SIZE="16") as base:
            for name, (_, bodies) in terrains.items():
                http_load(base, name, bodies[:2], 1)  # warm up (component cache, plans)
                results[name] = {c: http_load(base, name, bodies, c) for c in CLIENTS}
        for name, (tid, _) in terrains.items():
            results[name]["segment"] = segment_ratio(url, tid)
        with psycopg.connect(url) as conn:
            alt_ids = [
                r[0]
                for r in conn.execute(
                    "SELECT ext_id FROM iia.navpoint WHERE terrain_id = %s ORDER BY id",
                    (terrains["altona"][0],),
                )
            ]
        pairs: dict[str, list[tuple[str, str]]] = {}
        step = max(1, len(alt_ids) // 21)
        pairs["altona"] = [(alt_ids[i], alt_ids[-1 - i]) for i in range(0, 10 * step, step)]
        for name, n in (("grid10k", 100), ("grid100k", 317)):
            pairs[name] = [
                (f"g{i}_{i // 2}", f"g{n - 1 - i}_{n // 2 + i}") for i in range(0, 50, 5)
            ]
        for name, (tid, _) in terrains.items():
            results[name]["astar"] = astar_vs_networkx(url, tid, pairs[name])
    out = ROOT / "bench" / "out"  # raw numbers, git-ignored
    out.mkdir(exist_ok=True)
    (out / "planner.json").write_text(json.dumps(results, default=str))
    write(results)


def write(results: dict[str, Any]) -> None:
    lines = [
        f"<!-- bench:{MARK} -->",
        "## Planner (bench/bench_planner.py)",
        "",
        f"{dt.date.today().isoformat()}, {os.cpu_count()} cores, "
        f"{round(os.sysconf('SC_PAGE_SIZE') * os.sysconf('SC_PHYS_PAGES') / 2**30)} GiB, "
        f"{platform.platform()}; PostgreSQL 15, pgRouting 3.4; throwaway database; "
        "a real `iia serve` (uvicorn) on 127.0.0.1, httpx clients. Terrains: Altona OSM "
        "(1,719 navpoints, metres), grids of 100 × 100 and 317 × 316 navpoints "
        "(4-neighbour, 200 uu apart). IIA* with the default parameters on Altona (routes ~250 m "
        "straight); on the grids 30 × 30 cells diagonally with fov 60°, goal_weight 0.5, "
        "max_segments 60 (the same routes on both grids: see the mean lengths). Other "
        "engineers' tests and benchmarks may have shared the 2 cores during the run.",
        "",
        "IIA* route latency over HTTP (ms) and throughput:",
        "",
        "| terrain | clients | routes | p50 ms | p95 ms | routes/s | mean segments | mean length |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name in ("altona", "grid10k", "grid100k"):
        for c in CLIENTS:
            r = results[name][c]
            lines.append(
                f"| {name} | {c} | {r['n']} | {r['p50']:.0f} | {r['p95']:.0f} | "
                f"{r['rps']:.2f} | {r['segments']:.1f} | {r['length']:.0f} |"
            )
    scale = results["grid100k"][1]["p50"] / results["grid10k"][1]["p50"]
    lines += [
        "",
        f"IIA* p50 latency, 100k grid / 10k grid, same routes, 1 client: **{scale:.2f}×** "
        "(aim ≤ 2×).",
        "",
        "Segment A* (pgr_aStar) on the visible box against the whole graph, same pairs "
        "(median of stored IIA* segments, best of 3 each):",
        "",
        "| terrain | segments | box ms | whole graph ms | speed-up |",
        "|---|---|---|---|---|",
    ]
    for name in ("altona", "grid10k", "grid100k"):
        s = results[name]["segment"]
        lines.append(
            f"| {name} | {s['n']} | {s['box']:.1f} | {s['whole']:.1f} | **{s['ratio']:.1f}×** |"
        )
    lines += [
        "",
        "A* through pgRouting (certified box, whole-graph fallback; incl. the round trip) "
        "against networkx A* in memory (Euclidean heuristic; graph already built), medians:",
        "",
        "| terrain | pairs | pgRouting ms | networkx ms | pgRouting / networkx |",
        "|---|---|---|---|---|",
    ]
    for name in ("altona", "grid10k", "grid100k"):
        s = results[name]["astar"]
        lines.append(f"| {name} | {s['n']} | {s['pg']:.1f} | {s['nx']:.1f} | {s['ratio']:.2f} |")
    lines.append(f"<!-- /bench:{MARK} -->")
    section = "\n".join(lines)
    path = ROOT / "BENCHMARKS.md"
    text = path.read_text() if path.exists() else "# Benchmarks\n"
    pattern = re.compile(rf"<!-- bench:{MARK} -->.*?<!-- /bench:{MARK} -->", re.S)
    text = (
        pattern.sub(lambda _: section, text)
        if pattern.search(text)
        else (text.rstrip() + "\n\n" + section + "\n")
    )
    path.write_text(text)
    print(section)


if __name__ == "__main__":
    main()
