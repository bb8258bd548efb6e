"""Calibration against a known generator: IIA* runs with known parameters stand in for the
humans (category H1 on a 30 × 30 grid); calibration from the defaults must fit held-out
configurations about as well as the true parameters, and leave only the profile behind.

What the small budget (10 evaluations, 3 training configurations, 5 runs each) can show:
that the search moves from the badly fitting defaults to parameters as good as the truth
within the KS noise of samples this small (tolerance 0.5 on a sum of three KS distances,
each of which fluctuates by about ±0.2 at 5 vs 8 runs). It cannot show that the parameters
themselves are recovered (several parameter sets fit equally well) or how a full budget
converges; bench/bench_calibrate.py runs that at full size.
"""

from __future__ import annotations

import json

import numpy as np
import psycopg
import pytest
from scipy.stats import ks_2samp
from typer.testing import CliRunner

from service.calibrate import (
    CalibrationOptions,
    Generator,
    calibrate,
    distances,
    human_rows,
    weighted_ks,
)
from service.cli.main import app as cli
from service.planner.params import IIAParams
from service.realism import _vectors, classifier_auc
from tests.calibration_support import FOLLOW, TRUE_PARAMS, calibration_grid

TERRAIN = "calib-grid"


@pytest.fixture(scope="module")
def terrain(database_url: str) -> int:
    return calibration_grid(database_url, TERRAIN)


def test_weighted_ks_is_scipy_ks_for_one_group_and_weighs_groups_equally() -> None:
    rng = np.random.default_rng(3)
    a, b = rng.normal(0, 1, 40), rng.normal(0.5, 1.3, 25)
    assert weighted_ks([a.tolist()], [b.tolist()]) == pytest.approx(ks_2samp(a, b).statistic)
    # group 1 has 1 value in a but 3 in b; with equal group weights the samples are equal
    assert weighted_ks([[1.0], [5.0, 6.0]], [[1.0, 1.0, 1.0], [5.0, 6.0]]) == 0.0
    # pooled without weights they differ: F_a(1) = 1/3, F_b(1) = 3/5
    assert ks_2samp([1.0, 5.0, 6.0], [1.0, 1.0, 1.0, 5.0, 6.0]).statistic == pytest.approx(
        3 / 5 - 1 / 3
    )
    assert weighted_ks([[0.0, np.nan]], [[1.0]]) == 1.0


def _run_count(conn: psycopg.Connection, tid: int) -> tuple[int, int]:
    row = conn.execute(
        "SELECT count(*), count(*) FILTER (WHERE category = 'CALIBRATION') FROM iia.run"
        " WHERE terrain_id = %s",
        (tid,),
    ).fetchone()
    assert row is not None
    return int(row[0]), int(row[1])


@pytest.mark.slow
def test_calibration_fits_held_out_configurations_like_the_truth(
    terrain: int, database_url: str
) -> None:
    with psycopg.connect(database_url) as conn:
        before = _run_count(conn, terrain)
        opts = CalibrationOptions("H1", budget=10, seed=1, runs_per_config=5, follow=FOLLOW)
        result = calibrate(conn, TERRAIN, opts)
        assert _run_count(conn, terrain) == before and before[1] == 0  # only the profile stays
        fit = result.fit
        assert fit["evaluations"] == 10 and len(fit["configs_heldout"]) == 1
        assert len(fit["configs_train"]) == 3
        assert fit["objective_train"] == pytest.approx(min(fit["trace"]))
        assert fit["objective_train"] == pytest.approx(sum(fit["ks_train"].values()))

        gen = Generator(conn, TERRAIN, FOLLOW)
        held = gen.configs(fit["configs_heldout"])
        humans = human_rows(conn, terrain, "H1", [c.id for c in held])
        truth_rows = gen.generate(gen.resolve(TRUE_PARAMS), held, 5, 1)
        truth = sum(distances(humans, truth_rows).values())
        assert fit["objective_heldout"] <= truth + 0.5
        assert fit["objective_heldout"] < fit["objective_default_heldout"] - 1.0

        everywhere = gen.configs()
        all_humans = human_rows(conn, terrain, "H1", [c.id for c in everywhere])
        fitted = gen.generate(
            gen.resolve(IIAParams.model_validate(result.params)), everywhere, 8, 11
        )
        default = gen.generate(gen.resolve(IIAParams()), everywhere, 8, 11)
        auc_fit = classifier_auc(_vectors(all_humans), _vectors(fitted))
        auc_default = classifier_auc(_vectors(all_humans), _vectors(default))
        assert auc_fit is not None and auc_default is not None
        assert auc_fit < 0.8 and auc_default > 0.9
        assert _run_count(conn, terrain) == before


@pytest.mark.slow
def test_same_seed_same_profile_over_the_cli(terrain: int, database_url: str) -> None:
    args = ["--terrain", TERRAIN, "--human-category", "H1", "--configs", "c1,c2,c3"]
    args += ["--budget", "5", "--runs-per-config", "3", "--seed", "4"]
    run = CliRunner().invoke
    first = run(cli, ["calibrate", *args, "--profile", "cal-a", "--json"])
    assert first.exit_code == 0, first.output
    second = run(cli, ["calibrate", *args, "--profile", "cal-b", "--json"])
    a, b = json.loads(first.output), json.loads(second.output)
    assert a["params"] == b["params"] and a["objective_train"] == b["objective_train"]
    shown = json.loads(run(cli, ["profile", "show", "cal-a"]).output)
    assert shown["terrain"] == TERRAIN and shown["params"] == a["params"]
    fit = shown["fit"]
    assert (
        fit["seed"] == 4
        and fit["budget"] == 5
        and set(fit["ks_train"])
        == {
            "cd",
            "ccd_per_sl",
            "nrd_r",
        }
    )
    assert fit["objective_heldout"] == pytest.approx(sum(fit["ks_heldout"].values()))
    bad = run(cli, ["calibrate", *args[:4], "--human-category", "H9", "--profile", "x"])
    assert bad.exit_code == 2 and "H9" in bad.output
