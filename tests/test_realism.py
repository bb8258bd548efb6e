"""The realism report: the classifier two-sample test, per-metric KS and band shares, the CLI
and the report's realism section."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import psycopg
import pytest
from typer.testing import CliRunner

from service.calibrate import Generator
from service.cli.main import app as cli
from service.planner.params import IIAParams
from service.profiles import ProfileBody, save_profile
from service.realism import _vectors, classifier_auc
from service.report import write_report
from service.routing import RouteRequest, plan_and_store
from tests.calibration_support import FOLLOW, TRUE_PARAMS, calibration_grid

TERRAIN = "calib-grid"
pytestmark = pytest.mark.slow  # every test generates and follows routes on the grid


@pytest.fixture(scope="module")
def terrain(database_url: str) -> int:
    return calibration_grid(database_url, TERRAIN)


def test_auc_separates_astar_from_wandering_and_not_a_generator_from_itself(
    terrain: int, database_url: str
) -> None:
    with psycopg.connect(database_url) as conn:
        gen = Generator(conn, TERRAIN, FOLLOW)
        configs = gen.configs()
        astar = _vectors(gen.generate(None, configs, 1, 0))
        wander = gen.resolve(IIAParams(fov_deg=180.0, goal_weight=0.0))
        wandering = _vectors(gen.generate(wander, configs, 8, 0))
        # A* is deterministic: 8 runs per configuration are 8 copies of its one route
        auc = classifier_auc(np.repeat(astar, 8, axis=0), wandering)
        assert auc is not None and auc > 0.95
        truth = gen.resolve(TRUE_PARAMS)
        one = _vectors(gen.generate(truth, configs, 10, 100))
        other = _vectors(gen.generate(truth, configs, 10, 200))
        same = classifier_auc(one, other)
        assert same is not None and abs(same - 0.5) < 0.25
        assert classifier_auc(one[:1], other) is None


def test_realism_cli_ranks_the_true_generator_above_astar(terrain: int, database_url: str) -> None:
    with psycopg.connect(database_url) as conn:
        save_profile(conn, "truth", ProfileBody(params=TRUE_PARAMS, terrain=TERRAIN))
        conn.commit()
        before = conn.execute("SELECT count(*) FROM iia.run").fetchone()
    args = ["realism", "--terrain", TERRAIN, "--human-category", "H1", "--profiles", "truth"]
    result = CliRunner().invoke(cli, [*args, "--runs-per-config", "4", "--json"])
    assert result.exit_code == 0, result.output
    out = json.loads(result.output)
    by = {g["generator"]: g for g in out["generators"]}
    assert list(by) == ["A*", "IIA* default", "profile truth"]
    assert out["human_runs"] == 32 and by["profile truth"]["runs"] == 16 and by["A*"]["runs"] == 4
    assert by["profile truth"]["auc"] < by["A*"]["auc"]
    assert sum(by["profile truth"]["ks"].values()) < sum(by["A*"]["ks"].values())
    assert sum(by["profile truth"]["ks"].values()) < sum(by["IIA* default"]["ks"].values())
    for g in by.values():
        assert set(g["in_band"]) == {"cd", "ccd", "nrd_r", "hrl"}
        assert all(v is None or 0 <= v <= 1 for v in g["in_band"].values())
    with psycopg.connect(database_url) as conn:
        assert conn.execute("SELECT count(*) FROM iia.run").fetchone() == before
    text = CliRunner().invoke(cli, [*args, "--runs-per-config", "2"])
    assert text.exit_code == 0 and "profile truth: AUC" in text.output


def test_the_report_has_a_realism_section(terrain: int, database_url: str, tmp_path: Path) -> None:
    from service.follow import follow_run

    with psycopg.connect(database_url) as conn:
        save_profile(conn, "truth", ProfileBody(params=TRUE_PARAMS, terrain=TERRAIN))
        conn.commit()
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
    assert tmp_path / "realism.md" in files
    text = (tmp_path / "realism.md").read_text()
    assert "| A* | 2 |" in text and "| IIA* truth | 4 |" in text
