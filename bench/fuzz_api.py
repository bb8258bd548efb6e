"""Fuzz the whole HTTP API from its OpenAPI schema (schemathesis + hypothesis).

Every operation of the schema gets `--per-operation` generated requests (positive and
negative data: wrong types, out-of-range numbers, huge strings, odd headers). Checks per
response: no 5xx, and every 4xx carries the service's error body
`{"error": {"code", "message"}}` with a non-empty message. The run is against a live
uvicorn on 127.0.0.1 with a throwaway database (a small grid terrain is seeded so routes
and runs exist); `--write` records the numbers in docs/reliability.md's table source,
BENCHMARKS.md section `fuzz_api`.

    .venv/bin/python bench/fuzz_api.py --per-operation 120 --write
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench.benchlib import live_service

SECTION = "fuzz_api"


@dataclass
class FuzzResult:
    """Counts of a fuzz run and the first few offending requests."""

    requests: int = 0
    statuses: Counter[int] = field(default_factory=Counter)
    failures: list[str] = field(default_factory=list)
    per_operation: dict[str, int] = field(default_factory=dict)
    retried: int = 0

    @property
    def server_errors(self) -> int:
        return sum(n for s, n in self.statuses.items() if s >= 500)


def check_response(resp: httpx.Response) -> str | None:
    """Why a response breaks the rules (a 5xx; a 4xx without a readable error body), or None."""
    if resp.status_code >= 500:
        return f"{resp.status_code}: {resp.text[:300]}"
    if 400 <= resp.status_code < 500:
        try:
            err = resp.json()["error"]
            ok = isinstance(err["code"], str) and isinstance(err["message"], str)
            ok = ok and bool(err["message"].strip())
        except (ValueError, KeyError, TypeError):
            ok = False
        if not ok:
            return f"{resp.status_code} without an error body: {resp.text[:300]}"
    return None


def _request(client: httpx.Client, kwargs: dict[str, Any]) -> httpx.Response:
    """Send schemathesis' requests-style kwargs through httpx."""
    headers = {k: v for k, v in (kwargs.get("headers") or {}).items() if v is not None}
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
    from schemathesis.core.result import Err

    schema = schemathesis.openapi.from_dict(schema_doc)
    result = FuzzResult()
    for item in schema.get_all_operations():
        if isinstance(item, Err):
            raise item.err()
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
        result.requests += 1
        result.statuses[resp.status_code] += 1
        if on_request is not None:
            on_request(label, resp)
        if (why := check_response(resp)) is not None and len(result.failures) < 20:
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


def main() -> None:
    from bench.benchlib import machine, throwaway_database, write_section

    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--per-operation", type=int, default=120)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--write", action="store_true", help="record in BENCHMARKS.md")
    args = ap.parse_args()
    t0 = time.perf_counter()
    with throwaway_database() as url:
        seed_database(url)
        with live_service(url) as base, httpx.Client(base_url=base, timeout=60) as client:
            doc = client.get("/openapi.json").json()
            result = fuzz(doc, client, args.per_operation, seed=args.seed)
    seconds = time.perf_counter() - t0
    statuses = ", ".join(f"{s}: {n}" for s, n in sorted(result.statuses.items()))
    print(f"{result.requests} requests over {len(result.per_operation)} operations "
          f"in {seconds:.0f} s; statuses {statuses}; retried {result.retried}")  # fmt: skip
    for f in result.failures:
        print("FAIL", f)
    if args.write:
        write_section(
            SECTION,
            [
                "## API fuzzing (schemathesis, `bench/fuzz_api.py`)",
                "",
                f"Machine: {machine()}. Live uvicorn on 127.0.0.1, throwaway database.",
                "",
                f"- requests: {result.requests} over {len(result.per_operation)} operations "
                f"({args.per_operation} generated cases per operation, positive + negative)",
                f"- statuses: {statuses}",
                f"- 5xx: {result.server_errors}; 4xx without an error body: "
                f"{sum(1 for f in result.failures if 'without' in f)}",
                f"- transport errors retried once (then answered): {result.retried}",
                f"- wall time: {seconds:.0f} s",
            ],
        )
    sys.exit(1 if result.failures else 0)


if __name__ == "__main__":
    main()
