"""Smoke fuzz of the whole API: schemathesis, and every hand-written hostile case of issue
19 (tests/support/hostile.py) with slow readers against a live server. The ≥ 5,000-request run is
`bench/fuzz_api.py`; here the sizes are IIA_FUZZ_PER_OPERATION (default 12) and one pass
of the hostile classes."""

from __future__ import annotations

import os

import pytest
from fastapi.testclient import TestClient

from service.app import create_app
from service.settings import Settings
from tests.support.database import fresh_database
from tests.support.fuzz import (
    API_KEY,
    FuzzResult,
    check_response,
    check_status_body,
    fuzz,
    run_hostile,
    run_slow_readers,
    seed_database,
    still_serving,
)
from tests.support.reliability import serve_in_thread

PER_OPERATION = int(os.environ.get("IIA_FUZZ_PER_OPERATION", "12"))  # × 22 operations


@pytest.mark.slow
def test_generated_requests_get_no_5xx_and_readable_4xx() -> None:
    # A database of its own: the fuzzer writes (POST) and deletes (DELETE /runs/{id} with
    # generated ids), which must not touch the runs of the other tests.
    with fresh_database("iia_fuzz") as url:
        seed_database(url, "fuzz-grid")
        settings = Settings(database_url=url)  # type: ignore[arg-type]
        with TestClient(create_app(settings), raise_server_exceptions=False) as client:
            doc = client.get("/openapi.json").json()
            result = fuzz(doc, client, PER_OPERATION, seed=7)
    assert result.requests >= 10 * PER_OPERATION, result.per_operation
    assert len(result.per_operation) == len([m for p in doc["paths"].values() for m in p]), (
        "every operation was fuzzed"
    )
    assert result.failures == []
    assert result.server_errors == 0
    assert any(400 <= s < 500 for s in result.statuses), "negative data reached validation"
    assert any(s < 300 for s in result.statuses), "some generated requests succeeded"


def test_hostile_classes_and_slow_readers_get_no_5xx() -> None:
    # A database of its own, like the fuzzer's: the hostile requests write and delete.
    with fresh_database("iia_hostile") as url:
        _hostile(url)


def _hostile(database_url: str) -> None:
    seed_database(database_url, "grid")
    settings = Settings(
        database_url=database_url,  # type: ignore[arg-type]
        api_key=API_KEY,  # type: ignore[arg-type]
        route_deadline_s=2,
        follow_max_samples=50_000,
        pool_max_size=4,
        export_write_timeout_s=2,
    )
    with serve_in_thread(create_app(settings)) as base:
        import httpx

        with httpx.Client(base_url=base, headers={"X-API-Key": API_KEY}, timeout=60) as c:
            run = c.post("/terrains/grid/routes", json={"config": "c1", "seed": 2}).json()
            assert c.post(f"/runs/{run['run_id']}/follow", json={"dt_ms": 20}).status_code == 200
        result = FuzzResult()
        run_hostile(base, result, run_id=run["run_id"])
        run_slow_readers(base, result, readers=8, run_id=run["run_id"], hold_s=1.0)
        assert still_serving(base) is None
    assert result.requests > 300
    assert set(result.seconds) >= {"deep JSON", "huge numbers", "many keys", "non-ASCII headers",
                                   "malformed bodies", "non-UTF-8 URLs", "cost limits",
                                   "slow readers"}  # fmt: skip
    assert result.failures == [], result.failures
    assert result.server_errors == 0


def test_check_response_flags_5xx_and_bare_4xx() -> None:
    import httpx

    assert check_status_body(503, b'{"error": {"code": "unavailable", "message": "m"}}') is None
    assert check_status_body(503, b"Service Unavailable") is not None
    assert check_response(httpx.Response(500, text="boom")) is not None
    assert check_response(httpx.Response(404, json={"detail": "Not Found"})) is not None
    assert check_response(httpx.Response(422, json={"error": {"code": "x", "message": ""}}))
    assert (
        check_response(httpx.Response(404, json={"error": {"code": "x", "message": "m"}})) is None
    )
    assert check_response(httpx.Response(200, json=[])) is None
