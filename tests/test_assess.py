"""Human bands and realism assessment: published and reference profiles, verdicts, Bonferroni,
classification counts, `iia assess` and GET /runs/{id}/assessment."""

from __future__ import annotations

import csv
import json
from collections.abc import Iterator

import numpy as np
import psycopg
import pytest
from fastapi.testclient import TestClient
from scipy import stats as st
from typer.testing import CliRunner

from service.app import create_app
from service.cli.main import app
from service.errors import InvalidInput
from service.settings import Settings
from service.stats import intervals as iv
from service.stats.assess import assess_run, assess_values, classification_table
from service.stats.bands import bands_from_values, published_profile, reference_profile
from tests.conftest import DISSERTATION
from tests.support.stats import Terrain, add_run, create_terrain, drop_terrain, populate

VALIDATED = ("cd", "ccd", "nrd_r", "hrl")


# --- the published profile ------------------------------------------------------------------


def test_published_profile_matches_the_reference_thresholds() -> None:
    prof = published_profile()
    with open(DISSERTATION / "thresholds.csv", newline="") as f:
        ref = {r["metric"].lower(): r for r in csv.DictReader(f)}
    assert set(prof.bands) == {"cd", "ccd", "mcdd", "nrd_r", "hrl"}
    for metric, band in prof.bands.items():
        assert (band.lower, band.upper) == (
            float(ref[metric]["lower"]),
            float(ref[metric]["upper"]),
        )
    # HRL: §5.4.3.4 and Table 5.21 (lowest H1 lower bound, highest H4 upper bound).
    with open(DISSERTATION / "hrl_ci.csv", newline="") as f:
        hrl = {r["category"]: r for r in csv.DictReader(f)}
    assert prof.bands["hrl"].lower == float(hrl["H1"]["ci_lower"]) == 0.271
    assert prof.bands["hrl"].upper == float(hrl["H4"]["ci_upper"]) == 0.884


def _inside_values() -> dict[str, float | None]:
    prof = published_profile()
    return {m: (b.lower + b.upper) / 2 for m, b in prof.bands.items()}


def test_values_inside_every_band_are_human() -> None:
    res = assess_values(_inside_values(), published_profile())
    assert res["verdict"] == "human" and res["validated_inside"] == 4
    assert res["validated_total"] == 4 and all(m["inside"] for m in res["metrics"])


@pytest.mark.parametrize("metric", ["cd", "ccd", "mcdd", "nrd_r", "hrl"])
@pytest.mark.parametrize("side", ["below", "above"])
def test_a_value_outside_one_band(metric: str, side: str) -> None:
    prof = published_profile()
    band = prof.bands[metric]
    values = _inside_values()
    values[metric] = band.lower * 0.9 if side == "below" else band.upper * 1.1
    res = assess_values(values, prof)
    got = {m["metric"]: m for m in res["metrics"]}
    assert got[metric]["inside"] is False
    if metric == "mcdd":  # failed validation: reported, not part of the verdict
        assert res["verdict"] == "human" and res["validated_inside"] == 4
    else:
        assert res["verdict"] == "not human" and res["validated_inside"] == 3
        assert res["outside"] == [metric]
    # the band edges themselves are inside
    values[metric] = band.lower
    assert assess_values(values, prof)["verdict"] == "human"


def test_a_missing_value_gives_unknown() -> None:
    values = _inside_values()
    values["nrd_r"] = None
    res = assess_values(values, published_profile())
    assert res["verdict"] == "unknown" and res["unassessed"] == ["nrd_r"]


def test_bands_from_values_span_the_category_intervals() -> None:
    rng = np.random.default_rng(3)
    values = {
        c: {
            "ccd": list(rng.normal(50 + 10 * k, 8, 12)),
            "cd": list(rng.lognormal(0.5 - 0.1 * k, 0.3, 12)),
            "mcdd": list(rng.exponential(30 + k, 12)),
        }
        for k, c in enumerate(("H1", "H2", "H3", "H4"))
    }
    bands, missing = bands_from_values(values)
    lo = min(iv.t_interval(values[c]["ccd"]).lower for c in values)
    hi = max(iv.t_interval(values[c]["ccd"]).upper for c in values)
    assert (bands["ccd"].lower, bands["ccd"].upper) == (lo, hi)
    lo = min(iv.wilcoxon_interval(values[c]["cd"]).lower for c in values)
    assert bands["cd"].lower == lo and bands["cd"].method == "wilcoxon"
    assert bands["mcdd"].method == "exponential"
    assert set(missing) == {"nrd_r", "hrl"}


# --- reference profiles from stored runs ----------------------------------------------------


#: A terrain with stored runs: the connection, the terrain, its run ids by category.
World = tuple[psycopg.Connection, Terrain, dict[str, list[int]]]


@pytest.fixture(scope="module")
def world(database_url: str) -> Iterator[World]:
    with psycopg.connect(database_url) as conn:
        terrain = create_terrain(conn)
        runs = populate(conn, terrain, per_category=6, seed=21)
        yield conn, terrain, runs
        drop_terrain(conn, terrain)


def _metric(conn: psycopg.Connection, tid: int, cats: list[str], metric: str) -> list[float]:
    rows = conn.execute(
        f"SELECT {metric} FROM iia_api.run_metrics WHERE terrain_id = %s"  # noqa: S608 (constant)
        " AND category = ANY(%s)",
        (tid, cats),
    ).fetchall()
    return [float(r[0]) for r in rows]


def _t_bounds(x: list[float], conf: float = 0.95) -> tuple[float, float]:
    a = np.array(x)
    half = st.t.ppf(0.5 + conf / 2, a.size - 1) * a.std(ddof=1) / np.sqrt(a.size)
    return a.mean() - half, a.mean() + half


def test_reference_bands_are_computed_from_stored_runs(world: World) -> None:
    conn, t, _ = world
    prof = reference_profile(conn, [t.id])
    for metric in ("ccd", "nrd_r", "hrl"):
        bounds = [_t_bounds(_metric(conn, t.id, [c], metric)) for c in ("H1", "H2", "H3", "H4")]
        assert prof.bands[metric].lower == pytest.approx(min(b[0] for b in bounds))
        assert prof.bands[metric].upper == pytest.approx(max(b[1] for b in bounds))
    m = [np.mean(_metric(conn, t.id, [c], "mcdd")) for c in ("H1", "H2", "H3", "H4")]
    z = st.norm.ppf(0.975) / np.sqrt(6)
    assert prof.bands["mcdd"].upper == pytest.approx(max(m) * (1 + z))


def test_bands_follow_new_reference_runs(world: World, database_url: str) -> None:
    conn, t, _ = world
    before = reference_profile(conn, [t.id]).bands["ccd"]
    with psycopg.connect(database_url) as other:
        extra = [add_run(other, t, "H1", 1.6, seed=9000 + k) for k in range(3)]
    after = reference_profile(conn, [t.id]).bands["ccd"]
    h1 = _metric(conn, t.id, ["H1"], "ccd")
    assert len(h1) == 9
    assert after.upper > before.upper
    assert after.upper == pytest.approx(max(_t_bounds(h1)[1], before.upper))
    conn.execute("DELETE FROM iia.run WHERE id = ANY(%s)", (extra,))
    conn.commit()
    assert reference_profile(conn, [t.id]).bands["ccd"].upper == pytest.approx(before.upper)


def test_assess_stored_runs_against_reference_bands(world: World) -> None:
    conn, t, runs = world
    prof = reference_profile(conn, [t.id])
    bot = assess_run(conn, runs["BOT"][0], "reference")
    row = conn.execute(
        "SELECT cd, ccd, nrd_r, hrl FROM iia_api.run_metrics WHERE run_id = %s", (runs["BOT"][0],)
    ).fetchone()
    assert row is not None
    got = {m["metric"]: m for m in bot["metrics"]}
    for metric, value in zip(VALIDATED, row, strict=True):
        band = prof.bands[metric]
        assert got[metric]["value"] == value
        assert got[metric]["inside"] == (band.lower <= value <= band.upper)
    # A* walks the straight line: CD = 1 and CCD ≈ 0 lie below every human band.
    assert got["cd"]["inside"] is False and got["ccd"]["inside"] is False
    assert bot["verdict"] == "not human" and bot["validated_inside"] < 4
    assert bot["profile"]["name"] == "reference" and bot["category"] == "BOT"


def test_joint_bonferroni_bands_are_wider(world: World) -> None:
    conn, t, runs = world
    res = assess_run(conn, runs["H2"][0], "reference")
    joint = res["joint"]
    assert joint["available"] and joint["per_metric_confidence"] == pytest.approx(0.9875)
    single = {m["metric"]: m for m in res["metrics"]}
    for m in joint["bands"]:
        if m["metric"] in VALIDATED:
            assert m["lower"] <= single[m["metric"]]["lower"]
            assert m["upper"] >= single[m["metric"]]["upper"]
    ccd = [_t_bounds(_metric(conn, t.id, [c], "ccd"), 0.9875) for c in ("H1", "H2", "H3", "H4")]
    wide = {m["metric"]: m for m in joint["bands"]}["ccd"]
    assert wide["upper"] == pytest.approx(max(b[1] for b in ccd))
    pub = assess_run(conn, runs["H2"][0], "published")
    assert pub["joint"]["available"] is False


def test_classification_counts_match_single_assessments(world: World) -> None:
    conn, t, runs = world
    prof = reference_profile(conn, [t.id])
    table = classification_table(conn, [t.id], prof)
    cell = {(r["metric"], r["category"]): r for r in table}
    for cat, ids in runs.items():
        verdicts = [assess_run(conn, i, "reference", joint=False) for i in ids]
        for metric in ("cd", "hrl"):
            inside = [{m["metric"]: m for m in v["metrics"]}[metric]["inside"] for v in verdicts]
            assert cell[(metric, cat)]["assessed_human"] == sum(1 for x in inside if x)
            assert cell[(metric, cat)]["assessed_non_human"] == sum(1 for x in inside if not x)
        human = sum(1 for v in verdicts if v["verdict"] == "human")
        assert cell[("combined", cat)]["assessed_human"] == human
    all_h = cell[("cd", "all_humans")]
    assert all_h["assessed_human"] + all_h["assessed_non_human"] == 24
    assert cell[("cd", "BOT")]["assessed_human"] == 0


def test_unknown_run_and_profile(world: World) -> None:
    conn, _, runs = world
    from service.errors import NotFound

    with pytest.raises(NotFound):
        assess_run(conn, 10**12)
    with pytest.raises(InvalidInput):
        assess_run(conn, runs["H1"][0], "guess")


def test_cli_and_api_assessment(world: World, database_url: str) -> None:
    conn, t, runs = world
    rid = runs["H3"][1]
    r = CliRunner().invoke(app, ["assess", "--run", str(rid), "--json"])
    assert r.exit_code == 0, r.output
    cli = json.loads(r.stdout)
    assert cli["profile"]["name"] == "published" and cli["run_id"] == rid
    with TestClient(create_app(Settings(database_url=database_url))) as client:  # type: ignore[arg-type]
        api = client.get(f"/runs/{rid}/assessment").json()
        assert api["metrics"] == cli["metrics"] and api["verdict"] == cli["verdict"]
        ref = client.get(
            f"/runs/{rid}/assessment", params={"profile": "reference", "bands_terrain": t.name}
        )
        assert ref.status_code == 200 and ref.json()["profile"]["name"] == "reference"
        assert client.get("/runs/999999999/assessment").status_code == 404
        bands = client.get("/bands", params={"terrain": t.name}).json()
        assert {b["metric"] for b in bands["bands"]} == {"cd", "ccd", "mcdd", "nrd_r", "hrl"}
        assert client.get("/bands", params={"profile": "published"}).status_code == 200
        cls = client.get("/stats/classification", params={"terrain": t.name})
        assert cls.status_code == 200 and len(cls.json()) > 0
    r = CliRunner().invoke(app, ["assess", "--run", "999999999", "--json"])
    assert r.exit_code == 2 and "no run" in r.output


def test_a_run_without_observations_is_404_from_metrics_and_assessment(
    world: World, database_url: str
) -> None:
    """Nothing is measured of a run without samples: both endpoints answer the same 404,
    saying how to give it observations."""
    _, t, _ = world
    with TestClient(create_app(Settings(database_url=database_url))) as client:  # type: ignore[arg-type]
        made = client.post(f"/terrains/{t.name}/runs", json={"category": "H1"})
        assert made.status_code == 201
        rid = made.json()["run_id"]
        try:
            metrics = client.get(f"/runs/{rid}/metrics")
            assessment = client.get(f"/runs/{rid}/assessment")
            assert metrics.status_code == assessment.status_code == 404
            assert metrics.json()["error"] == assessment.json()["error"]
            assert "has no observations yet" in metrics.json()["error"]["message"]
            missing = client.get("/runs/999999999/metrics").json()["error"]["message"]
            assert missing == "no run with id 999999999"
        finally:
            assert client.delete(f"/runs/{rid}").status_code == 200
