"""DELETE /runs/{id} and `iia run delete ID…`: a run goes with its observations, segments and
stored metrics, in one transaction; other runs keep theirs; unknown ids delete nothing."""

from __future__ import annotations

import json
from collections.abc import Iterator

import psycopg
import pytest
from fastapi.testclient import TestClient
from typer.testing import CliRunner

from service.app import create_app
from service.cli.main import app
from service.follow import follow_run
from service.routing import RouteRequest, plan_and_store
from service.settings import Settings
from tests.support.graphs import Grid, ensure_grid

KEY = "delete-key-0123456789"
PARTS = {
    "run": "SELECT count(*) FROM iia.run WHERE id = %s",
    "observations": "SELECT count(*) FROM iia.observation WHERE run_id = %s",
    "segments": "SELECT count(*) FROM iia.run_segment WHERE run_id = %s",
    "metrics": "SELECT count(*) FROM iia.run_metric_store WHERE run_id = %s",
}


@pytest.fixture(scope="module")
def grid(database_url: str) -> Grid:
    return ensure_grid(database_url, "del-grid", 12, 12)


def parts(conn: psycopg.Connection, run_id: int) -> dict[str, int]:
    """How many rows of each table belong to the run."""
    return {k: int(conn.execute(q, (run_id,)).fetchone()[0]) for k, q in PARTS.items()}  # type: ignore[index]


def new_runs(database_url: str, grid: Grid, n: int) -> list[int]:
    """n followed IIA* runs (observations, segments, metrics)."""
    ids = []
    with psycopg.connect(database_url) as conn:
        for seed in range(n):
            req = RouteRequest.model_validate(
                {"start": "g0_0", "destination": "g11_11", "seed": seed, "params": {"td": 600}}
            )
            rid = int(plan_and_store(conn, grid.name, req)["run_id"])
            conn.commit()
            follow_run(conn, rid)
            conn.commit()
            ids.append(rid)
    return ids


@pytest.fixture
def client(database_url: str) -> Iterator[TestClient]:
    keyed = Settings(database_url=database_url, api_key=KEY)  # type: ignore[arg-type]
    with TestClient(create_app(keyed)) as c:
        yield c


def test_delete_over_http_takes_the_run_whole_and_nothing_else(
    client: TestClient, database_url: str, grid: Grid, conn: psycopg.Connection
) -> None:
    gone, kept = new_runs(database_url, grid, 2)
    before = parts(conn, gone)
    assert before["run"] == 1 and all(before[k] > 0 for k in PARTS), before
    kept_before = parts(conn, kept)
    conn.rollback()
    assert client.delete(f"/runs/{gone}").status_code == 401  # a write: the key is needed
    r = client.delete(f"/runs/{gone}", headers={"X-API-Key": KEY})
    assert r.status_code == 200, r.text
    assert r.json() == {"run_id": gone, "deleted": {
        "runs": 1, "observations": before["observations"], "segments": before["segments"],
        "metrics": 1}}  # fmt: skip
    assert parts(conn, gone) == {k: 0 for k in PARTS}
    assert parts(conn, kept) == kept_before
    conn.rollback()
    again = client.delete(f"/runs/{gone}", headers={"X-API-Key": KEY})
    assert again.status_code == 404
    assert again.json()["error"]["message"] == f"no run with id {gone}; nothing deleted"
    assert client.get(f"/runs/{gone}").status_code == 404
    assert client.get(f"/runs/{kept}/metrics").status_code == 200


def test_cli_deletes_many_or_none(database_url: str, grid: Grid,
                                  conn: psycopg.Connection) -> None:  # fmt: skip
    a, b, c = new_runs(database_url, grid, 3)
    before = {r: parts(conn, r) for r in (a, b, c)}
    conn.rollback()
    runner = CliRunner()
    missing = 2**62
    r = runner.invoke(app, ["run", "delete", str(a), str(missing)])
    assert r.exit_code == 2 and f"no run with id {missing}; nothing deleted" in r.stderr
    assert {x: parts(conn, x) for x in (a, b, c)} == before  # all or nothing
    conn.rollback()
    r = runner.invoke(app, ["run", "delete", str(b), str(a)])
    assert r.exit_code == 0, r.output
    obs = before[a]["observations"] + before[b]["observations"]
    seg = before[a]["segments"] + before[b]["segments"]
    assert r.stdout.strip() == (
        f"deleted run(s) {a} {b}: {obs} observations, {seg} segments, 2 metric rows"
    )
    assert parts(conn, a) == parts(conn, b) == {k: 0 for k in PARTS}
    assert parts(conn, c) == before[c]
    conn.rollback()
    r = runner.invoke(app, ["run", "delete", str(c), "--json"])
    assert json.loads(r.stdout)["deleted"]["observations"] == before[c]["observations"]
