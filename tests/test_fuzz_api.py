"""Schemathesis smoke fuzz of the whole API (the ≥ 2,000-request run is bench/fuzz_api.py)."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient

from bench.fuzz_api import check_response, fuzz, seed_database
from service.app import create_app
from service.settings import Settings
from tests.conftest import fresh_database

PER_OPERATION = 12  # × ~17 operations ≈ 200 requests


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
    assert result.requests >= 150, result.per_operation
    assert len(result.per_operation) == len([m for p in doc["paths"].values() for m in p]), (
        "every operation was fuzzed"
    )
    assert result.failures == []
    assert result.server_errors == 0
    assert any(400 <= s < 500 for s in result.statuses), "negative data reached validation"
    assert any(s < 300 for s in result.statuses), "some generated requests succeeded"


def test_check_response_flags_5xx_and_bare_4xx() -> None:
    import httpx

    assert check_response(httpx.Response(500, text="boom")) is not None
    assert check_response(httpx.Response(404, json={"detail": "Not Found"})) is not None
    assert check_response(httpx.Response(422, json={"error": {"code": "x", "message": ""}}))
    assert (
        check_response(httpx.Response(404, json={"error": {"code": "x", "message": "m"}})) is None
    )
    assert check_response(httpx.Response(200, json=[])) is None
