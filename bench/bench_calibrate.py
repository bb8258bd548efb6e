"""Calibration on the Altona OSM terrain: wall time, evaluations per minute, where time goes.

A throwaway database gets the Altona terrain and its 8 route configurations. There are no
real human runs on Altona, so a stand-in population is generated with known goal-aware
parameters (fov 75°, goal_weight 0.6, the converted default td/rl/inc), 30 runs per
configuration, category H1. `iia calibrate` then runs with 2 of the 8 configurations held
out, i.e. 6 training configurations × 30 runs per evaluation. The full size (100
evaluations) would take far longer than 15 minutes here, so a measured number of
evaluations (default 10) is run and the full size extrapolated linearly (the cost of an
evaluation does not depend on how many came before; it does depend on the parameters, so
the extrapolation is only as good as the sampled parameters are typical).

Baseline, same run: the same kind of run through the public service path
(`service.routing.plan_and_store`, which also reads the stored run back, + `follow_run`).

Usage: .venv/bin/python bench/bench_calibrate.py [evaluations]
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import psycopg

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench.benchlib import ROOT, machine, throwaway_database, write_section
from service.calibrate import (
    CalibrationOptions,
    Generator,
    calibrate,
    generate_population,
)
from service.planner.params import IIAParams

TERRAIN = "altona-bench"
HUMANS = IIAParams(fov_deg=75.0, goal_weight=0.6)
RUNS = 30
FULL_BUDGET = 100
#: Segment cap of the generated runs: the defaults (goal_weight 0) wander for hundreds of
#: segments on Altona (a first attempt with the cap of 500 made 48 runs in 6 minutes).
MAX_SEGMENTS = 40


def main(evaluations: int) -> None:
    from loaders.configs import load_configs
    from loaders.osm import load_osm

    with throwaway_database() as url, psycopg.connect(url) as conn:
        load_osm(conn, TERRAIN, ROOT / "data/osm/altona-walkable.overpass.json")
        load_configs(conn, TERRAIN, ROOT / "data/altona-configs.csv")
        conn.commit()
        t0 = time.perf_counter()
        n_humans = generate_population(conn, TERRAIN, HUMANS, RUNS, category="H1", seed=2013)
        t_humans = time.perf_counter() - t0

        # baseline: runs through the public service path
        from service.follow import follow_run
        from service.routing import RouteRequest, plan_and_store

        base_ids, t0 = [], time.perf_counter()
        for i in range(20):
            req = RouteRequest(
                config="altona-1", seed=i, params=IIAParams(fov_deg=75, goal_weight=0.3)
            )
            run = plan_and_store(conn, TERRAIN, req)
            conn.commit()
            follow_run(conn, int(run["run_id"]))
            base_ids.append(int(run["run_id"]))
        t_base = (time.perf_counter() - t0) / 20
        gen = Generator(conn, TERRAIN)
        cfg = gen.configs(["altona-1"])
        t0 = time.perf_counter()
        gen.generate(gen.resolve(IIAParams(fov_deg=75, goal_weight=0.3)), cfg, 20, 0)
        t_gen = (time.perf_counter() - t0) / 20
        conn.execute("DELETE FROM iia.run WHERE id = ANY(%s)", (base_ids,))
        conn.commit()

        opts = CalibrationOptions(
            "H1",
            budget=evaluations,
            seed=1,
            runs_per_config=RUNS,
            holdout=0.25,
            max_segments=MAX_SEGMENTS,
        )
        t0 = time.perf_counter()
        result = calibrate(conn, TERRAIN, opts)
        wall = time.perf_counter() - t0
        fit, sec = result.fit, result.seconds

        # the metric share of "following": recompute the metrics of one evaluation's runs
        gen2 = Generator(conn, TERRAIN)
        train = gen2.configs(fit["configs_train"])
        kept = gen2.generate(
            gen2.resolve(IIAParams.model_validate(result.params)), train, RUNS, 1, keep=True
        )
        ids = [int(r["run_id"]) for rows in kept.values() for r in rows]
        t0 = time.perf_counter()
        conn.execute("SELECT iia.refresh_run_metrics(%s)", (ids,))
        conn.commit()
        t_metrics_eval = time.perf_counter() - t0
        conn.execute("DELETE FROM iia.run WHERE id = ANY(%s)", (ids,))
        conn.commit()
        left = conn.execute("SELECT count(*) FROM iia.run WHERE category <> 'H1'").fetchone()

    n_eval = fit["evaluations"]
    extra = 2  # held-out evaluations of the best and of the defaults (2 configurations each)
    evals_equiv = n_eval + 1 + extra * 2 / 6  # + the re-evaluation of the best on train
    per_eval = wall / evals_equiv
    full = per_eval * (FULL_BUDGET + 1 + extra * 2 / 6)
    gen_s = sec["planning"] + sec["following"] + sec["metrics"] + sec["cleanup"]
    lines = [
        "## Calibration (bench/bench_calibrate.py)",
        "",
        f"Machine: {machine()}. Altona OSM terrain, 8 route configurations, 2 held out:",
        f"6 training configurations x {RUNS} runs = {6 * RUNS} followed IIA* runs per evaluation.",
        f"Stand-in humans (no real human runs exist on Altona): {n_humans} runs of IIA* with"
        f" fov 75 deg, goal_weight 0.6, converted default td/rl/inc ({t_humans:.0f} s).",
        f"Segment cap of the generated runs: {MAX_SEGMENTS} (with the cap of 500 the wandering"
        " default parameters made 48 runs in 6 minutes; a lower cap bounds hopeless vectors).",
        "",
        f"Measured: {n_eval} evaluations (differential evolution, population {fit['population']})"
        f" + re-evaluation of the best + held-out evaluations: **{wall:.0f} s wall**,"
        f" {per_eval:.1f} s per evaluation, **{60 / per_eval:.2f} evaluations per minute**.",
        f"Extrapolated (linear, not measured): {FULL_BUDGET} evaluations ~ **{full / 60:.0f} min**.",
        "",
        "| where the time goes | s | share |",
        "|---|---|---|",
        f"| planning (plan_iia + store_run) | {sec['planning']:.1f} | {sec['planning'] / gen_s:.0%} |",
        f"| following (follow_run incl. its commit, which computes the metrics) | {sec['following']:.1f} | {sec['following'] / gen_s:.0%} |",
        f"| reading metrics (iia.run_metrics) | {sec['metrics']:.2f} | {sec['metrics'] / gen_s:.1%} |",
        f"| deleting the temporary runs | {sec['cleanup']:.1f} | {sec['cleanup'] / gen_s:.0%} |",
        "",
        f"Metrics alone, recomputed for one evaluation's {len(ids)} runs with"
        f" iia.refresh_run_metrics: {t_metrics_eval:.2f} s ({t_metrics_eval / per_eval:.0%} of an"
        " evaluation; part of the following row above).",
        f"Baseline (same run): a run through the public path plan_and_store + follow_run takes"
        f" {1000 * t_base:.0f} ms, through the calibration's generator {1000 * t_gen:.0f} ms"
        f" (ratio {t_gen / t_base:.2f}); both on altona-1.",
        f"Fit after {n_eval} evaluations: objective train {fit['objective_train']:.3f}"
        f" (defaults {fit['objective_default_train']:.3f}), held-out {fit['objective_heldout']:.3f}"
        f" (defaults {fit['objective_default_heldout']:.3f}); runs left behind: {left[0] if left else '?'}.",
        "Calibrated: "
        + ", ".join(f"{k} {v:.3g}" for k, v in result.params.items())
        + " (truth: fov 75, goal_weight 0.6, td 85.7, rl 28.6, inc 7.6).",
    ]
    write_section("calibrate", lines)
    print("\n".join(lines))


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 10)
