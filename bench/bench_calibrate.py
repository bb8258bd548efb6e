"""Calibration on the Altona OSM terrain with real walks: budget 100, and the in-memory
evaluation against the database evaluation it replaced, in the same run.

A throwaway database gets the Altona terrain and its route configurations, and the three
shipped GPS walks (data/gpx: Hamburg, Lübeck, Stockholm), each on a trace-only terrain,
cut into legs of 400 m (`iia legs`). Then:

1. Baseline, same run: one evaluation of the same parameters on the same SL-matched pairs
   (every leg's first run), once in memory (plan with pgRouting, walk and measure in
   memory; a fresh factory, so nothing is cached) and once through the database as
   before (store the run, follow it into iia.observation, compute the metrics by SQL
   at commit, read them, delete). Ratio = database seconds / in-memory seconds.
2. `calibrate` with budget 100 on Altona against the legs (2 planning workers, 2 runs per
   leg, a third of the legs held out), its wall time and where the time went, and the
   realism of the result on the held-out legs.

Usage: .venv/bin/python bench/bench_calibrate.py [budget]
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import psycopg

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench.benchlib import ROOT, machine, write_section
from service.calibrate import Calibration, CalibrationOptions, calibrate, calibration_start
from service.calibration.db_evaluation import db_evaluate
from service.calibration.factory import RunSpec, run_factory
from service.calibration.inmemory import constant_walker, measurer
from service.calibration.pairs import pairs_for
from service.calibration.walks import load_walks
from service.planner.params import IIAParams
from tests.support.database import fresh_database

TERRAIN = "altona-bench"
WALKS = ("hamburg", "luebeck", "stockholm")
CATEGORY = "LEGS"
PROBE = IIAParams(fov_deg=75.0, goal_weight=0.6, max_segments=40)
MAX_SEGMENTS = 40


def load(conn: psycopg.Connection) -> list[str]:
    """Altona with its configurations and the three walks cut into legs; the walk terrains."""
    from loaders.configs import load_configs
    from loaders.observation_files import Job, load_jobs, terrain
    from loaders.observations import RunMeta
    from loaders.osm import load_osm
    from service.legs import LegOptions, cut_legs
    from service.trace_terrains import create_trace_terrain, utm_of_gpx

    load_osm(conn, TERRAIN, ROOT / "data/osm/altona-walkable.overpass.json")
    load_configs(conn, TERRAIN, ROOT / "data/altona-configs.csv")
    conn.commit()
    names = []
    for w in WALKS:
        gpx = ROOT / "data" / "gpx" / f"{w}-walk.gpx"
        name = f"{w}-walks"
        create_trace_terrain(conn, name, utm_of_gpx(gpx))
        conn.commit()
        load_jobs(conn, terrain(conn, name), [Job(gpx, RunMeta("WALK", w))])
        cut_legs(conn, name, "WALK", CATEGORY, LegOptions(leg_m=400.0))
        conn.commit()
        names.append(name)
    return names


def walk_values(result: Calibration) -> dict[str, float]:
    """The walk stage's fitted values of a calibration."""
    walker = result.fit["walker"]
    out = {}
    for key in result.fit["bounds"]:
        part, name = key.split(".", 1) if "." in key else ("", key)
        if part in ("locomotion", "sensor") and walker.get(part):
            out[key] = float(walker[part][name])
    return out


def main(budget: int) -> None:
    with fresh_database("iia_bench") as url, psycopg.connect(url) as conn:
        t0 = time.perf_counter()
        walk_terrains = load(conn)
        t_load = time.perf_counter() - t0
        gps = measurer(conn, "gps")
        bot = constant_walker()
        walks = [w for t in walk_terrains for w in load_walks(conn, t, CATEGORY, gps)]

        # 1. one evaluation in memory and through the database, on the same pairs
        with run_factory(conn, TERRAIN) as factory:
            pairs, _ = pairs_for(conn, factory.db, walks, 1, 0)
            params = factory.resolve(PROBE)
            t0 = time.perf_counter()
            memory = factory.measure(RunSpec("probe", params, bot), pairs, 0, gps)
            t_memory = time.perf_counter() - t0
            mem_sec = dict(factory.seconds)
        with run_factory(conn, TERRAIN) as factory:
            db_sec: dict[str, float] = {}
            t0 = time.perf_counter()
            stored = db_evaluate(factory, pairs, params, 0, bot, db_sec, gps)
            t_db = time.perf_counter() - t0
        worst = max(abs(a[m] - b[m]) for a, b in zip(memory, stored, strict=True) for m in a)

        # 2. calibration, budget `budget`
        start, walker = calibration_start(conn, TERRAIN, walk_terrains)
        opts = CalibrationOptions(
            CATEGORY,
            human_terrains=tuple(walk_terrains),
            budget=budget,
            seed=1,
            runs_per_walk=2,
            max_segments=MAX_SEGMENTS,
            start=start,
            walker=walker,
            measurer=gps,
            workers=2,
        )
        t0 = time.perf_counter()
        result = calibrate(conn, TERRAIN, opts, connect=lambda: psycopg.connect(url))
        wall = time.perf_counter() - t0
        fit, sec = result.fit, result.seconds
        real = fit["heldout_realism"]
        left = conn.execute(
            "SELECT count(*) FROM iia.run WHERE category <> %s AND category <> 'WALK'", (CATEGORY,)
        ).fetchone()

    rest_mem = t_memory - mem_sec["planning"]
    rest_db = t_db - db_sec.get("planning", 0.0)
    lines = [
        "## Calibration (bench/bench_calibrate.py)",
        "",
        f"Machine: {machine()}. Altona OSM terrain; humans: the three shipped GPS walks"
        f" (Hamburg, Lübeck, Stockholm), each on a trace-only terrain, cut into legs of 400 m:"
        f" {len(walks)} legs ({t_load:.0f} s to load). Generated runs on Altona pairs whose"
        " straight line matches each leg's; every trace measured with `gps` (stops removed,"
        " smoothed, resampled every 5 m).",
        "",
        f"**One evaluation, same run** ({len(pairs)} runs of fov 75°, goal_weight 0.6, cap"
        f" {MAX_SEGMENTS}, walked by the constant-speed bot, the same pairs and seeds): in memory **{t_memory:.1f} s** (planning"
        f" {mem_sec['planning']:.1f}, walking {mem_sec['following']:.2f}, measuring"
        f" {mem_sec['measuring']:.2f}); through the database as before **{t_db:.1f} s**"
        f" (planning + storing {db_sec.get('planning', 0):.1f}, following and SQL metrics at"
        f" commit {db_sec.get('following', 0):.1f}, reading {db_sec.get('metrics', 0):.2f},"
        f" deleting {db_sec.get('cleanup', 0):.1f}): **ratio {t_db / t_memory:.1f}x**; without"
        f" the planning, which both do alike, {rest_db:.1f} s against {rest_mem:.2f} s"
        f" (**{rest_db / rest_mem:.0f}x**). The metrics of both agree to {worst:.1e}.",
        "",
        f"**Calibration, budget {budget}** ({fit['evaluations']} evaluations, 2 planning"
        f" workers, {opts.runs_per_walk} runs per leg, {len(fit['walks_train'])} legs fitted,"
        f" {len(fit['walks_heldout'])} held out): **{wall / 60:.1f} min wall**"
        f" ({wall / max(fit['evaluations'], 1):.1f} s per evaluation); {fit['counts']['plans']}"
        f" plans ({fit['counts']['cache_hits']} cache hits), planning {sec['planning']:.0f} s"
        f" summed over the workers, walking {sec['following']:.0f} s, measuring"
        f" {sec['measuring']:.0f} s. Objective (sum of 4 KS distances) train"
        f" {fit['objective_train']:.2f} (start {fit['objective_start_train']:.2f}), held-out"
        f" {fit['objective_heldout']:.2f} (start {fit['objective_start_heldout']:.2f}); runs"
        f" left behind: {left[0] if left else '?'}.",
        "Calibrated: "
        + ", ".join(
            f"{k} {v:.3g}" if isinstance(v, float) else f"{k} {v}" for k, v in result.params.items()
        )
        + "; walker "
        + ", ".join(f"{k} {v:.3g}" for k, v in walk_values(result).items())
        + ".",
        f"Held-out legs ({real['walks']}): classifier AUC calibrated"
        f" {real['calibrated']['auc']['auc']:.2f} [{real['calibrated']['auc']['lower']:.2f}–"
        f"{real['calibrated']['auc']['upper']:.2f}], start {real['start']['auc']['auc']:.2f};"
        f" share inside all tolerance bands {real['calibrated']['in_all_tolerance_bands']:.2f}"
        f" (the legs' own ceiling {real['ceiling']:.2f}).",
    ]
    write_section("calibrate", lines)
    print("\n".join(lines))


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 100)
