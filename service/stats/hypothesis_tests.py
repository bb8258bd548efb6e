"""Hypothesis tests of docs/statistics.md, as thin wrappers over scipy and statsmodels.

- Mann–Whitney U, two-sided (scipy.stats.mannwhitneyu): the dissertation's Table 5.7.
- Welch two-sample t (scipy.stats.ttest_ind, equal_var=False): Tables 5.24–5.32, 6.1–6.7.
- Kolmogorov–Smirnov normality with the Lilliefors correction (statsmodels
  `lilliefors`, table p-values; MINITAB's "KS" of Figs. 5.9–5.10, which prints p > 0.15 as a
  bound, as statsmodels caps its table p-value at 0.2).
- Anderson–Darling normality (statsmodels `normal_ad`: the statistic with estimated mean and
  SD and the D'Agostino–Stephens p-value of the small-sample-adjusted A², as MINITAB prints it
  in Figs. 5.15, 5.30, 5.31).
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import stats as st
from statsmodels.stats.diagnostic import lilliefors as _lilliefors
from statsmodels.stats.diagnostic import normal_ad

from service.errors import InvalidInput
from service.jsonsafe import json_float


def _sample(values: ArrayLike, name: str, minimum: int) -> NDArray[np.float64]:
    x: NDArray[np.float64] = np.asarray(values, dtype=float).ravel()
    x = x[np.isfinite(x)]
    if x.size < minimum:
        raise InvalidInput(
            f"{name} needs at least {minimum} finite values, got {x.size}", field=name
        )
    return x


def mann_whitney(a: ArrayLike, b: ArrayLike) -> dict[str, Any]:
    """Two-sided Mann–Whitney U test of equal location; also reports both medians."""
    x, y = _sample(a, "a", 1), _sample(b, "b", 1)
    res = st.mannwhitneyu(x, y, alternative="two-sided")
    return {
        "test": "mann_whitney_u",
        "n_a": x.size,
        "n_b": y.size,
        "median_a": float(np.median(x)),
        "median_b": float(np.median(y)),
        "statistic": float(res.statistic),
        "p_value": float(res.pvalue),
    }


def welch_t(a: ArrayLike, b: ArrayLike) -> dict[str, Any]:
    """Welch's two-sample t test of equal means (unequal variances), two-sided."""
    x, y = _sample(a, "a", 2), _sample(b, "b", 2)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # zero variance: p is nan, reported
        res = st.ttest_ind(x, y, equal_var=False)
    return {
        "test": "welch_t",
        "n_a": x.size,
        "n_b": y.size,
        "mean_a": float(x.mean()),
        "mean_b": float(y.mean()),
        "statistic": json_float(res.statistic),
        "df": json_float(res.df),
        "p_value": json_float(res.pvalue),
    }


def lilliefors(values: ArrayLike) -> dict[str, Any]:
    """Kolmogorov–Smirnov test of normality with estimated mean and SD (Lilliefors)."""
    x = _sample(values, "values", 4)
    if float(np.std(x)) == 0.0:
        raise InvalidInput("the normality test needs values that are not all equal")
    stat, p = _lilliefors(x, dist="norm", pvalmethod="table")
    return {
        "test": "lilliefors_ks",
        "n": x.size,
        "statistic": float(stat),
        "p_value": float(p),
        "p_value_bounds": "table p-values lie in [0.001, 0.2]",
    }


def anderson_darling(values: ArrayLike) -> dict[str, Any]:
    """Anderson–Darling test of normality (estimated parameters)."""
    x = _sample(values, "values", 4)
    if float(np.std(x)) == 0.0:
        raise InvalidInput("the normality test needs values that are not all equal")
    stat, p = normal_ad(x)
    return {"test": "anderson_darling", "n": x.size, "statistic": float(stat), "p_value": float(p)}


def normality(values: ArrayLike) -> dict[str, Any] | None:
    """Both normality tests, or None for fewer than 4 values or constant values."""
    x = np.asarray(values, dtype=float)
    x = x[np.isfinite(x)]
    if x.size < 4 or float(np.std(x)) == 0.0:
        return None
    return {"lilliefors": lilliefors(x), "anderson_darling": anderson_darling(x)}
