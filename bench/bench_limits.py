"""Time and memory of the most expensive request each limit allows (docs/reliability.md).

Against a live `iia serve` with default settings on a throwaway database (a 40×40 grid, a
planned run followed at dt 250 ms, and a run of `--samples` observations), each request is
sent at the edge of its limit and compared with a plain request of its kind in the same run
(the ratio): the largest JSON body with the most keys the guard allows, the deepest allowed
body, a body one key too many, a route with td = rl = 1, inc = 0 and max_segments 1000
(bounded by the route deadline), a follow at the sample cap, the export of the big run, and
that export opened by `--slow` clients that never read while plain requests are timed. The
service's RSS is read from /proc before and after each. `--write` records BENCHMARKS.md
section `limits`.

    .venv/bin/python bench/bench_limits.py --write
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import httpx
import psycopg

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench.benchlib import machine
from tests.support.database import fresh_database
from tests.support.service import spawn_service, stop_service

SECTION = "limits"
GRID = 40


def seed(url: str, samples: int) -> int:
    """The grid terrain `lim` with route configuration c1; a run of `samples` observations."""
    with psycopg.connect(url) as conn:
        tid = conn.execute("INSERT INTO iia.terrain (name, unit_m, walk_speed, source)"
                           " VALUES ('lim', 1, 1.4, 'bench') RETURNING id").fetchone()[0]  # type: ignore[index]  # fmt: skip
        conn.execute(
            "INSERT INTO iia.navpoint (terrain_id, ext_id, geom) SELECT %s, 'g' || i || '_' || j,"
            " ST_MakePoint(i * 10, j * 10, 0) FROM generate_series(0, %s) i, generate_series(0, %s) j",
            (tid, GRID - 1, GRID - 1),
        )
        conn.execute(
            "INSERT INTO iia.reachspec (terrain_id, source, target, length, geom)"
            " SELECT %s, a.id, b.id, 10, ST_MakeLine(a.geom, b.geom) FROM iia.navpoint a"
            " JOIN iia.navpoint b ON b.terrain_id = a.terrain_id"
            " AND ST_3DDistance(a.geom, b.geom) = 10 WHERE a.terrain_id = %s",
            (tid, tid),
        )
        conn.execute(
            "INSERT INTO iia.route_config (terrain_id, name, start_id, dest_id)"
            " SELECT %s, 'c1', a.id, b.id FROM iia.navpoint a, iia.navpoint b"
            " WHERE a.ext_id = 'g0_0' AND b.ext_id = %s AND a.terrain_id = %s AND b.terrain_id = %s",
            (tid, f"g{GRID - 1}_{GRID - 1}", tid, tid),
        )
        run = conn.execute("INSERT INTO iia.run (terrain_id, category, source)"
                           " VALUES (%s, 'H1', 'human') RETURNING id", (tid,)).fetchone()[0]  # type: ignore[index]  # fmt: skip
        conn.execute(
            "INSERT INTO iia.observation (run_id, seq, t_ms, geom, vx, vy) SELECT %s, i, i * 100,"
            " ST_MakePoint(i * 0.1, 0, 0), 1, 0 FROM generate_series(0, %s - 1) i",
            (run, samples),
        )
    return int(run)


def rss_mib(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return 0.0


def timed(pid: int, send: Any) -> tuple[int, float, float, int]:
    """(status, seconds, RSS growth in MiB, response bytes) of one request."""
    before = rss_mib(pid)
    t0 = time.perf_counter()
    resp = send()
    seconds = time.perf_counter() - t0
    return resp.status_code, seconds, rss_mib(pid) - before, len(resp.content)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--samples", type=int, default=1_500_000)
    ap.add_argument("--slow", type=int, default=24)
    ap.add_argument("--write", action="store_true")
    args = ap.parse_args()
    from tests.support.hostile import slow_readers

    rows: list[tuple[str, str, int, float, float, int]] = []
    with fresh_database("iia_bench") as url:
        big = seed(url, args.samples)
        proc, base = spawn_service(url, ready="/ready")
        try:
            with httpx.Client(base_url=base, timeout=600) as c:
                route = "/terrains/lim/routes"

                def post(path: str, doc: Any) -> Any:
                    return lambda: c.post(path, content=json.dumps(doc).encode(),
                                          headers={"Content-Type": "application/json"})  # fmt: skip

                plain = c.post(route, json={"config": "c1", "seed": 1}).json()  # also warms up
                c.post(route, json={"config": "c1", "seed": 1})
                cases: list[tuple[str, str, Any]] = [
                    ("route", "plain (defaults)", post(route, {"config": "c1", "seed": 2})),
                    ("route", "td 1, rl 10, inc 0, max_segments 1000: one step a segment",
                     post(route, {"config": "c1", "seed": 3, "params":
                                  {"td": 1, "rl": 10, "inc": 0, "max_segments": 1000}})),
                    ("JSON body", "plain route body", post(route, {"config": "c1", "seed": 4})),
                    ("JSON body", "1 MiB, 1000 keys in params (the most allowed)",
                     post(route, {"config": "c1", "params": {f"k{i:04d}" + "x" * 1000: 1
                                                            for i in range(1000)}})),
                    ("JSON body", "1001 keys (refused early)",
                     post(route, {"config": "c1", "params": {f"k{i}": 1 for i in range(1001)}})),
                    ("JSON body", "a fit 16 levels deep (the deepest allowed)",
                     lambda: c.put("/profiles/deep", content=b'{"params": {}, "fit": '
                                   + b'{"a": ' * 15 + b"1" + b"}" * 15 + b"}",
                                   headers={"Content-Type": "application/json"})),
                    ("follow", "plain (dt 250 ms)",
                     post(f"/runs/{plain['run_id']}/follow", {"dt_ms": 250})),
                ]  # fmt: skip
                length = plain["length"]
                dt_cap = int(length / 1.4 * 1000 / 99_998) + 1
                cases.append(("follow", f"at the sample cap (dt {dt_cap} ms)",
                              post(f"/runs/{plain['run_id']}/follow", {"dt_ms": dt_cap})))  # fmt: skip
                cases.append(("export", f"{args.samples:,} samples, CSV",
                              lambda: c.get(f"/runs/{big}/observations")))  # fmt: skip
                for kind, what, send in cases:
                    rows.append((kind, what, *timed(proc.pid, send)))
                alone = [c.get("/terrains").elapsed.total_seconds() for _ in range(20)]
                socks = slow_readers(base, f"/runs/{big}/observations", args.slow, 2.0)
                try:
                    during = [c.get("/terrains").elapsed.total_seconds() for _ in range(20)]
                    status = c.get("/ready").status_code
                finally:
                    for s in socks:
                        s.close()
                peak = rss_mib(proc.pid)
        finally:
            stop_service(proc)
    _report(args, rows, alone, during, status, peak)


def _report(args: Any, rows: list[tuple[str, str, int, float, float, int]], alone: list[float],
            during: list[float], ready: int, peak: float) -> None:  # fmt: skip
    from statistics import median

    base: dict[str, float] = {}
    lines = ["| request | what | status | seconds | vs plain | RSS growth MiB | answer bytes |",
             "|---|---|---|---|---|---|---|"]  # fmt: skip
    for kind, what, status, seconds, grew, size in rows:
        base.setdefault(kind, seconds)
        lines.append(f"| {kind} | {what} | {status} | {seconds:.3f} | "
                     f"{seconds / base[kind]:.1f}× | {grew:+.0f} | {size:,} |")  # fmt: skip
    slow = (f"GET /terrains with {args.slow} slow readers holding the export open: median "
            f"{median(during) * 1000:.1f} ms vs {median(alone) * 1000:.1f} ms alone "
            f"({median(during) / median(alone):.1f}×); /ready {ready}; service RSS at the end "
            f"{peak:.0f} MiB")  # fmt: skip
    print("\n".join(lines))
    print(slow)
    if args.write:
        from bench.benchlib import write_section

        write_section(SECTION, [
            "## Request cost at the limits (`bench/bench_limits.py`)", "",
            f"Machine: {machine()}. Live `iia serve` with the default limits, a {GRID}×{GRID}"
            " grid; each row against the plain request of its kind in the same run.", "",
            *lines, "", slow,
        ])  # fmt: skip


if __name__ == "__main__":
    main()
