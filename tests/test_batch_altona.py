"""Batch routes on the real Altona OSM terrain (UTM coordinates, so boxes, lengths and paths
are doubles with fractions): every line equals the single request for the same item and
seed, field for field, and equals the run as read back from the database (the batch answers
from what it stored, without reading it back)."""

from __future__ import annotations

import json
import random
from collections.abc import Iterator
from typing import Any

import psycopg
import pytest
from fastapi.testclient import TestClient

from service.app import create_app
from service.batch_db import CachedPlannerDb
from service.settings import Settings
from tests.conftest import DATA
from tests.support.graphs import ensure_altona

NAME = "altona-planner"  # shared with tests/test_planner_altona.py: loaded once
ALTONA = DATA / "osm" / "altona-walkable.overpass.json"
VOLATILE = {"run_id", "created_at", "timings", "index"}


@pytest.fixture(scope="module")
def altona(database_url: str) -> int:
    return ensure_altona(database_url, str(ALTONA), NAME)


@pytest.fixture(scope="module")
def client(settings: Settings) -> Iterator[TestClient]:
    with TestClient(create_app(settings)) as c:
        yield c


def _pairs(database_url: str, tid: int, n: int) -> list[tuple[str, str]]:
    """`n` pairs of navpoints 150-400 m apart, drawn with a fixed seed."""
    with psycopg.connect(database_url) as conn:
        rows = conn.execute(
            "SELECT a.ext_id, b.ext_id FROM iia.navpoint a JOIN iia.navpoint b"
            " ON b.terrain_id = a.terrain_id AND ST_DWithin(a.geom, b.geom, 400)"
            " AND NOT ST_DWithin(a.geom, b.geom, 150)"
            " WHERE a.terrain_id = %s ORDER BY a.id, b.id",
            (tid,),
        ).fetchall()
    return random.Random(3).sample([(str(a), str(b)) for a, b in rows], n)


def _stable(body: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in body.items() if k not in VOLATILE}


def test_altona_batch_equals_single_and_stored_routes(
    client: TestClient, altona: int, database_url: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """12 routes (two half-groups): three pairs of ends asked four times each with other
    seeds (the walkers share searches through the memo), one with route noise, one A*."""
    memos: list[CachedPlannerDb] = []
    original = CachedPlannerDb.__init__

    def init(self: CachedPlannerDb, *args: Any) -> None:
        original(self, *args)
        memos.append(self)

    monkeypatch.setattr(CachedPlannerDb, "__init__", init)
    pairs = _pairs(database_url, altona, 3)
    routes: list[dict[str, Any]] = [
        {"start": a, "destination": b, "seed": 70 + k} for k, (a, b) in enumerate(pairs * 4)
    ]
    routes[5]["params"] = {"route_noise": 0.5}
    routes[7] = {"start": pairs[0][0], "destination": pairs[0][1], "algorithm": "astar"}
    r = client.post(f"/terrains/{NAME}/routes/batch", json={"routes": routes})
    assert r.status_code == 200, r.text
    lines = [json.loads(line) for line in r.text.splitlines()]
    assert [line["index"] for line in lines] == list(range(len(routes)))
    assert len(memos) == 1 and memos[0].memo.hits > 0  # walkers shared searches
    for body, line in zip(routes, lines, strict=True):
        assert "error" not in line, line
        single = client.post(f"/terrains/{NAME}/routes", json=body)
        assert single.status_code == 201, single.text
        assert _stable(line) == _stable(single.json())
        stored = client.get(f"/runs/{line['run_id']}")
        assert stored.status_code == 200
        assert {k: v for k, v in stored.json().items() if k != "created_at"} == {
            k: v
            for k, v in line.items()
            if k not in {"created_at", "timings", "index", "algorithm"}
        }
    assert any(s["box"] is not None for line in lines for s in line["segments"])
    assert lines[5]["params"]["route_noise"] == 0.5
