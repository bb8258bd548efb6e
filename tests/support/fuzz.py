"""The API fuzzer shared by tests/test_fuzz_api.py and bench/fuzz_api.py: schemathesis
requests from the OpenAPI schema, the hand-written hostile classes (tests/support/hostile.py)
and slow readers, each answer judged (no 5xx other than 503, every 4xx with the service's
error body), and `seed_database`, the small grid terrain they run against."""

from __future__ import annotations

import json
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import httpx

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
    from tests.support.terrains import insert_terrain

    with psycopg.connect(url) as conn:
        tid, _ = insert_terrain(conn, name, unit_m=1.0, source="fuzz")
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
    """Send every hand-written hostile case (tests/support/hostile.py) and judge the answers."""
    from tests.support.hostile import hostile_cases, send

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
    from tests.support.hostile import slow_readers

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
