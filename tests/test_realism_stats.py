"""The realism report's statistics on synthetic samples, against independent computations:
KS and Anderson–Darling, tolerance bands and the humans' leave-one-out ceiling, DeLong's
variance, and the classifier AUC (location and spread differences, the giveaway metric)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from service.realism_stats import (
    FEATURES,
    classifier_auc,
    compare,
    delong_variance,
    distance,
    human_ceiling,
    inside_shares,
    leave_one_out_shares,
    matrix,
    tolerance_band,
    tolerance_bands,
)


def test_distances_are_scipys_and_none_for_tiny_samples() -> None:
    rng = np.random.default_rng(1)
    a, b = rng.normal(0, 1, 50), rng.normal(0.8, 1, 40)
    d = distance(a, b)
    assert d is not None
    assert d.ks == pytest.approx(stats.ks_2samp(a, b).statistic)
    assert d.ad == pytest.approx(stats.anderson_ksamp([a, b], variant="midrank").statistic)
    assert d.ks_p < 0.01 and d.ad_p <= 0.01 and (d.n_human, d.n_generated) == (50, 40)
    same = distance(a, a.copy())
    assert same is not None and same.ks == 0.0 and same.ad < 0
    assert distance([1.0, np.nan], b) is None
    flat = distance([2.0, 2.0, 2.0], [2.0, 2.0])
    assert flat is not None and flat.ks == 0 and flat.ad == 0


def test_tolerance_band_is_the_central_share_of_the_runs() -> None:
    values = np.arange(1.0, 102.0)  # 1 … 101: quantiles 0.025 and 0.975 are 3.5 and 98.5
    band = tolerance_band("cd", values)
    assert band is not None and band.n == 101
    assert band.lower == pytest.approx(3.5) and band.upper == pytest.approx(98.5)
    assert band.contains(3.6) and not band.contains(3.4)
    assert tolerance_band("cd", [1.0]) is None


def test_leave_one_out_share_by_hand_and_as_a_ceiling() -> None:
    rng = np.random.default_rng(2)
    human = rng.normal(size=(30, 2))
    per, joint = leave_one_out_shares(human, ("a", "b"))
    for j, m in enumerate(("a", "b")):
        hits = []
        for i in range(30):
            rest = np.delete(human[:, j], i)
            lo, hi = np.quantile(rest, [0.025, 0.975])
            hits.append(lo <= human[i, j] <= hi)
        assert per[m] == pytest.approx(np.mean(hits))
    assert joint is not None and joint <= min(v for v in per.values() if v is not None)
    # a generator drawn from the humans' distribution lands inside about as often as the
    # ceiling; a shifted one much less often
    bands = tolerance_bands(human, ("a", "b"))
    like, like_all = inside_shares(rng.normal(size=(4000, 2)), bands, ("a", "b"))
    shifted, _ = inside_shares(rng.normal(1.5, 1, size=(4000, 2)), bands, ("a", "b"))
    assert like_all is not None and abs(like_all - joint) < 0.12
    assert all(abs(like[m] - per[m]) < 0.08 for m in ("a", "b"))  # type: ignore[operator]
    assert all(shifted[m] < 0.75 for m in ("a", "b"))  # type: ignore[operator]


def test_delong_variance_equals_the_direct_structural_components() -> None:
    rng = np.random.default_rng(3)
    scores = np.round(rng.normal(size=60), 1)  # with ties
    labels = (rng.random(60) < 0.4).astype(float)
    pos, neg = scores[labels == 1], scores[labels == 0]
    psi = (pos[:, None] > neg[None, :]) + 0.5 * (pos[:, None] == neg[None, :])
    v10, v01 = psi.mean(axis=1), psi.mean(axis=0)
    direct = np.var(v10, ddof=1) / len(pos) + np.var(v01, ddof=1) / len(neg)
    assert delong_variance(scores, labels) == pytest.approx(direct)


def test_classifier_auc_location_spread_and_sameness() -> None:
    rng = np.random.default_rng(4)
    human = rng.normal(size=(60, 3))
    same = classifier_auc(human, rng.normal(size=(60, 3)), seed=1)
    assert same is not None and same.lower <= 0.5 <= same.upper + 0.05 and same.auc < 0.65
    apart = classifier_auc(human, rng.normal(3, 1, size=(60, 3)), seed=1)
    assert apart is not None and apart.auc > 0.97 and apart.lower > 0.9
    # the same mean, a quarter of the spread: a linear classifier of the raw values could
    # not tell them apart; the squared terms can
    narrow = classifier_auc(human, rng.normal(0, 0.25, size=(60, 3)), seed=1)
    assert narrow is not None and narrow.auc > 0.85
    assert narrow.spread[0] <= narrow.auc <= narrow.spread[1] and narrow.repeats == 10
    assert classifier_auc(human[:1], human) is None
    flat = classifier_auc(np.ones((5, 2)), np.ones((5, 2)))
    assert flat is not None and flat.auc == 0.5


def test_compare_names_the_metric_that_gives_the_generator_away() -> None:
    rng = np.random.default_rng(5)
    human = rng.normal(size=(40, len(FEATURES)))
    gen = rng.normal(size=(80, len(FEATURES)))
    gen[:, 2] += 2.5  # only NRD R differs
    out = compare(human, gen, seed=0, repeats=3)
    assert out["giveaway"] == "nrd_r" and out["runs"] == 80
    assert out["metrics"]["nrd_r"]["auc"] > 0.9 > out["metrics"]["cd"]["auc"]
    assert out["metrics"]["nrd_r"]["ks"] > 0.6
    assert out["in_all_ci_bands"] is None  # no CI bands given
    assert out["metrics"]["nrd_r"]["in_tolerance_band"] < 0.5
    ceiling = human_ceiling(human)
    assert set(ceiling["bands"]) == set(FEATURES) and 0.7 < ceiling["leave_one_out"]["cd"] <= 1


def test_matrix_of_rows() -> None:
    m = matrix([{"cd": 1.5, "nrd_r": 0.5}, {"cd": None, "hrl": 3.0}])
    assert m.shape == (2, 4) and m[0, 0] == 1.5 and np.isnan(m[1, 0]) and m[1, 3] == 3.0


def test_the_logistic_regression_is_scikit_learns() -> None:
    from sklearn.linear_model import LogisticRegression

    from service.realism_stats import fit_logistic

    rng = np.random.default_rng(6)
    x = rng.normal(size=(70, 5))
    y = (x[:, 0] + 0.5 * x[:, 1] ** 2 + rng.normal(size=70) > 0.6).astype(float)
    ref = LogisticRegression(C=1.0, class_weight="balanced", tol=1e-12, max_iter=10_000)
    ref.fit(x, y)
    w = fit_logistic(x, y)
    assert w[0] == pytest.approx(ref.intercept_[0], abs=1e-5)
    assert w[1:] == pytest.approx(ref.coef_[0], abs=1e-5)
