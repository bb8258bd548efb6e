"""Bounded load test: 32 concurrent clients request IIA* routes while observation logs are
bulk-loaded, for 60 s, against `iia serve` on 127.0.0.1 with a throwaway database.

Reports requests, errors (anything but 201), 503s, p50/p95/p99 latency, routes/s, and the
same latencies of a single client before the load (the baseline; the ratio is the cost of
32-way concurrency plus the bulk load on 2 cores). Stops by itself.

    .venv/bin/python bench/bench_load.py --seconds 60 --clients 32 --write
"""

from __future__ import annotations

import argparse
import asyncio
import io
import statistics
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import httpx

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench.benchlib import machine, write_section
from tests.support.database import fresh_database
from tests.support.service import live_service

SECTION = "load"
GRID = 30  # 30 × 30 grid terrain, 10 units apart


def seed(url: str) -> None:
    import psycopg

    with psycopg.connect(url) as conn:
        tid = conn.execute(
            "INSERT INTO iia.terrain (name, unit_m, walk_speed, source)"
            " VALUES ('load', 0.01905, 440, 'bench') RETURNING id"
        ).fetchone()[0]  # type: ignore[index]
        conn.execute(
            "INSERT INTO iia.navpoint (terrain_id, ext_id, geom) SELECT %s, 'g' || i || '_' || j,"
            " ST_MakePoint(i * 200, j * 200, 0)"
            " FROM generate_series(0, %s) i, generate_series(0, %s) j",
            (tid, GRID - 1, GRID - 1),
        )
        conn.execute(
            "INSERT INTO iia.reachspec (terrain_id, source, target, length, geom)"
            " SELECT %s, a.id, b.id, 200, ST_MakeLine(a.geom, b.geom) FROM iia.navpoint a"
            " JOIN iia.navpoint b ON b.terrain_id = a.terrain_id AND a.id < b.id"
            " AND ST_DWithin(a.geom, b.geom, 201) WHERE a.terrain_id = %s",
            (tid, tid),
        )


def _pct(xs: list[float], q: float) -> float:
    if not xs:
        return float("nan")
    s = sorted(xs)
    return s[min(len(s) - 1, int(q * len(s)))]


@dataclass
class Drive:
    """What `drive` saw: per-request latencies (ms), status counts, errors, wall time (s)."""

    latencies: list[float]
    statuses: dict[int, int]
    errors: list[str]
    wall: float


async def drive(base: str, clients: int, seconds: float) -> Drive:
    latencies: list[float] = []
    statuses: dict[int, int] = {}
    errors: list[str] = []
    stop = time.monotonic() + seconds
    limits = httpx.Limits(max_connections=clients, max_keepalive_connections=clients)

    async def client_loop(k: int, client: httpx.AsyncClient) -> None:
        i = 0
        while time.monotonic() < stop:
            i += 1
            a, b = (k * 7 + i) % GRID, (k * 13 + i * 5) % GRID
            body = {
                "start": f"g0_{a}",
                "destination": f"g{GRID - 1}_{b}",
                "seed": k * 100_000 + i,
            }
            t0 = time.perf_counter()
            try:
                resp = await client.post("/terrains/load/routes", json=body)
                code = resp.status_code
            except httpx.HTTPError as exc:
                code = 0
                errors.append(repr(exc))
            latencies.append((time.perf_counter() - t0) * 1000)
            statuses[code] = statuses.get(code, 0) + 1
            if code != 201 and len(errors) < 10:
                errors.append(f"{code}")

    async with httpx.AsyncClient(base_url=base, timeout=60, limits=limits) as client:
        t0 = time.monotonic()
        await asyncio.gather(*(client_loop(k, client) for k in range(clients)))
        wall = time.monotonic() - t0
    return Drive(latencies, statuses, errors, wall)


def bulk_loader(url: str, stop: threading.Event, out: dict[str, int]) -> None:
    """Load observation logs (1 run of 20,000 samples each) until told to stop."""
    from loaders.observation_batches import load_rows
    from loaders.observation_formats import csv_rows
    from loaders.observations import RunMeta
    from service.db import connect
    from service.settings import Settings

    settings = Settings(database_url=url)  # type: ignore[arg-type]
    k = 0
    with connect(settings) as conn:
        tid = conn.execute("SELECT id FROM iia.terrain WHERE name = 'load'").fetchone()[0]  # type: ignore[index]
        conn.rollback()
        while not stop.is_set():
            k += 1
            lines = ["timestamp_ms,x,y,z,vx,vy"]
            lines += [f"{i * 250},{i % 5800},{k},0,440,0" for i in range(20_000)]
            data = ("\n".join(lines) + "\n").encode()
            res = load_rows(conn, tid, 0, f"log{k}.csv", csv_rows(io.BytesIO(data), f"log{k}"),
                            RunMeta("H1"), ext_key=f"log{k}")  # fmt: skip
            out["runs"] = out.get("runs", 0) + res.count("loaded")
            out["observations"] = out.get("observations", 0) + res.observations


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=60)
    ap.add_argument("--clients", type=int, default=32)
    ap.add_argument("--write", action="store_true")
    args = ap.parse_args()
    with fresh_database("iia_bench") as url:
        seed(url)
        env = {"IIA_POOL_MAX_SIZE": "16", "IIA_POOL_TIMEOUT_S": "10"}
        with live_service(url, **env) as base:
            baseline = asyncio.run(drive(base, 1, 10))
            stop = threading.Event()
            loaded: dict[str, int] = {}
            loader = threading.Thread(target=bulk_loader, args=(url, stop, loaded))
            loader.start()
            loaded_t0 = time.monotonic()
            try:
                res = asyncio.run(drive(base, args.clients, args.seconds))
            finally:
                stop.set()
                loader.join()
            load_wall = time.monotonic() - loaded_t0
    lat, base_lat, statuses = res.latencies, baseline.latencies, res.statuses
    n = len(lat)
    bad = n - statuses.get(201, 0)
    p = {q: _pct(lat, q) for q in (0.5, 0.95, 0.99)}
    b = {q: _pct(base_lat, q) for q in (0.5, 0.95, 0.99)}
    rate = n / res.wall
    base_rate = len(base_lat) / baseline.wall
    summary = [
        "## Load (`bench/bench_load.py`)",
        "",
        f"Machine: {machine()}. `iia serve` (uvicorn, pool 16) on 127.0.0.1, throwaway "
        f"database, {GRID}×{GRID} grid terrain (8-neighbour), IIA* routes between random "
        "opposite-edge navpoints with fresh seeds.",
        "",
        "| run | clients | s | routes | errors (non-201) | 503 | routes/s | p50 ms | p95 ms |"
        " p99 ms |",
        "|---|---|---|---|---|---|---|---|---|---|",
        f"| baseline (no bulk load) | 1 | {baseline.wall:.0f} | {len(base_lat)} | "
        f"{len(base_lat) - baseline.statuses.get(201, 0)} | 0 | {base_rate:.1f} | "
        f"{b[0.5]:.0f} | {b[0.95]:.0f} | {b[0.99]:.0f} |",
        f"| load + bulk observation load | {args.clients} | {res.wall:.0f} | {n} | {bad} | "
        f"{statuses.get(503, 0)} | {rate:.1f} | {p[0.5]:.0f} | {p[0.95]:.0f} | {p[0.99]:.0f} |",
        "",
        f"During the run the bulk loader stored {loaded.get('runs', 0)} runs / "
        f"{loaded.get('observations', 0)} observations ({load_wall:.0f} s). Throughput ratio "
        f"({args.clients} clients / 1 client): {rate / base_rate:.2f}; p50 ratio "
        f"{p[0.5] / b[0.5]:.1f} (2 cores shared by the service, the database and the loader).",
    ]
    print("\n".join(summary))
    print("statuses", statuses, "errors", res.errors[:5], "median", statistics.median(lat))
    if args.write:
        write_section(SECTION, summary)
    sys.exit(1 if bad else 0)


if __name__ == "__main__":
    main()
