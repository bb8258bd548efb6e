"""The realism report against a known generator on the calibration grid: the true
generator is harder to tell apart than A* and the wandering default, the report carries
both kinds of bands and the humans' ceiling, works across terrains, draws its figure, and
the terrain report has a realism section."""

from __future__ import annotations

import json
from pathlib import Path

import psycopg
import pytest
from typer.testing import CliRunner

from service.calibration.inmemory import measurer
from service.cli.main import app as cli
from service.profiles import ProfileBody, save_profile
from service.realism import realism_report
from service.report import write_report
from service.routing import RouteRequest, plan_and_store
from tests.support.calibration import TRACE_ONLY, TRUE_PARAMS, calibration_grid, trace_only_humans

TERRAIN = "calib-grid"
pytestmark = pytest.mark.slow  # every test generates and follows routes on the grid


@pytest.fixture(scope="module")
def terrain(database_url: str) -> int:
    tid = calibration_grid(database_url, TERRAIN)
    with psycopg.connect(database_url) as conn:
        save_profile(conn, "truth", ProfileBody(params=TRUE_PARAMS, terrain=TERRAIN))
        conn.commit()
    return tid


def test_realism_cli_ranks_the_true_generator_above_astar(terrain: int, database_url: str) -> None:
    with psycopg.connect(database_url) as conn:
        before = conn.execute("SELECT count(*) FROM iia.run").fetchone()
    args = ["realism", "--terrain", TERRAIN, "--human-category", "H1", "--profiles", "truth"]
    result = CliRunner().invoke(cli, [*args, "--runs-per-walk", "1", "--json"])
    assert result.exit_code == 0, result.output
    out = json.loads(result.output)
    by = {g["generator"]: g for g in out["generators"]}
    assert list(by) == ["A*", "IIA* (dissertation)", "profile truth"]
    assert out["human_runs"] == 32 and all(g["runs"] == 32 for g in by.values())
    truth, astar, default = by["profile truth"], by["A*"], by["IIA* (dissertation)"]
    assert truth["auc"]["auc"] < astar["auc"]["auc"] and truth["auc"]["auc"] < 0.8
    # the dissertation's IIA* is told apart, and the report names the metric that does it
    assert default["auc"]["auc"] > 0.9
    assert default["giveaway"] in ("cd", "ccd_per_sl", "nrd_r", "hrl")
    for g in by.values():
        assert g["auc"]["lower"] <= g["auc"]["auc"] <= g["auc"]["upper"]
        assert set(g["metrics"]) == {"cd", "ccd_per_sl", "nrd_r", "hrl"}
        for m in g["metrics"].values():
            assert 0 <= m["ks"] <= 1 and m["ad"] is not None
            assert m["in_tolerance_band"] is None or 0 <= m["in_tolerance_band"] <= 1
    ks = {g: sum(m["ks"] for m in by[g]["metrics"].values()) for g in by}
    assert ks["profile truth"] < ks["A*"] and ks["profile truth"] < ks["IIA* (dissertation)"]
    assert (
        truth["in_all_tolerance_bands"] > default["in_all_tolerance_bands"]
        and truth["in_all_tolerance_bands"] >= out["tolerance"]["leave_one_out_all"] - 0.35
    )
    assert set(out["ci_bands"]) == {"cd", "ccd_per_sl", "nrd_r", "hrl"}
    with psycopg.connect(database_url) as conn:
        assert conn.execute("SELECT count(*) FROM iia.run").fetchone() == before
    text = CliRunner().invoke(cli, [*args, "--runs-per-walk", "1"])
    assert text.exit_code == 0 and "profile truth: AUC" in text.output
    assert "given away by" in text.output and "leave-one-out" in text.output


def test_realism_across_terrains_draws_its_figure(
    terrain: int, database_url: str, tmp_path: Path
) -> None:
    trace_only_humans(database_url, TERRAIN)
    figure = tmp_path / "realism.png"
    with psycopg.connect(database_url) as conn:
        out = realism_report(
            conn,
            TERRAIN,
            "S1",
            ["truth"],
            human_terrains=[TRACE_ONLY],
            runs_per_walk=2,
            repeats=3,
            figure=figure,
        )
    assert out["pairs"] == "SL-matched" and out["human_runs"] == 12
    assert figure.stat().st_size > 20_000 and figure.read_bytes()[:4] == b"\x89PNG"
    by = {g["generator"]: g for g in out["generators"]}
    assert by["profile truth"]["runs"] == 24
    # a measurement profile preprocesses humans and generated runs alike (resampled every
    # 5 m, heading runs with a 10° jitter): the humans' HRL band is another one
    with psycopg.connect(database_url) as conn:
        gps = realism_report(
            conn,
            TERRAIN,
            "S1",
            human_terrains=[TRACE_ONLY],
            runs_per_walk=2,
            repeats=2,
            measurer=measurer(conn, "gps"),
        )
    assert gps["measurement"] == "gps" and out["measurement"] == "raw"
    raw_hrl, gps_hrl = out["tolerance"]["bands"]["hrl"], gps["tolerance"]["bands"]["hrl"]
    assert gps_hrl != raw_hrl


def test_the_report_has_a_realism_section(terrain: int, database_url: str, tmp_path: Path) -> None:
    from service.follow import follow_run

    with psycopg.connect(database_url) as conn:
        for cfg in ("c1", "c2"):
            for req in (
                RouteRequest(config=cfg, algorithm="astar"),
                RouteRequest(config=cfg, profile="truth", seed=1),
                RouteRequest(config=cfg, profile="truth", seed=2),
            ):
                run = plan_and_store(conn, TERRAIN, req)
                conn.commit()
                follow_run(conn, int(run["run_id"]))
        files = write_report(conn, TERRAIN, tmp_path)
        conn.rollback()
        conn.execute(
            "DELETE FROM iia.run WHERE terrain_id = %s AND category IN ('BOT', 'IIA')", (terrain,)
        )
        conn.commit()
    assert tmp_path / "realism.md" in files and tmp_path / "realism.png" in files
    text = (tmp_path / "realism.md").read_text()
    assert "| A* | 2 |" in text and "| IIA* truth | 4 |" in text and "leave-one-out" in text
