"""Fuzz the whole HTTP API: schemathesis from its OpenAPI schema, then the hand-written
hostile classes of issue 19 (tests/support/hostile.py), then slow readers.

Every operation of the schema gets `--per-operation` generated requests (positive and
negative data: wrong types, out-of-range numbers, huge strings, odd headers). Then every
hostile case (deep JSON, huge numbers, many keys, non-ASCII and raw-byte headers, malformed
bodies, URLs that are not UTF-8, cost parameters at their limits) `--hostile-scale` times,
and `--slow-readers` exports that are never read while normal requests go on. Checks per
response: no 5xx other than 503, and every 4xx carries the service's error body
`{"error": {"code", "message"}}` with a non-empty message. At the end the same service must
be ready and plan a route: it never needs a restart. Time per request (by class, against
the baseline of a plain GET in the same run) and the service's peak RSS are recorded.

The run is against a live `iia serve` on 127.0.0.1 (with an API key, so the write routes'
key check is exercised) and a throwaway database with a small grid terrain; `--write`
records the numbers in BENCHMARKS.md section `fuzz_api`.

    .venv/bin/python bench/fuzz_api.py --per-operation 200 --hostile-scale 2 --write
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import httpx

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from tests.support.fuzz import (
    API_KEY,
    FuzzResult,
    fuzz,
    run_hostile,
    run_slow_readers,
    seed_database,
    still_serving,
)

SECTION = "fuzz_api"


def _rss_mib(pid: int) -> tuple[float, float]:
    """(current, peak) resident memory of process `pid` in MiB."""
    fields = dict(
        line.split(":", 1) for line in Path(f"/proc/{pid}/status").read_text().splitlines()
    )
    return (int(fields["VmRSS"].split()[0]) / 1024, int(fields["VmHWM"].split()[0]) / 1024)


def _baseline(base: str, n: int = 50) -> float:
    """Median seconds of a plain GET /terrains, the yardstick of the per-class times."""
    with httpx.Client(base_url=base, timeout=30) as client:
        times = [client.get("/terrains").elapsed.total_seconds() for _ in range(n)]
    return statistics.median(times)


def main() -> None:
    from bench.benchlib import machine
    from tests.support.database import fresh_database
    from tests.support.service import spawn_service, stop_service

    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--per-operation", type=int, default=120)
    ap.add_argument("--hostile-scale", type=int, default=1)
    ap.add_argument("--slow-readers", type=int, default=24)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--write", action="store_true", help="record in BENCHMARKS.md")
    args = ap.parse_args()
    t0 = time.perf_counter()
    with fresh_database("iia_bench") as url:
        seed_database(url)
        proc, base = spawn_service(url, ready="/ready", IIA_API_KEY=API_KEY)
        try:
            with httpx.Client(base_url=base, timeout=60, headers={"X-API-Key": API_KEY}) as c:
                c.post("/runs/1/follow", json={"dt_ms": 20})  # run 1 gets observations
            rss = {"start": _rss_mib(proc.pid)[0]}
            baseline = _baseline(base)
            with httpx.Client(base_url=base, timeout=120) as client:
                doc = client.get("/openapi.json").json()
                result = fuzz(doc, client, args.per_operation, seed=args.seed)
            rss["after generated"] = _rss_mib(proc.pid)[0]
            run_hostile(base, result, scale=args.hostile_scale)
            rss["after hostile"] = _rss_mib(proc.pid)[0]
            run_slow_readers(base, result, readers=args.slow_readers)
            problem = still_serving(base)
            rss["end"], peak = _rss_mib(proc.pid)
            restarts = 0 if proc.poll() is None else 1
        finally:
            stop_service(proc)
    seconds = time.perf_counter() - t0
    _print_and_write(args, result, baseline, rss, peak, problem, restarts, seconds, machine())
    sys.exit(1 if result.failures or problem or result.server_errors else 0)


def _print_and_write(args: Any, result: FuzzResult, baseline: float, rss: dict[str, float],
                     peak: float, problem: str | None, restarts: int, seconds: float,
                     machine: str) -> None:  # fmt: skip
    from bench.benchlib import write_section

    statuses = ", ".join(f"{s}: {n}" for s, n in sorted(result.statuses.items()))
    print(f"{result.requests} requests ({len(result.per_operation)} operations) in "
          f"{seconds:.0f} s; statuses {statuses}; retried {result.retried}; "
          f"still serving: {problem or 'yes'}")  # fmt: skip
    for f in result.failures:
        print("FAIL", f)
    rows = []
    for kind, times in result.seconds.items():
        ms = sorted(t * 1000 for t in times)
        rows.append(f"| {kind} | {len(ms)} | {statistics.median(ms):.1f} | "
                    f"{ms[int(0.99 * (len(ms) - 1))]:.0f} | {ms[-1]:.0f} | "
                    f"{ms[-1] / 1000 / baseline:,.0f}× |")  # fmt: skip
    if not args.write:
        print("\n".join(rows))
        return
    write_section(
        SECTION,
        [
            "## API fuzzing (schemathesis + hostile classes, `bench/fuzz_api.py`)",
            "",
            f"Machine: {machine}. Live `iia serve` (API key set) on 127.0.0.1, throwaway"
            " database, default limits (docs/reliability.md).",
            "",
            f"- requests: {result.requests}: {args.per_operation} generated per operation over"
            f" {len(result.per_operation)} operations (positive + negative), the hand-written"
            f" hostile classes × {args.hostile_scale}, {args.slow_readers} slow readers",
            f"- statuses: {statuses}",
            f"- 5xx other than 503: {result.server_errors}; 4xx/503 without an error body:"
            f" {sum(1 for f in result.failures if 'without' in f)}; other failures:"
            f" {sum(1 for f in result.failures if 'without' not in f)}",
            f"- the service afterwards: {problem or 'ready, plans a route'}; restarts: {restarts}",
            "- service RSS (MiB): "
            + ", ".join(f"{k} {v:.0f}" for k, v in rss.items())
            + f"; peak {peak:.0f}",
            f"- transport errors retried once (then answered): {result.retried}",
            f"- wall time: {seconds:.0f} s",
            "",
            f"Time per request by class (ms; baseline: median GET /terrains in the same run,"
            f" {baseline * 1000:.1f} ms):",
            "",
            "| class | requests | p50 | p99 | max | max / baseline |",
            "|---|---|---|---|---|---|",
            *rows,
        ],
    )


if __name__ == "__main__":
    main()
