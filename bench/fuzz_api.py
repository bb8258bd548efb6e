"""Fuzz the whole HTTP API: schemathesis from its OpenAPI schema, then the hand-written
hostile classes of issue 19 (bench/hostile.py), then slow readers.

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
import json
import statistics
import sys
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))


SECTION = "fuzz_api"
#: The API key of the fuzzed service; generated requests carry it unless they set their own.
API_KEY = "fuzz-key"


@dataclass
class FuzzResult:
    """Counts of a fuzz run and the first few offending requests."""

    requests: int = 0
    statuses: Counter[int] = field(default_factory=Counter)
    failures: list[str] = field(default_factory=list)
    per_operation: dict[str, int] = field(default_factory=dict)
    retried: int = 0

    seconds: dict[str, list[float]] = field(default_factory=dict)

    @property
    def server_errors(self) -> int:
        """5xx other than 503 (503 is the service saying 'not now', with Retry-After)."""
        return sum(n for s, n in self.statuses.items() if s >= 500 and s != 503)

    def record(self, kind: str, status: int, seconds: float, why: str | None) -> None:
        self.requests += 1
        self.statuses[status] += 1
        self.seconds.setdefault(kind, []).append(seconds)
        if why is not None and len(self.failures) < 40:
            self.failures.append(f"{kind}: {why}")


def check_status_body(status: int, body: bytes) -> str | None:
    """Why an answer breaks the rules (a 5xx other than 503; a 4xx or 503 without a readable
    error body), or None."""
    if status >= 500 and status != 503:
        return f"{status}: {body[:300]!r}"
    if 400 <= status < 500 or status == 503:
        try:
            err = json.loads(body)["error"]
            ok = isinstance(err["code"], str) and isinstance(err["message"], str)
            ok = ok and bool(err["message"].strip())
        except (ValueError, KeyError, TypeError):
            ok = False
        if not ok:
            return f"{status} without an error body: {body[:300]!r}"
    return None


def check_response(resp: httpx.Response) -> str | None:
    """`check_status_body` of an httpx response."""
    return check_status_body(resp.status_code, resp.content)


def _request(client: httpx.Client, kwargs: dict[str, Any]) -> httpx.Response:
    """Send schemathesis' requests-style kwargs through httpx."""
    headers = {k: v for k, v in (kwargs.get("headers") or {}).items() if v is not None}
    if not any(k.lower() == "x-api-key" for k in headers):
        headers["X-API-Key"] = API_KEY
    content: Any = None
    if "json" in kwargs and kwargs["json"] is not None:
        content = json.dumps(kwargs["json"], allow_nan=True).encode()
        headers.setdefault("Content-Type", "application/json")
    elif kwargs.get("data") is not None:
        data = kwargs["data"]
        content = data.encode("utf-8", "surrogatepass") if isinstance(data, str) else data
    return client.request(
        kwargs["method"],
        kwargs["url"],
        params=kwargs.get("params"),
        headers=headers,
        content=content,
    )


def fuzz(
    schema_doc: dict[str, Any],
    client: httpx.Client,
    per_operation: int,
    *,
    seed: int = 0,
    on_request: Callable[[str, httpx.Response], None] | None = None,
) -> FuzzResult:
    """Generate `per_operation` requests for every operation of the OpenAPI document."""
    import schemathesis

    schema = schemathesis.openapi.from_dict(schema_doc)
    result = FuzzResult()
    from schemathesis.core.result import Ok

    for item in schema.get_all_operations():
        if not isinstance(item, Ok):
            raise RuntimeError(f"the schema has an operation schemathesis cannot read: {item!r}")
        op = item.ok()
        before = result.requests
        _fuzz_operation(op, client, per_operation, seed, result, on_request)
        result.per_operation[f"{op.method.upper()} {op.path}"] = result.requests - before
    return result


def _fuzz_operation(
    op: Any,
    client: httpx.Client,
    per_operation: int,
    seed: int,
    result: FuzzResult,
    on_request: Callable[[str, httpx.Response], None] | None,
) -> None:
    import hypothesis
    from hypothesis import HealthCheck, Phase, given
    from schemathesis.generation import GenerationMode

    label = f"{op.method.upper()} {op.path}"
    strategy = op.as_strategy(generation_mode=GenerationMode.POSITIVE) | op.as_strategy(
        generation_mode=GenerationMode.NEGATIVE
    )

    @hypothesis.settings(
        max_examples=per_operation,
        phases=[Phase.generate],
        database=None,
        deadline=None,
        suppress_health_check=list(HealthCheck),
    )
    @hypothesis.seed(seed)
    @given(case=strategy)
    def run(case: Any) -> None:
        kwargs = case.as_transport_kwargs(base_url=str(client.base_url).rstrip("/"))
        try:
            try:
                resp = _request(client, kwargs)
            except httpx.TransportError:
                # A kept-alive connection the server had closed: counted, then sent again once.
                result.retried += 1
                resp = _request(client, kwargs)
        except (httpx.InvalidURL, UnicodeEncodeError, ValueError):
            return  # the client itself cannot send it (e.g. a NUL in a header)
        except httpx.TransportError as exc:
            result.requests += 1
            result.statuses[0] += 1
            if len(result.failures) < 20:
                shown = {k: v for k, v in kwargs.items() if k != "json"}
                result.failures.append(f"{label}: no response ({exc!r}) to {str(shown)[:400]}")
            return
        why = check_response(resp)
        elapsed = resp.elapsed.total_seconds() if resp.is_closed else 0.0
        result.record("generated", resp.status_code, elapsed, None)
        if on_request is not None:
            on_request(label, resp)
        if why is not None and len(result.failures) < 40:
            result.failures.append(f"{label} {kwargs.get('params')}: {why}")

    run()


def seed_database(url: str, name: str = "grid") -> None:
    """A small grid terrain with a route configuration and one stored run."""
    import psycopg
    from fastapi.testclient import TestClient

    from service.app import create_app
    from service.settings import Settings

    with psycopg.connect(url) as conn:
        tid = conn.execute(
            "INSERT INTO iia.terrain (name, unit_m, walk_speed, source)"
            " VALUES (%s, 1, 1.4, 'fuzz') RETURNING id",
            (name,),
        ).fetchone()[0]  # type: ignore[index]
        conn.execute(
            "INSERT INTO iia.navpoint (terrain_id, ext_id, geom)"
            " SELECT %s, 'g' || i || '_' || j, ST_MakePoint(i * 10, j * 10, 0)"
            " FROM generate_series(0, 9) i, generate_series(0, 9) j",
            (tid,),
        )
        conn.execute(
            "INSERT INTO iia.reachspec (terrain_id, source, target, length, geom)"
            " SELECT %s, a.id, b.id, ST_3DDistance(a.geom, b.geom), ST_MakeLine(a.geom, b.geom)"
            " FROM iia.navpoint a JOIN iia.navpoint b ON a.terrain_id = b.terrain_id"
            " AND ST_3DDistance(a.geom, b.geom) = 10 WHERE a.terrain_id = %s",
            (tid, tid),
        )
        conn.execute(
            "INSERT INTO iia.route_config (terrain_id, name, start_id, dest_id)"
            " SELECT %s, 'c1', a.id, b.id FROM iia.navpoint a, iia.navpoint b"
            " WHERE a.terrain_id = %s AND b.terrain_id = %s AND a.ext_id = 'g0_0'"
            " AND b.ext_id = 'g9_9'",
            (tid, tid, tid),
        )
    with TestClient(create_app(Settings(database_url=url))) as client:  # type: ignore[arg-type]
        resp = client.post(f"/terrains/{name}/routes", json={"config": "c1", "seed": 1})
        assert resp.status_code == 201, resp.text


def run_hostile(base: str, result: FuzzResult, *, scale: int = 1, key: str | None = API_KEY,
                terrain: str = "grid", run_id: int = 1) -> None:  # fmt: skip
    """Send every hand-written hostile case (bench/hostile.py) and judge the answers."""
    from bench.hostile import hostile_cases, send

    raw_key = key.encode() if key is not None else None
    for case in hostile_cases(scale):
        try:
            status, body, seconds = send(base, case, terrain, run_id, raw_key)
        except OSError as exc:
            result.record(case.kind, 0, 0.0, f"{case.method} {case.path[:80]}: no answer ({exc})")
            continue
        why = check_status_body(status, body)
        result.record(case.kind, status, seconds,
                      None if why is None else f"{case.method} {case.path[:80]}: {why}")  # fmt: skip


def run_slow_readers(base: str, result: FuzzResult, *, readers: int, run_id: int = 1,
                     hold_s: float = 3.0) -> None:  # fmt: skip
    """`readers` exports left unread while normal requests must still be answered."""
    from bench.hostile import slow_readers

    socks = slow_readers(base, f"/runs/{run_id}/observations?format=ndjson", readers, hold_s)
    try:
        with httpx.Client(base_url=base, timeout=30) as client:
            for path in ("/terrains", "/ready", f"/runs/{run_id}", "/profiles") * 5:
                resp = client.get(path)
                why = None if resp.status_code == 200 else f"GET {path}: {resp.status_code}"
                result.record("slow readers", resp.status_code,
                              resp.elapsed.total_seconds(), why)  # fmt: skip
    finally:
        for s in socks:
            s.close()


def still_serving(base: str) -> str | None:
    """None when the service is ready and plans a route; else what is wrong."""
    with httpx.Client(base_url=base, timeout=60, headers={"X-API-Key": API_KEY}) as client:
        ready = client.get("/ready")
        if ready.status_code != 200:
            return f"/ready {ready.status_code}: {ready.text[:200]}"
        route = client.post("/terrains/grid/routes", json={"config": "c1", "seed": 11})
        if route.status_code != 201:
            return f"a route {route.status_code}: {route.text[:200]}"
    return None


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
    from bench.benchlib import machine, spawn_service, stop_service, throwaway_database

    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--per-operation", type=int, default=120)
    ap.add_argument("--hostile-scale", type=int, default=1)
    ap.add_argument("--slow-readers", type=int, default=24)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--write", action="store_true", help="record in BENCHMARKS.md")
    args = ap.parse_args()
    t0 = time.perf_counter()
    with throwaway_database() as url:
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
