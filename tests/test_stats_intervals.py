"""Intervals against the dissertation's tables (tests/fixtures/) and independent computations."""

from __future__ import annotations

import csv
import itertools
import json
import math

import numpy as np
import pytest
from typer.testing import CliRunner

from service.cli.main import app
from service.stats import intervals as iv
from tests.conftest import DISSERTATION


def _rows(name: str) -> list[dict[str, str]]:
    with open(DISSERTATION / name, newline="") as f:
        return list(csv.DictReader(f))


def _rel(a: float, b: float) -> float:
    return abs(a - b) / abs(b)


# --- Table 5.11 (CCD t intervals) and Table 5.14 (MCDD exponential intervals) --------------


def test_ccd_t_intervals_reproduce_table_5_11() -> None:
    rows = [r for r in _rows("ccd_summary.csv") if r["ci_lower"]]
    assert len(rows) == 11
    for r in rows:
        res = iv.t_interval_summary(int(r["n"]), float(r["mean"]), float(r["sd"]))
        assert _rel(res.lower, float(r["ci_lower"])) < 0.002, r["category"]
        assert _rel(res.upper, float(r["ci_upper"])) < 0.002, r["category"]


def test_mcdd_exponential_intervals_reproduce_table_5_14() -> None:
    rows = [r for r in _rows("mcdd_summary.csv") if r["ci_lower"]]
    assert len(rows) == 11
    for r in rows:
        res = iv.exponential_interval_summary(int(r["n"]), float(r["mean"]))
        assert _rel(res.lower, float(r["ci_lower"])) < 0.001, r["category"]
        assert _rel(res.upper, float(r["ci_upper"])) < 0.001, r["category"]


def test_mcdd_h8_h9_labels_are_swapped_as_noted() -> None:
    rows = {r["category"]: r for r in _rows("mcdd_summary.csv") if r["jitter_deg"] == "0"}
    n = {c: int(rows[c]["n"]) for c in rows}
    # The printed H8 row holds the N of H3+H4 and the printed H9 row that of H1+H2+H3.
    assert n["H8"] == n["H3"] + n["H4"]
    assert n["H9"] == n["H1"] + n["H2"] + n["H3"]
    assert "swapped" in rows["H8"]["note"] and "swapped" in rows["H9"]["note"]


# --- Tables 5.16–5.20 (per-run NRD) --------------------------------------------------------


def test_nrd_rows_obey_the_circular_identities() -> None:
    rows = _rows("nrd_runs.csv")
    assert len(rows) == 18 + 19 + 19 + 18 + 6
    for r in rows:
        big_r = float(r["R"])
        assert abs(float(r["circular_variance"]) - (1 - big_r)) <= 1.5e-4, r
        assert abs(float(r["angular_deviation"]) - math.sqrt(2 * (1 - big_r))) <= 6e-4, r


def test_nrd_r_t_interval_gives_the_quoted_thresholds() -> None:
    rows = _rows("nrd_runs.csv")
    by_cat: dict[str, list[float]] = {}
    for r in rows:
        by_cat.setdefault(r["category"], []).append(float(r["R"]))
    # Table 5.19 (H4) is a copy of Table 5.16 (H1): unknown data, not used (fixtures README).
    assert by_cat["H4"] == by_cat["H1"]
    assert round(iv.t_interval(by_cat["H1"]).lower, 3) == 0.223
    assert round(iv.t_interval(by_cat["BOT"]).lower, 3) == 0.776


def test_t_interval_from_values_equals_the_summary_formula() -> None:
    x = np.random.default_rng(7).gamma(2.0, 3.0, size=23)
    a = iv.t_interval(x, 0.9)
    b = iv.t_interval_summary(x.size, float(x.mean()), float(x.std(ddof=1)), 0.9)
    assert a.lower == pytest.approx(b.lower) and a.upper == pytest.approx(b.upper)


# --- Wilcoxon signed-rank interval -----------------------------------------------------------


def _brute_counts(n: int) -> list[int]:
    counts = [0] * (n * (n + 1) // 2 + 1)
    for signs in itertools.product((0, 1), repeat=n):
        counts[sum(r for r, s in zip(range(1, n + 1), signs, strict=True) if s)] += 1
    return counts


@pytest.mark.parametrize("n", range(1, 13))
def test_signrank_distribution_equals_enumeration(n: int) -> None:
    assert list(iv.signrank_counts(n)) == _brute_counts(n)


def _v_statistic(x: np.ndarray, theta: float) -> float:
    """V+ of x − θ by ranking |x − θ| (no Walsh averages involved)."""
    d = x - theta
    order = np.argsort(np.abs(d))
    ranks = np.empty(len(d))
    ranks[order] = np.arange(1, len(d) + 1)
    return float(ranks[d > 0].sum())


@pytest.mark.parametrize("seed", range(8))
@pytest.mark.parametrize("confidence", [0.9, 0.95])
def test_exact_wilcoxon_interval_inverts_the_brute_force_test(seed: int, confidence: float) -> None:
    rng = np.random.default_rng(seed)
    n = int(rng.integers(5, 12))
    x = np.round(rng.normal(2.0, 1.0, size=n), 6)
    counts = _brute_counts(n)
    total: int = 2**n

    def p_two_sided(v: float) -> float:
        k = int(round(v))
        lo = sum(counts[: k + 1]) / total
        hi = sum(counts[k:]) / total
        return min(1.0, 2 * min(lo, hi))

    res = iv.wilcoxon_interval(x, confidence)
    assert res.details["approximation"] == "exact"
    w = iv.walsh_averages(x)
    alpha = 1 - confidence
    eps = 1e-9
    # Just inside both bounds the test does not reject; just outside it does (test inversion).
    assert p_two_sided(_v_statistic(x, res.lower + eps)) >= alpha - 1e-12
    assert p_two_sided(_v_statistic(x, res.upper - eps)) >= alpha - 1e-12
    assert p_two_sided(_v_statistic(x, res.lower - eps)) < alpha
    assert p_two_sided(_v_statistic(x, res.upper + eps)) < alpha
    d = res.details["d"]
    assert res.confidence == pytest.approx(1 - 2 * sum(counts[: d + 1]) / total)
    assert res.lower == w[d] and res.upper == w[-d - 1]


def test_exact_wilcoxon_n10_uses_the_9th_walsh_averages() -> None:
    x = np.array([1.1, 2.3, 0.7, 3.9, 1.8, 2.6, 0.2, 4.4, 1.5, 2.0])
    w = iv.walsh_averages(x)
    res = iv.wilcoxon_interval(x)
    assert (res.lower, res.upper) == (w[8], w[-9])  # statistics.md: 9th smallest, 9th largest


def test_exact_wilcoxon_on_the_hollander_wolfe_depression_example() -> None:
    # The example of R's ?wilcox.test (Hollander & Wolfe 1973, p. 29 ff.), differences x − y.
    # R's wilcox.test(x, y, paired = TRUE, alternative = "greater") prints V = 40,
    # p-value = 0.01953 = P(V <= 5 | n = 9) = 10/512. Its two-sided 95 % interval follows
    # R's stats/R/wilcox.test.R: qu = qsignrank(0.025, 9) = 6, bounds W[6] and W[45 - 6 + 1],
    # achieved confidence 1 - 2 psignrank(5, 9); computed here by hand from the 45 Walsh
    # averages: 0.010 and 0.786.
    x = np.array([1.83, 0.50, 1.62, 2.48, 1.68, 1.88, 1.55, 3.06, 1.30])
    y = np.array([0.878, 0.647, 0.598, 2.05, 1.06, 1.29, 1.06, 3.14, 1.29])
    assert iv.psignrank(5, 9) == pytest.approx(0.01953, abs=5e-6)
    assert iv.qsignrank(0.025, 9) == 6
    res = iv.wilcoxon_interval(x - y)
    assert res.lower == pytest.approx(0.010)
    assert res.upper == pytest.approx(0.786)
    assert res.confidence == pytest.approx(1 - 20 / 512)
    assert res.estimate == pytest.approx(0.46)  # R's (pseudo)median


@pytest.mark.parametrize("n", [6, 18, 19, 37, 38, 56, 74])
def test_normal_wilcoxon_follows_the_dissertation_d_formula(n: int) -> None:
    x = np.random.default_rng(n).lognormal(0.5, 0.6, size=n)
    d = math.floor(n * (n + 1) / 4 - 0.5 - 1.96 * math.sqrt(n * (n + 1) * (2 * n + 1) / 24))
    d = max(d, 0)
    w = np.sort([(x[i] + x[j]) / 2 for i in range(n) for j in range(i, n)])
    res = iv.wilcoxon_interval(x, approximation="normal")
    assert res.details["d"] == d
    assert (res.lower, res.upper) == (w[d], w[len(w) - d - 1])  # W_(d+1), W_(n_w - d)
    assert res.confidence >= 0.95


def test_wilcoxon_auto_falls_back_to_normal_with_ties() -> None:
    x = [1.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0]
    assert iv.wilcoxon_interval(x).details["approximation"] == "normal"
    assert iv.wilcoxon_interval(x, approximation="exact").details["approximation"] == "exact"


def test_cd_reference_table_is_consistent_with_the_band() -> None:
    rows = {r["category"]: r for r in _rows("cd_categories.csv")}
    humans = [rows[c] for c in ("H1", "H2", "H3", "H4")]
    lower = min(float(r["wilcoxon_ci_lower"]) for r in humans)
    upper = max(float(r["wilcoxon_ci_upper"]) for r in humans)
    thresholds = {r["metric"]: r for r in _rows("thresholds.csv")}
    assert (lower, upper) == (float(thresholds["CD"]["lower"]), float(thresholds["CD"]["upper"]))
    # The interval is one for the pseudomedian (Hodges–Lehmann), not the median: for the
    # right-skewed H1 (mean 4.18, median 2.54) it lies above the sample median.
    assert float(rows["H1"]["median"]) < float(rows["H1"]["wilcoxon_ci_lower"])
    for r in rows.values():
        assert float(r["wilcoxon_ci_lower"]) < float(r["wilcoxon_ci_upper"])
        # SE of the mean = SD / sqrt(N), to the printed rounding.
        assert float(r["se_mean"]) == pytest.approx(
            float(r["sd"]) / math.sqrt(int(r["n"])), abs=0.011
        )
    # BOT (n = 6): the normal-approximation d is 0, so the interval is [min, max] of the runs.
    x = np.random.default_rng(1).normal(1.15, 0.09, size=6)
    res = iv.wilcoxon_interval(x, approximation="normal")
    assert (res.details["d"], res.lower, res.upper) == (0, x.min(), x.max())


# --- by hand: `iia stats interval` -----------------------------------------------------------


def _cli(*args: str) -> dict[str, object]:
    result = CliRunner().invoke(app, ["stats", "interval", *args])
    assert result.exit_code == 0, result.output
    out: dict[str, object] = json.loads(result.stdout)
    return out


def test_cli_interval_by_hand() -> None:
    t = _cli("--method", "t", "--n", "18", "--mean", "31.42", "--sd", "17.96")
    assert t["lower"] == pytest.approx(22.49, rel=2e-3) and t["confidence"] == 0.95
    e = _cli("--method", "exponential", "--n", "805", "--mean", "16.54")
    assert e["lower"] == pytest.approx(15.39, rel=1e-3)
    assert e["upper"] == pytest.approx(17.68, rel=1e-3)
    w = _cli(
        "--method", "wilcoxon", "--values", "0.952,-0.147,1.022,0.43,0.62,0.59,0.49,-0.08,0.01"
    )
    assert (w["lower"], w["upper"]) == (pytest.approx(0.01), pytest.approx(0.786))
    wn = _cli("--method", "wilcoxon", "--approximation", "normal", "--values", "1,2,3,4,5,6,7,8")
    assert wn["details"]["approximation"] == "normal"  # type: ignore[index]


def test_cli_interval_rejects_bad_input() -> None:
    r = CliRunner().invoke(app, ["stats", "interval", "--method", "t", "--n", "5"])
    assert r.exit_code == 2 and "--mean" in r.output
    r = CliRunner().invoke(app, ["stats", "interval", "--method", "t", "--values", "1,a"])
    assert r.exit_code == 2 and "--values" in r.output
