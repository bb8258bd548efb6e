"""Calibration against a known generator: IIA* runs with known parameters stand in for the
humans on a 30 × 30 grid. The in-memory evaluation equals the database evaluation; a
category with one run per configuration calibrates; so does one recorded on a trace-only
terrain in other units (SL-matched pairs); whole walks are held out and reported; the
same seed gives the same profile; only the profile is left behind.

What the small budgets can show: that the search leaves the badly fitting defaults for
parameters that fit held-out walks clearly better (the defaults wander: KS near 1 on CD).
They cannot show that the parameters themselves are recovered (several sets fit equally
well) or how a full budget converges; bench/bench_calibrate.py runs that on Altona.
"""

from __future__ import annotations

import json
import math

import numpy as np
import psycopg
import pytest
from scipy.stats import ks_2samp
from typer.testing import CliRunner

from service.calibrate import CalibrationOptions, calibrate
from service.calibration.db_evaluation import db_evaluate
from service.calibration.factory import RunSpec, run_factory
from service.calibration.inmemory import Measurer
from service.calibration.objective import weighted_ks
from service.calibration.pairs import config_pairs, pairs_for
from service.calibration.walks import Walk, load_walks, split_walks
from service.cli.main import app as cli
from service.planner.params import IIAParams
from tests.support.calibration import (
    GRID_UNIT_M,
    TRACE_ONLY,
    TRUE_PARAMS,
    WALKER,
    calibration_grid,
    trace_only_humans,
)

TERRAIN = "calib-grid"


@pytest.fixture(scope="module")
def terrain(database_url: str) -> int:
    return calibration_grid(database_url, TERRAIN)


def test_weighted_ks_is_scipy_ks_for_one_group_and_weighs_groups_equally() -> None:
    rng = np.random.default_rng(3)
    a, b = rng.normal(0, 1, 40), rng.normal(0.5, 1.3, 25)
    assert weighted_ks([a], [b]) == pytest.approx(ks_2samp(a, b).statistic)
    # group 1 has 1 value in a but 3 in b; with equal group weights the samples are equal
    assert weighted_ks([[1.0], [5.0, 6.0]], [[1.0, 1.0, 1.0], [5.0, 6.0]]) == 0.0
    assert ks_2samp([1.0, 5.0, 6.0], [1.0, 1.0, 1.0, 5.0, 6.0]).statistic == pytest.approx(
        3 / 5 - 1 / 3
    )
    assert weighted_ks([[0.0, np.nan]], [[1.0]]) == 1.0


def _runs(conn: psycopg.Connection) -> int:
    row = conn.execute("SELECT count(*) FROM iia.run").fetchone()
    assert row is not None
    return int(row[0])


@pytest.mark.slow
def test_in_memory_evaluation_equals_the_database_evaluation(
    terrain: int, database_url: str
) -> None:
    with psycopg.connect(database_url) as conn, run_factory(conn, TERRAIN) as factory:
        before = _runs(conn)
        pairs = config_pairs(conn, factory.db, 2, ["c1", "c3"])
        for params in (None, factory.resolve(TRUE_PARAMS)):
            gen = RunSpec("g", params, WALKER)
            memory = factory.measure(gen, pairs, 5, Measurer())
            stored = db_evaluate(factory, pairs, params, 5, WALKER)
            assert len(memory) == len(stored) == 4
            for a, b in zip(memory, stored, strict=True):
                for m, v in a.items():
                    assert v == pytest.approx(b[m], rel=1e-9, abs=1e-12), m
        assert factory.cache_hits > 0  # the database evaluation re-used the cached plans
        assert _runs(conn) == before


def test_holdout_takes_whole_groups_of_walks() -> None:
    def walk(i: int, subject: str) -> Walk:
        return Walk(i, 1, 1.0, None, None, subject, 1.0)

    walks = [walk(i, f"w{i % 3}") for i in range(12)]
    train, held = split_walks(walks, 4, 1 / 3, "subject")
    assert len({w.subject for w in held}) == 1 and len(held) == 4
    assert not {w.subject for w in held} & {w.subject for w in train}
    train, held = split_walks(walks, 4, 1 / 3, "run")
    assert len(held) == 4 and len(train) == 8
    assert split_walks(walks, 4, 0.0, "run") == (walks, [])


@pytest.mark.slow
def test_calibration_with_one_run_per_configuration(terrain: int, database_url: str) -> None:
    with psycopg.connect(database_url) as conn:
        before = _runs(conn)
        opts = CalibrationOptions("S1", budget=10, seed=1, runs_per_walk=2, walker=WALKER)
        result = calibrate(conn, TERRAIN, opts)
        assert _runs(conn) == before  # nothing stored
    fit = result.fit
    assert fit["evaluations"] == 10 and fit["pairs"] == "route configuration"
    assert len(fit["walks_heldout"]) == 4 and len(fit["walks_train"]) == 8
    assert not set(fit["walks_heldout"]) & set(fit["walks_train"])
    assert fit["objective_train"] == pytest.approx(min(fit["trace"]))
    assert fit["objective_heldout"] == pytest.approx(sum(fit["ks_heldout"].values()))
    # the seeds and the split follow the walks' run ids, which depend on what else the
    # database holds: on 8 training walks the fit always leaves the wandering start far
    # behind; on 4 held-out walks (KS in steps of 1/4) it is better or as good
    assert fit["objective_train"] < fit["objective_start_train"] - 0.5
    assert fit["objective_heldout"] <= fit["objective_start_heldout"]
    assert set(fit["ks_train"]) == {"cd", "ccd_per_sl", "nrd_r", "hrl"}
    assert fit["counts"]["cache_hits"] > 0  # the best's re-evaluation on train was cached
    real = fit["heldout_realism"]  # the realism report's numbers on the held-out walks
    assert real["walks"] == 4 and 0 <= real["ceiling"] <= 1
    for label in ("calibrated", "start"):
        auc = real[label]["auc"]
        assert 0 <= auc["lower"] <= auc["auc"] <= auc["upper"] <= 1
        assert set(real[label]["ks"]) == {"cd", "ccd_per_sl", "nrd_r", "hrl"}
    assert sum(real["calibrated"]["ks"].values()) == pytest.approx(fit["objective_heldout"])


@pytest.mark.slow
def test_calibration_across_terrains_from_a_trace_only_terrain(
    terrain: int, database_url: str
) -> None:
    trace_only_humans(database_url, TERRAIN)
    with psycopg.connect(database_url) as conn:
        walks = load_walks(conn, TRACE_ONLY, "S1", Measurer())
        grid = load_walks(conn, TERRAIN, "S1", Measurer())
        # the same walks in metres on the trace-only terrain: the same comparable metrics
        by_subject = {w.subject: w for w in walks}
        for g in grid:
            w = by_subject[f"walk{g.run_id}"]
            assert w.sl_m == pytest.approx(g.sl_m) and w.config is None
            for m, v in g.metrics.items():
                assert w.metrics[m] == pytest.approx(v, rel=1e-9), m
        with run_factory(conn, TERRAIN) as factory:
            pairs, unmatched = pairs_for(conn, factory.db, walks, 2, 3)
        assert not unmatched and len(pairs) == 2 * len(walks)
        for p in pairs:
            sl = math.dist(p.start_xyz, p.dest_xyz) * GRID_UNIT_M
            assert sl == pytest.approx(by_subject_run(walks, p.walk).sl_m, rel=0.4)
        opts = CalibrationOptions(
            "S1", human_terrains=(TRACE_ONLY,), budget=10, seed=2, runs_per_walk=2, walker=WALKER
        )
        fit = calibrate(conn, TERRAIN, opts).fit
    assert fit["pairs"] == "SL-matched" and fit["human_terrains"] == [TRACE_ONLY]
    assert len(fit["walks_heldout"]) == 4
    # the seeds and the split follow the walks' run ids, which depend on what else the
    # database holds: on 8 training walks the fit always leaves the wandering start far
    # behind; on 4 held-out walks (KS in steps of 1/4) it is better or as good
    assert fit["objective_train"] < fit["objective_start_train"] - 0.5
    assert fit["objective_heldout"] <= fit["objective_start_heldout"]


def by_subject_run(walks: list[Walk], run_id: int | None) -> Walk:
    return next(w for w in walks if w.run_id == run_id)


@pytest.mark.slow
def test_same_seed_same_profile_over_the_cli(terrain: int, database_url: str) -> None:
    args = ["--terrain", TERRAIN, "--human-category", "S1", "--budget", "5"]
    args += ["--runs-per-walk", "1", "--seed", "4", "--workers", "2"]
    run = CliRunner().invoke
    first = run(cli, ["calibrate", *args, "--profile", "cal-a", "--json"])
    assert first.exit_code == 0, first.output
    second = run(cli, ["calibrate", *args, "--profile", "cal-b", "--json", "--workers", "1"])
    a, b = json.loads(first.output), json.loads(second.output)
    assert a["params"] == b["params"] and a["objective_train"] == b["objective_train"]
    assert a["walks_heldout"] == b["walks_heldout"] and len(a["walks_heldout"]) == 4
    shown = json.loads(run(cli, ["profile", "show", "cal-a"]).output)
    assert shown["terrain"] == TERRAIN and shown["params"] == a["params"]
    assert shown["fit"]["seed"] == 4 and shown["fit"]["budget"] == 5
    text = run(cli, ["calibrate", *args, "--profile", "cal-c"])
    assert text.exit_code == 0 and "8 walks fitted, 4 held out" in text.output
    bad = run(cli, ["calibrate", *args[:2], "--human-category", "H9", "--profile", "x"])
    assert bad.exit_code == 2 and "H9" in bad.output
    assert IIAParams.model_validate(a["params"]).max_segments == 500
