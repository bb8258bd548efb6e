"""Per-category statistics in SQL (sql/40_stats.sql), `iia stats` and GET /stats."""

from __future__ import annotations

import json
from collections.abc import Iterator

import numpy as np
import psycopg
import pytest
from fastapi.testclient import TestClient
from typer.testing import CliRunner

from service.app import create_app
from service.cli.main import app
from service.settings import Settings
from service.stats import intervals as iv
from tests.support.stats import Terrain, create_terrain, drop_terrain, populate

#: A terrain with stored runs and the connection that made them.
World = tuple[psycopg.Connection, Terrain]


@pytest.fixture(scope="module")
def world(database_url: str) -> Iterator[World]:
    with psycopg.connect(database_url) as conn:
        terrain = create_terrain(conn)
        populate(conn, terrain, per_category=6, seed=11)
        yield conn, terrain
        drop_terrain(conn, terrain)


@pytest.fixture(scope="module")
def client(database_url: str) -> Iterator[TestClient]:
    with TestClient(create_app(Settings(database_url=database_url))) as c:  # type: ignore[arg-type]
        yield c


def _values(conn: psycopg.Connection, tid: int, cats: list[str], metric: str) -> np.ndarray:
    # Straight from the contract view, one column: nothing of 40_stats.sql involved.
    rows = conn.execute(
        f"SELECT {metric} FROM iia_api.run_metrics WHERE terrain_id = %s"  # noqa: S608 (constant)
        " AND category = ANY(%s) ORDER BY run_id",
        (tid, cats),
    ).fetchall()
    return np.array([r[0] for r in rows], dtype=float)


def test_run_metric_value_is_the_long_form_of_run_metrics(world: World) -> None:
    conn, t = world
    n_runs = conn.execute("SELECT count(*) FROM iia.run WHERE terrain_id = %s", (t.id,)).fetchone()
    rows = conn.execute(
        "SELECT v.value, m.hrl FROM iia_api.run_metric_value v JOIN iia_api.run_metrics m USING (run_id)"
        " WHERE v.terrain_id = %s AND v.metric = 'hrl'",
        (t.id,),
    ).fetchall()
    assert n_runs is not None and len(rows) == n_runs[0] == 30
    assert all(a == b for a, b in rows)


@pytest.mark.parametrize("metric", ["cd", "ccd", "nrd_r", "hrl", "mcdd"])
def test_category_stats_per_category_equals_numpy(world: World, metric: str) -> None:
    conn, t = world
    for cat in ("H1", "H4", "BOT"):
        x = _values(conn, t.id, [cat], metric)
        row = conn.execute(
            "SELECT n, mean, median, sd, se_mean FROM iia_api.category_stats(ARRAY[%s]::int[])"
            " WHERE category = %s AND metric = %s",
            (t.id, cat, metric),
        ).fetchone()
        assert row is not None
        n, mean, median, sd, se = row
        assert n == x.size == 6
        assert mean == pytest.approx(x.mean(), rel=1e-12)
        assert median == pytest.approx(np.median(x), rel=1e-12)
        assert sd == pytest.approx(x.std(ddof=1), rel=1e-9, abs=1e-12)
        assert se == pytest.approx(x.std(ddof=1) / np.sqrt(6), rel=1e-9, abs=1e-12)


def test_union_by_ids_and_by_names(world: World) -> None:
    conn, t = world
    x = _values(conn, t.id, ["H1", "H2", "H3"], "ccd")
    by_id = conn.execute(
        "SELECT category, n, mean, median, sd FROM iia_api.category_stats(ARRAY[%s]::int[],"
        " ARRAY['H1', 'H2', 'H3'], ARRAY['ccd'])",
        (t.id,),
    ).fetchall()
    by_name = conn.execute(
        "SELECT category, n, mean, median, sd FROM iia_api.category_stats(ARRAY[%s]::text[],"
        " ARRAY['H1', 'H2', 'H3'], ARRAY['ccd'])",
        (t.name,),
    ).fetchall()
    assert by_id == by_name and len(by_id) == 1 and by_id[0][0] == "H1+H2+H3"
    n, mean, median, sd = by_id[0][1:]
    assert n == 18
    assert mean == pytest.approx(x.mean()) and median == pytest.approx(np.median(x))
    assert sd == pytest.approx(x.std(ddof=1))


def test_cli_stats_with_unions_and_intervals(world: World) -> None:
    conn, t = world
    r = CliRunner().invoke(
        app, ["stats", "--terrain", t.name, "--categories", "H1,H6,H2+H3", "--json"]
    )
    assert r.exit_code == 0, r.output
    rows = {(x["category"], x["metric"]): x for x in json.loads(r.stdout)["rows"]}
    h6 = rows[("H6", "cd")]
    assert h6["members"] == ["H1", "H2"] and h6["n"] == 12
    cd = _values(conn, t.id, ["H1", "H2"], "cd")
    exp = iv.wilcoxon_interval(cd)
    assert (h6["interval"]["lower"], h6["interval"]["upper"]) == (exp.lower, exp.upper)
    assert h6["interval"]["details"]["approximation"] == "exact"
    ccd = _values(conn, t.id, ["H2", "H3"], "ccd")
    got = rows[("H2+H3", "ccd")]["interval"]
    assert got["method"] == "t"
    from scipy import stats as st

    half = st.t.ppf(0.975, ccd.size - 1) * ccd.std(ddof=1) / np.sqrt(ccd.size)
    assert got["lower"] == pytest.approx(ccd.mean() - half)
    assert rows[("H1", "mcdd")]["interval"]["method"] == "exponential"
    r = CliRunner().invoke(
        app, ["stats", "--terrain", t.name, "--metric", "cd", "--approximation", "normal", "--json"]
    )
    rows2 = json.loads(r.stdout)["rows"]
    assert {x["metric"] for x in rows2} == {"cd"}
    assert {x["category"] for x in rows2} == {"H1", "H2", "H3", "H4", "BOT"}
    assert all(x["interval"]["details"]["approximation"] == "normal" for x in rows2)


def test_cli_stats_errors(world: World) -> None:
    _, t = world
    r = CliRunner().invoke(app, ["stats", "--terrain", "no-such-terrain", "--json"])
    assert r.exit_code == 2 and "no terrain named" in r.output
    r = CliRunner().invoke(app, ["stats", "--terrain", t.name, "--metric", "speed", "--json"])
    assert r.exit_code == 2 and "unknown metric" in r.output


def test_api_stats(world: World, client: TestClient) -> None:
    conn, t = world
    r = client.get("/stats", params={"terrain": t.name, "metric": "hrl", "categories": "H1,H11"})
    assert r.status_code == 200, r.text
    body = r.json()
    rows = {x["category"]: x for x in body["rows"]}
    x = _values(conn, t.id, ["H1", "H2", "H3", "H4"], "hrl")
    assert rows["H11"]["n"] == 24 and rows["H11"]["mean"] == pytest.approx(x.mean())
    assert client.get("/stats", params={"terrain": "nope"}).status_code == 404
    bad = client.get("/stats", params={"terrain": t.name, "metric": "nope"})
    assert bad.status_code == 422 and bad.json()["error"]["field"] == "metric"
    bad = client.get("/stats", params={"terrain": t.name, "approximation": "guess"})
    assert bad.status_code == 422


def test_api_compare(world: World, client: TestClient) -> None:
    conn, t = world
    r = client.get(
        "/stats/compare", params={"terrain": t.name, "metric": "cd", "a": "H1", "b": "BOT"}
    )
    assert r.status_code == 200, r.text
    from scipy import stats as st

    a, b = _values(conn, t.id, ["H1"], "cd"), _values(conn, t.id, ["BOT"], "cd")
    body = r.json()
    assert body["mann_whitney"]["p_value"] == pytest.approx(
        st.mannwhitneyu(a, b, alternative="two-sided").pvalue
    )
    assert body["welch_t"]["p_value"] == pytest.approx(st.ttest_ind(a, b, equal_var=False).pvalue)


def test_terrain_run_metrics_equals_the_contract_view_in_both_modes(world: World) -> None:
    conn, t = world
    tiny = create_terrain(conn)
    try:
        from tests.support.stats import add_run

        add_run(conn, tiny, "H1", 0.5, seed=5)
        for tid in (tiny.id, t.id):  # a small share of all runs (run by run) and a large one
            want = conn.execute(
                "SELECT * FROM iia_api.run_metrics WHERE terrain_id = %s ORDER BY run_id", (tid,)
            ).fetchall()
            got = conn.execute(
                "SELECT * FROM iia_api.terrain_run_metrics(ARRAY[%s]) ORDER BY run_id", (tid,)
            ).fetchall()
            assert got == want and len(got) in (1, 30)
        both = conn.execute(
            "SELECT count(*) FROM iia_api.terrain_metric_values(ARRAY[%s, %s]) WHERE metric = 'cd'",
            (t.id, tiny.id),
        ).fetchone()
        assert both is not None and both[0] == 31
    finally:
        drop_terrain(conn, tiny)
