"""Can you tell them apart? Two-sample statistics of human and generated metric rows.

Everything here works on plain arrays of per-run metric values (one row per run, one
column per metric of `FEATURES`), whatever terrain, follower or measurement produced them
(docs/calibration.md, "Realism report"):

- per metric, the two-sample Kolmogorov–Smirnov and k-sample Anderson–Darling distances;
- tolerance bands: the central `coverage` share of the individual human runs (empirical
  quantiles), with the humans' own leave-one-out inside share, the ceiling a generator
  indistinguishable from the humans reaches in expectation;
- a classifier two-sample test: repeated stratified cross-validation of a logistic
  regression on the standardised metrics, their squares and products, scored as ROC AUC, with a
  confidence interval from DeLong's variance; and the same per metric, so the metric that
  gives a generator away is named.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import stats

from service.metric_catalogue import REALISM_FEATURES

#: The metrics compared across terrains and route lengths: CD, CCD per unit of
#: straight-line distance, NRD R and HRL (all free of the sampling rate and of the route's
#: length; CCD / SL is per terrain unit, i.e. per metre on real-world terrains).
FEATURES = REALISM_FEATURES

Matrix = NDArray[np.float64]


def matrix(rows: Sequence[Mapping[str, float | None]], metrics: Sequence[str] = FEATURES) -> Matrix:
    """Rows of {metric: value} as an (n, len(metrics)) array (missing values NaN)."""
    out = np.full((len(rows), len(metrics)), np.nan)
    for i, r in enumerate(rows):
        for j, m in enumerate(metrics):
            v = r.get(m)
            if v is not None:
                out[i, j] = float(v)
    return out


Values = Sequence[float] | NDArray[np.float64]


def _finite(x: Values) -> NDArray[np.float64]:
    a = np.asarray(x, dtype=float).ravel()
    out: NDArray[np.float64] = a[np.isfinite(a)]
    return out


@dataclass(frozen=True)
class Distance:
    """Two-sample distances of one metric: KS statistic and p-value, Anderson–Darling
    statistic (scipy's standardised k-sample statistic; larger is more different) and its
    p-value (scipy caps it to [0.001, 0.25])."""

    ks: float
    ks_p: float
    ad: float
    ad_p: float
    n_human: int
    n_generated: int


def distance(human: Values, generated: Values) -> Distance | None:
    """KS and AD distances of one metric; None when a side has fewer than 2 finite values."""
    h, g = _finite(human), _finite(generated)
    if len(h) < 2 or len(g) < 2:
        return None
    ks = stats.ks_2samp(h, g)
    if np.ptp(np.concatenate([h, g])) == 0:  # all values equal: no difference to measure
        ad_stat, ad_p = 0.0, 0.25
    else:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # "p-value capped": reported as capped
            ad = stats.anderson_ksamp([h, g], variant="midrank")
        ad_stat, ad_p = float(ad.statistic), float(ad.pvalue)
    return Distance(float(ks.statistic), float(ks.pvalue), ad_stat, ad_p, len(h), len(g))


@dataclass(frozen=True)
class ToleranceBand:
    """Where the central `coverage` share of individual human runs lies (empirical
    quantiles (1 − coverage)/2 and (1 + coverage)/2 of the human values)."""

    metric: str
    lower: float
    upper: float
    coverage: float
    n: int

    def contains(self, value: float) -> bool:
        return self.lower <= value <= self.upper


def tolerance_band(
    metric: str, values: Sequence[float] | NDArray[np.float64], coverage: float = 0.95
) -> ToleranceBand | None:
    """The tolerance band of one metric from the human values (None: fewer than 2)."""
    x = _finite(values)
    if len(x) < 2:
        return None
    lo, hi = np.quantile(x, [(1 - coverage) / 2, (1 + coverage) / 2])
    return ToleranceBand(metric, float(lo), float(hi), coverage, len(x))


def tolerance_bands(
    human: Matrix, metrics: Sequence[str] = FEATURES, coverage: float = 0.95
) -> dict[str, ToleranceBand]:
    """The tolerance band of every metric with at least 2 human values."""
    out = {}
    for j, m in enumerate(metrics):
        band = tolerance_band(m, human[:, j], coverage)
        if band is not None:
            out[m] = band
    return out


def inside_shares(
    x: Matrix, bands: Mapping[str, Any], metrics: Sequence[str] = FEATURES
) -> tuple[dict[str, float | None], float | None]:
    """The share of rows inside each metric's band (rows with a value), and the share of
    rows inside every band that exists (a missing value counts as outside). Any band with
    `contains` works: tolerance bands and the dissertation's CI bands."""
    per: dict[str, float | None] = {}
    inside_all = np.ones(len(x), dtype=bool)
    used = 0
    for j, m in enumerate(metrics):
        band = bands.get(m)
        if band is None:
            per[m] = None
            continue
        used += 1
        col = x[:, j]
        ok = np.array([np.isfinite(v) and band.contains(float(v)) for v in col], dtype=bool)
        have = np.isfinite(col)
        per[m] = float(ok[have].mean()) if have.any() else None
        inside_all &= ok
    joint = float(inside_all.mean()) if used and len(x) else None
    return per, joint


def leave_one_out_shares(
    human: Matrix, metrics: Sequence[str] = FEATURES, coverage: float = 0.95
) -> tuple[dict[str, float | None], float | None]:
    """The humans' own inside shares when each run is tested against the tolerance bands of
    the other runs: the ceiling of what a generator that is indistinguishable from the
    humans reaches (below `coverage`: a band from n − 1 values misses new values more
    often). Per metric and for all metrics at once."""
    n = len(human)
    if n < 3:
        return {m: None for m in metrics}, None
    per_hits: dict[str, list[bool]] = {m: [] for m in metrics}
    joint: list[bool] = []
    for i in range(n):
        rest = np.delete(human, i, axis=0)
        bands = tolerance_bands(rest, metrics, coverage)
        all_in = True
        for j, m in enumerate(metrics):
            v = human[i, j]
            band = bands.get(m)
            if band is None:
                continue
            hit = bool(np.isfinite(v) and band.contains(float(v)))
            if np.isfinite(v):
                per_hits[m].append(hit)
            all_in &= hit
        joint.append(all_in)
    per = {m: (float(np.mean(h)) if h else None) for m, h in per_hits.items()}
    return per, float(np.mean(joint))


def delong_variance(scores: NDArray[np.float64], labels: NDArray[np.float64]) -> float:
    """DeLong's variance of the ROC AUC of `scores` for binary `labels` (1 positive), by
    midranks (Sun & Xu 2014)."""
    pos, neg = scores[labels == 1], scores[labels == 0]
    m, n = len(pos), len(neg)
    if m < 2 or n < 2:
        return math.nan
    tz = stats.rankdata(np.concatenate([pos, neg]))
    tx, ty = stats.rankdata(pos), stats.rankdata(neg)
    v10 = (tz[:m] - tx) / n
    v01 = 1.0 - (tz[m:] - ty) / m
    return float(np.var(v10, ddof=1) / m + np.var(v01, ddof=1) / n)


@dataclass(frozen=True)
class Auc:
    """Cross-validated ROC AUC of telling human (positive) from generated runs: `auc` is
    the mean over `repeats` repetitions of stratified k-fold cross-validation, `lower` /
    `upper` its 95 % confidence interval (± 1.96 √ of DeLong's variance of the out-of-fold
    AUC, averaged over the repetitions; clipped to [0, 1]), `spread` the smallest and
    largest AUC of a repetition. 0.5: the classifier cannot tell them apart; 1: always."""

    auc: float
    lower: float
    upper: float
    spread: tuple[float, float]
    folds: int
    repeats: int
    n_human: int
    n_generated: int

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def features(x: Matrix, mean: Matrix, scale: Matrix) -> Matrix:
    """The classifier's features of rows `x`: the metrics standardised by (mean, scale),
    their squares and their pairwise products. The squares let a linear classifier see a
    difference in spread, not only in location: a generator whose values sit tightly in
    the middle of the human range is told apart too."""
    z = (x - mean) / scale
    cols = [z]
    k = z.shape[1]
    for i in range(k):
        cols.append(z[:, i : i + 1] * z[:, i:])
    out: Matrix = np.hstack(cols)
    return out


def fit_logistic(x: Matrix, y: NDArray[np.float64], c: float = 1.0) -> NDArray[np.float64]:
    """L2-regularised logistic regression with balanced class weights, by Newton's method:
    minimises ½‖w‖² + c Σ_i s_i · logloss_i (intercept unpenalised, s_i = n / (2 n_class)),
    the objective of scikit-learn's `LogisticRegression(C=c, class_weight="balanced")`.
    Returns (intercept, w…). Written out because this loop runs thousands of times per
    report and the library's per-fit overhead dominated on small samples."""
    n, k = x.shape
    a = np.hstack([np.ones((n, 1)), x])
    pos = y.sum()
    s = np.where(y == 1, n / (2 * pos), n / (2 * (n - pos))) * c
    penalty = np.ones(k + 1)
    penalty[0] = 0.0
    w = np.zeros(k + 1)
    for _ in range(100):
        p = 1.0 / (1.0 + np.exp(-np.clip(a @ w, -35, 35)))
        grad = a.T @ (s * (p - y)) + penalty * w
        hess = (a * (s * p * (1 - p))[:, None]).T @ a + np.diag(penalty + 1e-10)
        step = np.linalg.solve(hess, grad)
        w -= step
        if np.max(np.abs(step)) < 1e-10:
            break
    return w


def out_of_fold(x: Matrix, y: NDArray[np.float64], folds: int, seed: int) -> NDArray[np.float64]:
    """Out-of-fold probabilities of the human class under stratified k-fold CV (shuffled
    with `seed`); standardisation is fitted on each training fold only."""
    from sklearn.model_selection import StratifiedKFold

    proba = np.empty(len(y))
    cv = StratifiedKFold(n_splits=folds, shuffle=True, random_state=seed)
    for train, test in cv.split(x, y):
        mean = x[train].mean(axis=0)
        scale = x[train].std(axis=0)
        scale[scale == 0] = 1.0
        f_train = features(x[train], mean, scale)
        m, sd = f_train.mean(axis=0), f_train.std(axis=0)
        sd[sd == 0] = 1.0
        w = fit_logistic((f_train - m) / sd, y[train])
        f_test = (features(x[test], mean, scale) - m) / sd
        proba[test] = 1.0 / (1.0 + np.exp(-np.clip(w[0] + f_test @ w[1:], -35, 35)))
    return proba


def classifier_auc(
    human: Matrix, generated: Matrix, *, seed: int = 0, repeats: int = 10, folds: int = 5
) -> Auc | None:
    """The classifier two-sample test of human against generated rows (rows with a NaN are
    left out); None when a class has fewer than 2 rows."""
    from sklearn.metrics import roc_auc_score

    h = human[np.isfinite(human).all(axis=1)]
    g = generated[np.isfinite(generated).all(axis=1)]
    k = min(folds, len(h), len(g))
    if k < 2:
        return None
    x = np.vstack([h, g])
    y = np.concatenate([np.ones(len(h)), np.zeros(len(g))])
    if np.ptp(x, axis=0).max() == 0:  # every row equal: nothing to tell apart
        return Auc(0.5, 0.5, 0.5, (0.5, 0.5), k, repeats, len(h), len(g))
    aucs, variances = [], []
    for r in range(repeats):
        proba = out_of_fold(x, y, k, seed + r)
        aucs.append(float(roc_auc_score(y, proba)))
        variances.append(delong_variance(proba, y))
    auc = float(np.mean(aucs))
    var = float(np.nanmean(variances)) if np.isfinite(variances).any() else 0.0
    half = 1.96 * math.sqrt(max(var, 0.0))
    return Auc(
        auc,
        max(0.0, auc - half),
        min(1.0, auc + half),
        (min(aucs), max(aucs)),
        k,
        repeats,
        len(h),
        len(g),
    )


def compare(
    human: Matrix,
    generated: Matrix,
    *,
    ci_bands: Mapping[str, Any] | None = None,
    tol_bands: Mapping[str, ToleranceBand] | None = None,
    metrics: Sequence[str] = FEATURES,
    seed: int = 0,
    repeats: int = 10,
) -> dict[str, Any]:
    """Everything the realism report says about one generator against the humans: per
    metric the distances, the per-metric classifier AUC and the inside shares of both kinds
    of band; the inside-all shares; and the classifier AUC over all metrics."""
    tol = tol_bands if tol_bands is not None else tolerance_bands(human, metrics)
    tol_per, tol_all = inside_shares(generated, tol, metrics)
    ci_per, ci_all = inside_shares(generated, ci_bands or {}, metrics)
    per_metric: dict[str, dict[str, Any]] = {}
    for j, m in enumerate(metrics):
        d = distance(human[:, j], generated[:, j])
        one = classifier_auc(human[:, [j]], generated[:, [j]], seed=seed, repeats=repeats)
        per_metric[m] = {
            **(asdict(d) if d is not None else {"ks": None, "ad": None}),
            "auc": None if one is None else one.auc,
            "auc_ci": None if one is None else [one.lower, one.upper],
            "in_tolerance_band": tol_per[m],
            "in_ci_band": ci_per[m],
        }
    auc = classifier_auc(human, generated, seed=seed, repeats=repeats)
    aucs = {m: v["auc"] for m, v in per_metric.items() if v["auc"] is not None}
    return {
        "runs": int(len(generated)),
        "metrics": per_metric,
        "auc": None if auc is None else auc.as_dict(),
        "giveaway": max(aucs, key=lambda m: aucs[m]) if aucs else None,
        "in_all_tolerance_bands": tol_all,
        "in_all_ci_bands": ci_all if ci_bands else None,
    }


def human_ceiling(
    human: Matrix, metrics: Sequence[str] = FEATURES, coverage: float = 0.95
) -> dict[str, Any]:
    """The tolerance bands of the humans and their leave-one-out inside shares (ceiling)."""
    bands = tolerance_bands(human, metrics, coverage)
    per, joint = leave_one_out_shares(human, metrics, coverage)
    return {
        "coverage": coverage,
        "bands": {m: [b.lower, b.upper] for m, b in bands.items()},
        "leave_one_out": per,
        "leave_one_out_all": joint,
    }
