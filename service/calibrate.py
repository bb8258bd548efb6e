"""Calibration of IIA* to the human runs of a category (docs/calibration.md).

An *evaluation* plans `runs_per_config` IIA* routes per route configuration with the
planner functions over one connection, follows them (`service.follow.follow_run`, whose
commit computes the stored metrics), reads their metrics from `iia.run_metrics` and deletes
the runs again. The objective is the sum, over the compared metrics (CD, CCD per unit of
straight-line distance, NRD R), of the two-sample Kolmogorov–Smirnov distance between the
human and the generated values, each configuration weighted equally. Seeds are fixed per
(seed, configuration, run), so the objective is a deterministic function of the parameters
(common random numbers) and the same seed gives the same profile. scipy's
differential_evolution searches td, fov_deg, rl, inc and goal_weight from the defaults;
part of the configurations is held out and the fit reported on them.
"""

from __future__ import annotations

import math
import random
import time
import zlib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import psycopg
from psycopg.rows import dict_row
from scipy.optimize import differential_evolution
from scipy.stats import qmc

from service.errors import InvalidInput, NotConnected
from service.locomotion import LocomotionParams
from service.planner.iia import Plan, plan_astar, plan_iia
from service.planner.params import IIAParams, ResolvedParams, resolve
from service.planner.queries import XYZ, PlannerDb
from service.runs import store_run
from service.sensor import SensorParams
from service.terrains import terrain_id

#: The metrics the objective compares, each comparable across sampling rates and route lengths.
COMPARED_METRICS: tuple[str, ...] = ("cd", "ccd_per_sl", "nrd_r")
#: The searched parameters, in the order of the optimiser's vector.
SEARCHED: tuple[str, ...] = ("td", "fov_deg", "rl", "inc", "goal_weight")
#: Category of the temporary runs of an evaluation (deleted when it ends).
TEMP_CATEGORY = "CALIBRATION"

Progress = Callable[[int, int, float], None]


@dataclass(frozen=True)
class FollowOptions:
    """How generated routes are followed into observations (service.follow.follow_run;
    locomotion None: the terrain's walker, sensor None: none)."""

    speed: float | None = None
    dt_ms: int = 250
    jitter_ms: float = 0.0
    smooth_radius: float = 0.0
    locomotion: LocomotionParams | None = None
    sensor: SensorParams | None = None

    def as_dict(self) -> dict[str, Any]:
        """As JSON-ready values (the walker and sensor as their fields)."""
        out: dict[str, Any] = {
            k: getattr(self, k) for k in ("speed", "dt_ms", "jitter_ms", "smooth_radius")
        }
        for k in ("locomotion", "sensor"):
            model = getattr(self, k)
            out[k] = model.model_dump() if model is not None else None
        return out


@dataclass(frozen=True)
class ConfigRef:
    id: int
    name: str
    start: int
    dest: int
    start_xyz: XYZ
    dest_xyz: XYZ


def comparable(row: Mapping[str, Any]) -> dict[str, float]:
    """The compared metrics of a run's metric row: CD, CCD / SL (radians per unit), NRD R."""

    def num(v: Any) -> float:
        return float(v) if v is not None else math.nan

    sl = num(row.get("straight_line_distance"))
    ccd = num(row.get("ccd"))
    return {
        "cd": num(row.get("cd")),
        "ccd_per_sl": ccd / sl if sl > 0 else math.nan,
        "nrd_r": num(row.get("nrd_r")),
        "hrl": num(row.get("hrl")),
    }


def weighted_ks(a: Sequence[Sequence[float]], b: Sequence[Sequence[float]]) -> float:
    """Two-sample KS distance between two samples made of groups (configurations), every
    group weighing the same in each sample (weight 1 / (groups · group size) per value);
    NaNs are dropped. With one group it is the ordinary KS statistic."""

    def ecdf_parts(groups: Sequence[Sequence[float]]) -> tuple[np.ndarray, np.ndarray]:
        vals, wts = [], []
        kept = [np.asarray(g, dtype=float) for g in groups]
        kept = [g[~np.isnan(g)] for g in kept]
        kept = [g for g in kept if len(g)]
        for g in kept:
            vals.append(g)
            wts.append(np.full(len(g), 1.0 / (len(kept) * len(g))))
        if not vals:
            return np.empty(0), np.empty(0)
        v, w = np.concatenate(vals), np.concatenate(wts)
        order = np.argsort(v, kind="stable")
        return v[order], np.cumsum(w[order])

    va, ca = ecdf_parts(a)
    vb, cb = ecdf_parts(b)
    if not len(va) or not len(vb):
        return 1.0
    x = np.union1d(va, vb)
    fa = np.concatenate([[0.0], ca])[np.searchsorted(va, x, side="right")]
    fb = np.concatenate([[0.0], cb])[np.searchsorted(vb, x, side="right")]
    return float(np.max(np.abs(fa - fb)))


def by_metric(
    rows: Mapping[int, Sequence[Mapping[str, Any]]], metrics: Sequence[str] = COMPARED_METRICS
) -> dict[str, list[list[float]]]:
    """{metric: [values of config 1, values of config 2, …]} from metric rows per config."""
    out: dict[str, list[list[float]]] = {m: [] for m in metrics}
    for cid in sorted(rows):
        vals = [comparable(r) for r in rows[cid]]
        for m in metrics:
            out[m].append([v[m] for v in vals])
    return out


def run_seed(seed: int, config: str, r: int) -> int:
    """The planning seed of run r of a configuration: fixed per (seed, configuration, r)."""
    return zlib.crc32(f"{seed}/{config}/{r}".encode())


class Generator:
    """Plans, follows and measures runs on one terrain over one connection, and times it."""

    def __init__(
        self, conn: psycopg.Connection, terrain: str, follow: FollowOptions | None = None
    ) -> None:
        self.conn = conn
        self.terrain = terrain
        self.tid = terrain_id(conn, terrain)
        self.db = PlannerDb(conn, self.tid)
        self.follow = follow or FollowOptions()
        self.seconds = {"planning": 0.0, "following": 0.0, "metrics": 0.0, "cleanup": 0.0}
        self.runs = 0
        conn.commit()

    def configs(self, names: Sequence[str] | None = None) -> list[ConfigRef]:
        """The named route configurations (all of the terrain when None), by name."""
        rows = self.conn.execute(
            "SELECT id, name, start_id, dest_id FROM iia.route_config WHERE terrain_id = %s"
            " AND (%s::text[] IS NULL OR name = ANY(%s::text[])) ORDER BY name",
            (
                self.tid,
                None if names is None else list(names),
                None if names is None else list(names),
            ),
        ).fetchall()
        found = {str(r[1]) for r in rows}
        missing = [n for n in names or [] if n not in found]
        if missing:
            raise InvalidInput(
                f"no route configuration {missing[0]!r} on terrain {self.terrain!r}",
                field="configs",
            )
        out = []
        for cid, name, s, d in rows:
            if not self.db.connected(int(s), int(d)):
                raise NotConnected(
                    f"route configuration {name!r} is not connected", field="configs"
                )
            out.append(
                ConfigRef(
                    int(cid),
                    str(name),
                    int(s),
                    int(d),
                    self.db.position(int(s)),
                    self.db.position(int(d)),
                )
            )
        self.conn.commit()
        return out

    def resolve(self, params: IIAParams) -> ResolvedParams:
        return resolve(params, self.db.frame.unit_m, real_world=self.db.frame.real_world)

    def generate(
        self,
        params: ResolvedParams | None,
        configs: Sequence[ConfigRef],
        runs_per_config: int,
        seed: int,
        *,
        category: str = TEMP_CATEGORY,
        keep: bool = False,
        extra: Mapping[str, Any] | None = None,
    ) -> dict[int, list[dict[str, Any]]]:
        """Metric rows per configuration id of `runs_per_config` followed runs per configuration
        (params None: A*, one run per configuration). The runs are deleted unless `keep`."""
        ids: list[int] = []
        try:
            for c in configs:
                for r in range(1 if params is None else runs_per_config):
                    ids.append(self._one(params, c, run_seed(seed, c.name, r), category, extra))
            t0 = time.perf_counter()
            with self.conn.cursor(row_factory=dict_row) as cur:
                rows = cur.execute(
                    "SELECT * FROM iia.run_metrics WHERE run_id = ANY(%s) ORDER BY run_id", (ids,)
                ).fetchall()
            self.conn.commit()
            self.seconds["metrics"] += time.perf_counter() - t0
        finally:
            if not keep and ids:
                t0 = time.perf_counter()
                self.conn.rollback()
                self.conn.execute("DELETE FROM iia.run WHERE id = ANY(%s)", (ids,))
                self.conn.commit()
                self.seconds["cleanup"] += time.perf_counter() - t0
        out: dict[int, list[dict[str, Any]]] = {c.id: [] for c in configs}
        for row in rows:
            out[int(row["route_config_id"])].append(row)
        return out

    def _one(
        self,
        params: ResolvedParams | None,
        c: ConfigRef,
        seed: int,
        category: str,
        extra: Mapping[str, Any] | None,
    ) -> int:
        from service.follow import follow_run

        t0 = time.perf_counter()
        plan: Plan
        if params is None:
            plan = plan_astar(self.db, c.start, c.dest, c.start_xyz, c.dest_xyz)
            stored: dict[str, Any] = {"algorithm": "astar"}
        else:
            plan = plan_iia(self.db, c.start, c.dest, c.start_xyz, c.dest_xyz, params, seed)
            stored = {"algorithm": "iia", **params.as_dict()}
        stored.update(extra or {})
        run_id = store_run(
            self.conn,
            terrain_id=self.tid,
            srid=self.db.frame.srid,
            category=category,
            source="astar" if params is None else "iia",
            route_config_id=c.id,
            params=stored,
            seed=None if params is None else seed,
            plan=plan,
        )
        t1 = time.perf_counter()
        f = self.follow
        follow_run(
            self.conn,
            run_id,
            speed=f.speed,
            dt_ms=f.dt_ms,
            jitter_ms=f.jitter_ms,
            smooth_radius=f.smooth_radius,
            seed=seed,
            locomotion=f.locomotion,
            sensor=f.sensor,
        )
        t2 = time.perf_counter()
        self.seconds["planning"] += t1 - t0
        self.seconds["following"] += t2 - t1
        self.runs += 1
        return run_id


def human_rows(
    conn: psycopg.Connection, tid: int, category: str, config_ids: Sequence[int]
) -> dict[int, list[dict[str, Any]]]:
    """Metric rows of the category's runs per configuration id."""
    with conn.cursor(row_factory=dict_row) as cur:
        rows = cur.execute(
            "SELECT * FROM iia.run_metrics WHERE terrain_id = %s AND category = %s"
            " AND route_config_id = ANY(%s) ORDER BY run_id",
            (tid, category, list(config_ids)),
        ).fetchall()
    out: dict[int, list[dict[str, Any]]] = {c: [] for c in config_ids}
    for r in rows:
        out[int(r["route_config_id"])].append(r)
    return out


def distances(
    humans: Mapping[int, Sequence[Mapping[str, Any]]],
    generated: Mapping[int, Sequence[Mapping[str, Any]]],
    metrics: Sequence[str] = COMPARED_METRICS,
) -> dict[str, float]:
    """Config-weighted KS distance per metric between human and generated metric rows."""
    ids = sorted(set(humans) & set(generated))
    h = by_metric({i: humans[i] for i in ids}, metrics)
    g = by_metric({i: generated[i] for i in ids}, metrics)
    return {m: weighted_ks(h[m], g[m]) for m in metrics}


@dataclass
class Calibration:
    """The calibrated parameters and the fit statistics stored with the profile."""

    params: dict[str, float | int]
    fit: dict[str, Any]
    seconds: dict[str, float] = field(default_factory=dict)


def bounds_for(defaults: ResolvedParams) -> list[tuple[float, float]]:
    """Search bounds in terrain units, relative to the terrain's converted defaults."""
    return [
        (0.25 * defaults.td, 3.0 * defaults.td),
        (20.0, 180.0),
        (0.25 * defaults.rl, 3.0 * defaults.rl),
        (0.0, 3.0 * defaults.inc),
        (0.0, 1.0),
    ]


def split_configs(
    configs: Sequence[ConfigRef], seed: int, holdout: float
) -> tuple[list[ConfigRef], list[ConfigRef]]:
    """Train and held-out configurations: a seeded shuffle, round(holdout · n) held out (at
    least one when there are two or more)."""
    order = list(configs)
    random.Random(seed).shuffle(order)
    n_hold = 0 if len(order) < 2 else min(len(order) - 1, max(1, round(holdout * len(order))))
    held = sorted(order[:n_hold], key=lambda c: c.name)
    train = sorted(order[n_hold:], key=lambda c: c.name)
    return train, held


@dataclass(frozen=True)
class CalibrationOptions:
    category: str
    configs: Sequence[str] | None = None
    budget: int = 100
    seed: int = 0
    runs_per_config: int = 30
    holdout: float = 1.0 / 3.0
    follow: FollowOptions = FollowOptions()
    max_segments: int = 500


def population_size(budget: int) -> int:
    """Differential evolution's population for a budget (scipy needs at least 5)."""
    if budget < 5:
        raise InvalidInput("the budget must be at least 5 evaluations", field="budget")
    return 10 if budget >= 30 else 5


def calibrate(
    conn: psycopg.Connection,
    terrain: str,
    opts: CalibrationOptions,
    progress: Progress | None = None,
) -> Calibration:
    """Search the IIA* parameters whose generated runs fit the category's human runs."""
    gen = Generator(conn, terrain, opts.follow)
    named = gen.configs(opts.configs)
    humans = human_rows(conn, gen.tid, opts.category, [c.id for c in named])
    conn.commit()
    usable = [c for c in named if len(humans[c.id]) >= 2]
    if not usable:
        raise InvalidInput(
            f"no route configuration of terrain {terrain!r} has two or more runs of category"
            f" {opts.category!r} with metrics",
            field="human_category",
        )
    train, held = split_configs(usable, opts.seed, opts.holdout)
    defaults = gen.resolve(IIAParams(max_segments=opts.max_segments))
    bounds = bounds_for(defaults)
    x0 = np.clip(
        [defaults.td, defaults.fov_deg, defaults.rl, defaults.inc, defaults.goal_weight],
        [b[0] for b in bounds],
        [b[1] for b in bounds],
    )
    pop = population_size(opts.budget)
    generations = (opts.budget - pop) // pop
    total = pop * (generations + 1)
    trace: list[float] = []

    def to_params(x: Sequence[float] | np.ndarray) -> ResolvedParams:
        vals = dict(zip(SEARCHED, (float(v) for v in x), strict=True))
        return ResolvedParams(
            td=vals["td"],
            fov_deg=vals["fov_deg"],
            min_turn_deg=0.0,
            rl=vals["rl"],
            inc=vals["inc"],
            goal_weight=vals["goal_weight"],
            max_segments=opts.max_segments,
            patience=defaults.patience,
            patience_mode=defaults.patience_mode,
        )

    def evaluate(p: ResolvedParams, configs: Sequence[ConfigRef]) -> dict[str, float]:
        g = gen.generate(p, configs, opts.runs_per_config, opts.seed)
        return distances({c.id: humans[c.id] for c in configs}, g)

    def objective(x: np.ndarray) -> float:
        value = float(sum(evaluate(to_params(x), train).values()))
        trace.append(value)
        if progress is not None:
            progress(len(trace), total, min(trace))
        return value

    t0 = time.perf_counter()
    unit = qmc.LatinHypercube(d=len(SEARCHED), rng=np.random.default_rng(opts.seed)).random(pop)
    init = qmc.scale(unit, [b[0] for b in bounds], [b[1] for b in bounds])
    result = differential_evolution(
        objective,
        bounds,
        maxiter=generations,
        init=init,
        x0=x0,
        rng=np.random.default_rng(opts.seed),
        polish=False,
        tol=0.0,
        updating="immediate",
    )
    best = to_params(result.x)
    ks_train = evaluate(best, train)
    ks_held = evaluate(best, held) if held else {}
    ks_default_held = evaluate(defaults, held) if held else {}
    params: dict[str, float | int] = {k: float(getattr(best, k)) for k in SEARCHED}
    params["max_segments"] = opts.max_segments  # the cap the fit was made with
    fit = {
        "human_category": opts.category,
        "terrain": terrain,
        "objective": "sum over metrics of the configuration-weighted two-sample KS distance",
        "metrics": list(COMPARED_METRICS),
        "objective_train": sum(ks_train.values()),
        "objective_heldout": sum(ks_held.values()) if held else None,
        "objective_default_train": trace[0] if trace else None,
        "objective_default_heldout": sum(ks_default_held.values()) if held else None,
        "ks_train": ks_train,
        "ks_heldout": ks_held or None,
        "configs_train": [c.name for c in train],
        "configs_heldout": [c.name for c in held],
        "human_runs": {c.name: len(humans[c.id]) for c in usable},
        "budget": opts.budget,
        "evaluations": len(trace),
        "population": pop,
        "seed": opts.seed,
        "runs_per_config": opts.runs_per_config,
        "optimiser": "scipy.optimize.differential_evolution (best1bin, Latin hypercube init,"
        " x0 = defaults, polish off)",
        "bounds": dict(zip(SEARCHED, [list(b) for b in bounds], strict=True)),
        "follow": opts.follow.as_dict(),
        "trace": trace,
    }
    seconds = {**gen.seconds, "total": time.perf_counter() - t0}
    return Calibration(params, fit, seconds)


def generate_population(
    conn: psycopg.Connection,
    terrain: str,
    params: IIAParams,
    runs_per_config: int,
    *,
    category: str = "H1",
    seed: int = 0,
    configs: Sequence[str] | None = None,
    follow: FollowOptions | None = None,
) -> int:
    """Store followed IIA* runs with known parameters as category `category` (a stand-in
    population when there are no real human runs); the number of runs stored."""
    gen = Generator(conn, terrain, follow)
    refs = gen.configs(configs)
    rows = gen.generate(
        gen.resolve(params),
        refs,
        runs_per_config,
        seed,
        category=category,
        keep=True,
        extra={"stand_in": True},
    )
    return sum(len(v) for v in rows.values())
