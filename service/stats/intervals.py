"""Confidence intervals of §5.4: Wilcoxon signed-rank (Walsh averages), t, exponential mean.

Only the Wilcoxon interval is written here; scipy has no Walsh-average interval. The exact
variant follows R's `wilcox.test.default` (stats/R/wilcox.test.R, two-sided branch):
``qu = qsignrank(alpha/2, n)`` (1 if 0), bounds ``W[qu]`` and ``W[n_w - qu + 1]`` (1-based),
achieved confidence ``1 - 2 psignrank(qu - 1, n)``; R uses it for n < 50 without ties or
zeros in ``|x|``. The normal variant is the dissertation's (MINITAB's) d formula,
``d = floor(n(n+1)/4 - 0.5 - z sqrt(n(n+1)(2n+1)/24))``, bounds ``W_(d+1)`` and
``W_(n_w-d)``, achieved confidence ``1 - 2 Phi((d + 0.5 - n(n+1)/4) / sigma)``.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from functools import lru_cache
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import stats as st

from service.errors import InvalidInput
from service.metric_catalogue import Method, interval_method

Approximation = Literal["auto", "exact", "normal"]
#: R's exact signed-rank distribution is used below this sample size.
EXACT_MAX_N = 50
#: Largest n for which the exact distribution is computed on request.
EXACT_LIMIT_N = 200


@dataclass(frozen=True)
class Interval:
    """A two-sided interval with the confidence it achieves (may differ from the requested)."""

    method: str
    n: int
    lower: float
    upper: float
    confidence: float
    requested_confidence: float
    estimate: float | None = None
    details: dict[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def _check_conf(confidence: float) -> float:
    if not 0.0 < confidence < 1.0:
        raise InvalidInput("confidence must lie strictly between 0 and 1", field="confidence")
    return confidence


def _finite(values: ArrayLike, *, minimum: int) -> NDArray[np.float64]:
    x = np.asarray(values, dtype=float).ravel()
    if not np.all(np.isfinite(x)):
        raise InvalidInput("values must be finite numbers", field="values")
    if x.size < minimum:
        raise InvalidInput(f"need at least {minimum} values, got {x.size}", field="values")
    return x


# --- signed-rank distribution ---------------------------------------------------------------


@lru_cache(maxsize=64)
def signrank_counts(n: int) -> tuple[int, ...]:
    """Number of subsets of {1..n} with each rank sum 0..n(n+1)/2 (the null distribution of V)."""
    counts = [1]
    for i in range(1, n + 1):
        grown = counts + [0] * i
        for k, c in enumerate(counts):
            grown[k + i] += c
        counts = grown
    return tuple(counts)


def psignrank(q: int, n: int) -> float:
    """P(V <= q) for the signed-rank statistic V of n untied observations (R's psignrank)."""
    if q < 0:
        return 0.0
    counts = signrank_counts(n)
    return sum(counts[: q + 1]) / 2.0**n


def qsignrank(p: float, n: int) -> int:
    """Smallest q with P(V <= q) >= p (R's qsignrank, with its 10·eps fuzz), for p <= 0.5."""
    target = p - 10 * np.finfo(float).eps
    total = 2.0**n
    cumulative = 0.0
    for q, c in enumerate(signrank_counts(n)):
        cumulative += c / total
        if cumulative >= target:
            return q
    return len(signrank_counts(n)) - 1


def walsh_averages(values: ArrayLike) -> NDArray[np.float64]:
    """All (X_i + X_j)/2 with i <= j, sorted; n(n+1)/2 of them."""
    x = np.asarray(values, dtype=float)
    i, j = np.triu_indices(x.size)
    return np.sort((x[i] + x[j]) / 2.0)


def _exact_allowed(x: NDArray[np.float64]) -> bool:
    a = np.abs(x)
    return x.size < EXACT_MAX_N and np.unique(a).size == a.size and not np.any(x == 0)


def wilcoxon_interval(
    values: ArrayLike, confidence: float = 0.95, approximation: Approximation = "auto"
) -> Interval:
    """Wilcoxon signed-rank interval for the median (pseudomedian) from the Walsh averages."""
    _check_conf(confidence)
    x = _finite(values, minimum=2)
    n = x.size
    w = walsh_averages(x)
    n_w = w.size
    alpha = 1.0 - confidence
    use_exact = approximation == "exact" or (approximation == "auto" and _exact_allowed(x))
    if use_exact:
        if n > EXACT_LIMIT_N:
            raise InvalidInput(f"the exact signed-rank interval is limited to n <= {EXACT_LIMIT_N}")
        qu = max(qsignrank(alpha / 2.0, n), 1)
        d = qu - 1
        achieved = 1.0 - 2.0 * psignrank(d, n)
        name = "exact"
    else:
        mu = n * (n + 1) / 4.0
        sigma = math.sqrt(n * (n + 1) * (2 * n + 1) / 24.0)
        z = float(st.norm.ppf(1.0 - alpha / 2.0))
        d = max(math.floor(mu - 0.5 - z * sigma), 0)
        achieved = 1.0 - 2.0 * float(st.norm.cdf((d + 0.5 - mu) / sigma))
        name = "normal"
    return Interval(
        method="wilcoxon",
        n=n,
        lower=float(w[d]),
        upper=float(w[n_w - d - 1]),
        confidence=achieved,
        requested_confidence=confidence,
        estimate=float(np.median(w)),
        details={"approximation": name, "d": d, "n_walsh": n_w, "ties": not _exact_allowed(x)},
    )


# --- t and exponential ----------------------------------------------------------------------


def t_interval_summary(n: int, mean: float, sd: float, confidence: float = 0.95) -> Interval:
    """One-sample t interval mean ± t_{1-α/2, n-1} sd/√n from summary statistics."""
    _check_conf(confidence)
    if n < 2:
        raise InvalidInput("the t interval needs n >= 2", field="n")
    if sd < 0 or not math.isfinite(sd) or not math.isfinite(mean):
        raise InvalidInput("mean must be finite and sd finite and >= 0", field="sd")
    half = float(st.t.ppf(0.5 + confidence / 2.0, n - 1)) * sd / math.sqrt(n)
    return Interval(
        "t",
        n,
        mean - half,
        mean + half,
        confidence,
        confidence,
        mean,
        {"sd": sd, "se": sd / math.sqrt(n), "df": n - 1},
    )


def t_interval(values: ArrayLike, confidence: float = 0.95) -> Interval:
    """One-sample t interval of the mean of `values` (scipy's ttest_1samp interval)."""
    _check_conf(confidence)
    x = _finite(values, minimum=2)
    sd = float(np.std(x, ddof=1))
    if sd == 0.0:
        m = float(x.mean())
        return Interval(
            "t", x.size, m, m, confidence, confidence, m, {"sd": 0.0, "se": 0.0, "df": x.size - 1}
        )
    ci = st.ttest_1samp(x, 0.0).confidence_interval(confidence_level=confidence)
    return Interval(
        "t",
        x.size,
        float(ci.low),
        float(ci.high),
        confidence,
        confidence,
        float(x.mean()),
        {"sd": sd, "se": sd / math.sqrt(x.size), "df": x.size - 1},
    )


def exponential_interval_summary(n: int, mean: float, confidence: float = 0.95) -> Interval:
    """Exponential-mean interval x̄(1 ∓ z_{1-α/2}/√N) (dissertation eqs. 5.10–5.11)."""
    _check_conf(confidence)
    if n < 1:
        raise InvalidInput("the exponential interval needs n >= 1", field="n")
    if not math.isfinite(mean):
        raise InvalidInput("mean must be finite", field="mean")
    z = float(st.norm.ppf(0.5 + confidence / 2.0))
    k = z / math.sqrt(n)
    return Interval(
        "exponential", n, mean * (1 - k), mean * (1 + k), confidence, confidence, mean, {"z": z}
    )


def exponential_interval(values: ArrayLike, confidence: float = 0.95) -> Interval:
    x = _finite(values, minimum=1)
    return exponential_interval_summary(x.size, float(x.mean()), confidence)


def interval(
    method: Method,
    values: ArrayLike,
    confidence: float = 0.95,
    approximation: Approximation = "auto",
) -> Interval:
    """The interval of `method` from raw values."""
    if method == "wilcoxon":
        return wilcoxon_interval(values, confidence, approximation)
    if method == "t":
        return t_interval(values, confidence)
    if method == "exponential":
        return exponential_interval(values, confidence)
    raise InvalidInput(f"unknown interval method {method!r}", field="method")


def metric_interval(
    metric: str,
    values: ArrayLike,
    confidence: float = 0.95,
    approximation: Approximation = "auto",
) -> Interval | None:
    """The interval of `metric` (docs/statistics.md), or None when there are too few values."""
    x = np.asarray(values, dtype=float)
    x = x[np.isfinite(x)]
    method = interval_method(metric)
    if x.size < (1 if method == "exponential" else 2):
        return None
    return interval(method, x, confidence, approximation)
