"""Past capacity the service answers 503 with Retry-After instead of hanging; statement
timeouts turn a long query into 503; the pool checks connections before handing them out."""

from __future__ import annotations

import asyncio
import time

import httpx
import psycopg
from psycopg_pool import ConnectionPool

from service.app import create_app
from service.db import make_pool
from service.settings import Settings
from tests.support.fuzz import seed_database
from tests.support.reliability import serve_in_thread

TERRAIN = "load-grid"


async def _burst(base: str, n: int, method: str, path: str, **kw: object) -> list[httpx.Response]:
    async with httpx.AsyncClient(base_url=base, timeout=30) as client:
        return await asyncio.gather(*(client.request(method, path, **kw) for _ in range(n)))  # type: ignore[arg-type]


def test_pool_exhaustion_is_503_with_retry_after(database_url: str) -> None:
    seed_database(database_url, TERRAIN)
    tiny = Settings(database_url=database_url, pool_min_size=1, pool_max_size=1, pool_timeout_s=0.5)  # type: ignore[arg-type]
    app = create_app(tiny)
    with serve_in_thread(app) as base:
        pool: ConnectionPool = app.state.pool
        held = pool.getconn(timeout=10)  # the only connection
        try:
            t0 = time.monotonic()
            responses = asyncio.run(_burst(base, 24, "GET", f"/terrains/{TERRAIN}"))
            elapsed = time.monotonic() - t0
        finally:
            pool.putconn(held)
        assert [r.status_code for r in responses] == [503] * 24
        assert all(r.headers["retry-after"] == "2" for r in responses)
        assert all(r.json()["error"]["code"] == "unavailable" for r in responses)
        assert elapsed < 20  # answered, not hung
        # many clients against one connection: each either gets it in time or a 503
        route = {"config": "c1", "seed": 2}
        mixed = asyncio.run(_burst(base, 40, "POST", f"/terrains/{TERRAIN}/routes", json=route))
        codes = {r.status_code for r in mixed}
        assert codes <= {201, 503} and 201 in codes, codes
        assert httpx.get(base + f"/terrains/{TERRAIN}").status_code == 200


def test_a_long_query_is_cancelled_by_the_statement_timeout(database_url: str) -> None:
    s = Settings(database_url=database_url, statement_timeout_ms=300)  # type: ignore[arg-type]
    app = create_app(s)
    with serve_in_thread(app) as base:
        with app.state.pool.connection() as c:
            assert c.execute("SHOW statement_timeout").fetchone() == ("300ms",)
        with psycopg.connect(database_url) as locker:
            locker.execute("LOCK TABLE iia.terrain IN ACCESS EXCLUSIVE MODE")
            t0 = time.monotonic()
            resp = httpx.get(base + "/terrains", timeout=30)
            elapsed = time.monotonic() - t0
            locker.rollback()
        assert resp.status_code == 503, resp.text
        assert resp.json()["error"]["message"] == "the query took too long and was cancelled"
        assert resp.headers["retry-after"] == "5"
        assert elapsed < 5
        assert httpx.get(base + "/terrains", timeout=30).status_code == 200


def test_the_pool_checks_connections_and_times_out() -> None:
    s = Settings(database_url="postgresql://u:p@127.0.0.1:1/x", pool_timeout_s=1.5)  # type: ignore[arg-type]
    pool = make_pool(s)
    assert pool._check is ConnectionPool.check_connection
    assert pool.timeout == 1.5 and pool.max_size == s.pool_max_size
