"""Calibration of IIA* (and of the walker) to the human walks of a category
(docs/calibration.md).

The humans are the runs of a category on any terrain — the calibration terrain, another
one, or a trace-only terrain — one run per route configuration being as good as many
(`service.calibration.walks`). Beside every human walk stand `runs_per_walk` generated runs
on the calibration terrain: on the walk's own route configuration, or on pairs whose
straight line matches the walk's (`service.calibration.pairs`). An evaluation plans them
with pgRouting (cached, `service.calibration.factory`), walks and measures them in memory
through the same measurement as the humans, and scores the sum over the compared metrics
of the KS distance to the training walks (`service.calibration.objective`). Seeds are fixed
per (seed, run), so the objective is a deterministic function of the parameters and the
same seed gives the same profile. Whole walks are held out and the fit reported on them.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import psycopg

from service.calibration.factory import Connect, RunFactory, RunSpec, run_factory
from service.calibration.inmemory import Measurer, RouteWalker, Walker, constant_walker
from service.calibration.objective import (
    COMPARED_METRICS,
    Evaluator,
    held_out_realism,
    objective_value,
)
from service.calibration.pairs import Pair, pairs_for
from service.calibration.search import Progress, search_stage, stage_evaluations
from service.calibration.space import (
    ROUTE_PARAMS,
    Stage,
    route_dims,
    route_params,
    split_budget,
    walk_dims,
    walk_values,
)
from service.calibration.walks import HoldoutBy, Walk, load_walks, split_walks, usable
from service.db import end_read
from service.errors import InvalidInput
from service.planner.params import IIAParams


@dataclass(frozen=True)
class CalibrationOptions:
    """What to fit and how hard to try."""

    category: str
    human_terrains: Sequence[str] = ()  # where the humans are; none: the calibration terrain
    configs: Sequence[str] | None = None  # only walks of these route configurations
    budget: int = 100
    seed: int = 0
    runs_per_walk: int = 2
    holdout: float = 1.0 / 3.0
    holdout_by: HoldoutBy = "run"
    heldout_runs: Sequence[int] | None = None  # hold out exactly these walks (run ids)
    metrics: Sequence[str] = COMPARED_METRICS
    start: IIAParams = field(default_factory=IIAParams)
    max_segments: int = 500
    walker: Walker = field(default_factory=constant_walker)
    measurer: Measurer = field(default_factory=Measurer)
    sl_tolerance: float = 0.1
    workers: int = 1
    search: Sequence[str] | None = None  # route-stage parameters to search (None: all)


@dataclass
class Calibration:
    """The calibrated parameters and the fit statistics stored with the profile."""

    params: dict[str, Any]
    fit: dict[str, Any]
    seconds: dict[str, float] = field(default_factory=dict)
    walker: Walker | None = None


def prepare(
    conn: psycopg.Connection, factory: RunFactory, opts: CalibrationOptions, terrain: str
) -> tuple[list[Walk], list[Walk], list[Pair], dict[str, Any]]:
    """Train walks, held-out walks, the pairs of both, and what was left out and why."""
    walks = [
        w
        for t in opts.human_terrains or [terrain]
        for w in load_walks(conn, t, opts.category, opts.measurer, configs=opts.configs)
    ]
    good, bad = usable(walks)
    pairs, unmatched = pairs_for(
        conn, factory.db, good, opts.runs_per_walk, opts.seed, tolerance=opts.sl_tolerance
    )
    matched = [w for w in good if w not in unmatched]
    if len(matched) < 2:
        raise InvalidInput(
            f"calibration needs at least 2 walks of category {opts.category!r} with metrics"
            f" that fit on terrain {terrain!r}; found {len(matched)} (of {len(walks)} runs:"
            f" {len(bad)} without metrics, {len(unmatched)} longer than the terrain allows)",
            field="human_category",
        )
    if opts.heldout_runs is not None:
        chosen = set(opts.heldout_runs)
        train = [w for w in matched if w.run_id not in chosen]
        held = [w for w in matched if w.run_id in chosen]
    else:
        train, held = split_walks(matched, opts.seed, opts.holdout, opts.holdout_by)
    left_out = {
        "without_metrics": [w.run_id for w in bad],
        "unmatched": [w.run_id for w in unmatched],
    }
    return train, held, pairs, left_out


def calibrate(
    conn: psycopg.Connection,
    terrain: str,
    opts: CalibrationOptions,
    progress: Progress | None = None,
    *,
    connect: Connect | None = None,
) -> Calibration:
    """Search the parameters whose generated runs fit the category's human walks."""
    t_start = time.perf_counter()
    with run_factory(conn, terrain, connect=connect, workers=opts.workers) as factory:
        train, held, pairs, left_out = prepare(conn, factory, opts, terrain)
        ev = Evaluator(factory, pairs, seed=opts.seed, measurer=opts.measurer, metrics=opts.metrics)
        defaults = factory.resolve(IIAParams(max_segments=opts.max_segments))
        start = replace(factory.resolve(opts.start), max_segments=opts.max_segments)
        dims = route_dims(defaults, start, opts.search)

        def route_objective(x: np.ndarray) -> float:
            gen = RunSpec("candidate", route_params(start, dims, x), opts.walker)
            return objective_value(ev.distances(gen, train))

        walker = opts.walker
        wdims = walk_dims(walker) if isinstance(walker, RouteWalker) else []
        budgets = split_budget(opts.budget, 2 if wdims else 1)
        stages = [Stage("route", dims, budgets[0], route_objective)]
        total = sum(stage_evaluations(b) for b in budgets)
        trace: list[float] = []
        best = route_params(start, dims, search_stage(stages[0], opts.seed, trace, progress, total))
        if wdims:
            assert isinstance(walker, RouteWalker)
            base = walker

            def walk_objective(x: np.ndarray) -> float:
                gen = RunSpec("candidate", best, base.with_values(walk_values(wdims, x)))
                return objective_value(ev.distances(gen, train))

            stages.append(Stage("walk", wdims, budgets[1], walk_objective))
            walker = base.with_values(
                walk_values(wdims, search_stage(stages[1], opts.seed, trace, progress, total))
            )

        fitted = RunSpec("calibrated", best, walker)
        first = RunSpec("start", start, opts.walker)
        ks_train = ev.distances(fitted, train)
        ks_held = ev.distances(fitted, held) if held else {}
        ks_start_held = ev.distances(first, held) if held else {}
        heldout = held_out_realism(ev, held, fitted, first, opts.seed)
        seconds = {**factory.seconds, "total": time.perf_counter() - t_start}
        counts = {"plans": factory.plans, "cache_hits": factory.cache_hits}
    params: dict[str, Any] = {d.name: float(getattr(best, d.name)) for d in dims}
    params["max_segments"] = opts.max_segments
    params["patience_mode"] = best.patience_mode  # explicit: the same routes on any terrain
    kept = (
        *ROUTE_PARAMS,
        "route_noise_length",
        *(["patience"] if best.patience_mode != "off" else []),
    )
    for name in kept:  # the unsearched ones: the start's
        params.setdefault(name, float(getattr(best, name)))
    fit = {
        "human_category": opts.category,
        "human_terrains": list(opts.human_terrains or [terrain]),
        "terrain": terrain,
        "objective": "sum over metrics of the two-sample KS distance (pooled walks)",
        "metrics": list(opts.metrics),
        "measurement": opts.measurer.name,
        "walker": walker.describe(),
        "walker_start": opts.walker.describe(),
        "heldout_realism": heldout,
        "objective_train": objective_value(ks_train),
        "objective_heldout": objective_value(ks_held) if held else None,
        "objective_start_train": trace[0] if trace else None,
        "objective_start_heldout": objective_value(ks_start_held) if held else None,
        "ks_train": ks_train,
        "ks_heldout": ks_held or None,
        "walks_train": [w.run_id for w in train],
        "walks_heldout": [w.run_id for w in held],
        "holdout_by": opts.holdout_by,
        "left_out": left_out,
        "pairs": "route configuration" if all(p.config_id for p in pairs) else "SL-matched",
        "budget": opts.budget,
        "evaluations": len(trace),
        "stages": [
            {"name": s.name, "budget": s.budget, "params": [d.name for d in s.dims]} for s in stages
        ],
        "seed": opts.seed,
        "runs_per_walk": opts.runs_per_walk,
        "optimiser": "scipy.optimize.differential_evolution (best1bin, Latin hypercube init,"
        " x0 = the start, polish off)",
        "bounds": {d.name: [d.lower, d.upper] for d in [*dims, *wdims]},
        "start": {d.name: d.start for d in [*dims, *wdims]},
        "counts": counts,
        "trace": trace,
    }
    return Calibration(params, fit, seconds, walker)


def calibration_start(
    conn: psycopg.Connection,
    terrain: str,
    human_terrains: Sequence[str] = (),
    *,
    profile: str | None = None,
    sensor: bool | None = None,
) -> tuple[IIAParams, RouteWalker]:
    """Where a calibration starts: a profile's IIA* parameters, locomotion and sensor (e.g.
    one written by `iia fit locomotion`), else the dissertation's parameters with the
    terrain's walker (`service.locomotion.default_locomotion`: the human walker on a
    real-world terrain, the `ut2004` bot on a UT2004 map, the constant bot on other frames).
    `sensor`: True adds the default sensor model when the start has none, False drops it;
    None (default) keeps the profile's, or adds one when any human terrain is a real-world
    one (its walks were recorded by GPS)."""
    from service.locomotion import terrain_locomotion
    from service.profiles import merge_params, profile_walk, usable_profile
    from service.sensor import SensorParams
    from service.terrains import real_world, terrain_id

    tid = terrain_id(conn, terrain)
    srids = [
        int(r[0])
        for r in conn.execute(
            "SELECT srid FROM iia.terrain WHERE name = ANY(%s)",
            (list(human_terrains or [terrain]),),
        ).fetchall()
    ]
    own = conn.execute("SELECT srid, unit_m FROM iia.terrain WHERE id = %s", (tid,)).fetchone()
    assert own is not None
    params, loco, sens = IIAParams(), None, None
    if profile is not None:
        stored = usable_profile(conn, profile, tid)
        params = merge_params(stored, IIAParams())
        loco, sens = profile_walk(stored)
    end_read(conn)
    loco = terrain_locomotion(loco, real_world(int(own[0])), float(own[1]))
    gps = any(real_world(s) for s in srids)
    if sensor is True or (sensor is None and sens is None and profile is None and gps):
        sens = sens or SensorParams()
    elif sensor is False:
        sens = None
    return params, RouteWalker(loco, sens)
