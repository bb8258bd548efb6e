"""The calibration objective: how far generated metric values lie from the humans'.

The compared metrics are free of the sampling rate and of the route's length, so walks of
different lengths, and walks recorded on another terrain, pool: CD, CCD per metre of
straight-line distance, NRD R and HRL. The objective is the sum over the compared metrics
of the two-sample Kolmogorov–Smirnov distance between the human values and the generated
ones. `weighted_ks` weighs groups (e.g. route configurations) equally; with one generated
group per human walk (how the factory generates) the plain pooled KS is the same thing.
`Evaluator` computes it for a run spec on the walks; `held_out_realism` reports the fit on
the held-out walks.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from service.metric_catalogue import REALISM_FEATURES
from service.realism_stats import compare, human_ceiling, matrix

if TYPE_CHECKING:
    from service.calibration.factory import RunFactory, RunSpec
    from service.calibration.inmemory import Measurer
    from service.calibration.pairs import Pair
    from service.calibration.walks import Walk

#: The metrics the objective compares by default (the catalogue's realism features).
COMPARED_METRICS = REALISM_FEATURES


def comparable(row: Mapping[str, Any], unit_m: float = 1.0) -> dict[str, float]:
    """The comparable metrics of a run's metric row (SQL or in memory): CD, CCD / SL in
    radians per metre (SL in the terrain's units × `unit_m`), NRD R and HRL."""

    def num(v: Any) -> float:
        return float(v) if v is not None else math.nan

    sl = num(row.get("straight_line_distance")) * unit_m
    ccd = num(row.get("ccd"))
    return {
        "cd": num(row.get("cd")),
        "ccd_per_sl": ccd / sl if sl > 0 else math.nan,
        "nrd_r": num(row.get("nrd_r")),
        "hrl": num(row.get("hrl")),
    }


Groups = Sequence[Sequence[float] | np.ndarray]


def weighted_ks(a: Groups, b: Groups) -> float:
    """Two-sample KS distance between two samples made of groups, every group weighing the
    same in each sample (weight 1 / (groups · group size) per value); NaNs are dropped. With
    one group it is the ordinary KS statistic; an empty side gives 1."""

    def ecdf_parts(groups: Groups) -> tuple[np.ndarray, np.ndarray]:
        kept = [np.asarray(g, dtype=float) for g in groups]
        kept = [g[~np.isnan(g)] for g in kept]
        kept = [g for g in kept if len(g)]
        if not kept:
            return np.empty(0), np.empty(0)
        v = np.concatenate(kept)
        w = np.concatenate([np.full(len(g), 1.0 / (len(kept) * len(g))) for g in kept])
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


def ks_distances(
    human: Sequence[Mapping[str, float]],
    generated: Sequence[Mapping[str, float]],
    metrics: Sequence[str] = COMPARED_METRICS,
) -> dict[str, float]:
    """Pooled two-sample KS distance per metric between comparable-metric rows."""
    return {m: weighted_ks([[r[m] for r in human]], [[r[m] for r in generated]]) for m in metrics}


def objective_value(distances: Mapping[str, float]) -> float:
    """The objective: the sum of the per-metric distances (each in [0, 1])."""
    return float(sum(distances.values()))


class Evaluator:
    """Scores run specs against walks: the metrics of the pairs beside the walks (generated
    and measured in memory by the run factory with `seed` and `measurer`), KS distances
    over `metrics`."""

    def __init__(
        self,
        factory: RunFactory,
        pairs: Sequence[Pair],
        *,
        seed: int,
        measurer: Measurer,
        metrics: Sequence[str] = COMPARED_METRICS,
    ) -> None:
        self.factory = factory
        self.seed, self.measurer, self.metrics = seed, measurer, tuple(metrics)
        self.pairs = list(pairs)
        self.by_walk: dict[int, list[Pair]] = {}
        for p in self.pairs:
            assert p.walk is not None
            self.by_walk.setdefault(p.walk, []).append(p)

    def generated(self, gen: RunSpec, walks: Sequence[Walk]) -> list[dict[str, float]]:
        pairs = [p for w in walks for p in self.by_walk[w.run_id]]
        return self.factory.measure(gen, pairs, self.seed, self.measurer)

    def distances(self, gen: RunSpec, walks: Sequence[Walk]) -> dict[str, float]:
        human = [w.metrics for w in walks]
        return ks_distances(human, self.generated(gen, walks), self.metrics)


def held_out_realism(
    ev: Evaluator, held: Sequence[Walk], fitted: RunSpec, first: RunSpec, seed: int
) -> dict[str, Any] | None:
    """The realism report's numbers on the held-out walks for the calibrated parameters and
    the start: classifier AUC with its interval, the giveaway metric, KS and AD per metric,
    the share inside all tolerance bands, and the humans' own ceiling."""
    if len(held) < 2:
        return None
    human = matrix([w.metrics for w in held])
    out: dict[str, Any] = {"walks": len(held), "ceiling": human_ceiling(human)["leave_one_out_all"]}
    for gen in (fitted, first):
        found = compare(human, matrix(ev.generated(gen, held)), seed=seed, repeats=5)
        out[gen.label] = {
            "auc": found["auc"],
            "giveaway": found["giveaway"],
            "ks": {m: v["ks"] for m, v in found["metrics"].items()},
            "ad": {m: v["ad"] for m, v in found["metrics"].items()},
            "in_all_tolerance_bands": found["in_all_tolerance_bands"],
        }
    return out
