"""The transcribed tables of tests/fixtures/dissertation/ checked against themselves: standard
errors, union sizes and means, row totals, the thresholds the text derives from the tables.
A mistyped digit breaks one of these; the printed defects are the ones the `note`s name."""

from __future__ import annotations

import csv
import math

import pytest
from scipy import stats

from service.stats.groups import NAMED_UNIONS as UNIONS
from tests.conftest import DISSERTATION

HUMANS = ("H1", "H2", "H3", "H4")


def _rows(name: str) -> list[dict[str, str]]:
    with open(DISSERTATION / name, newline="") as f:
        return list(csv.DictReader(f))


def _summary(name: str, jitter: str | None = None) -> dict[str, dict[str, str]]:
    return {r["category"]: r for r in _rows(name) if jitter is None or r["jitter_deg"] == jitter}


def _half_unit(printed: str) -> float:
    """Half a unit of the last printed digit: the largest rounding error of the value."""
    decimals = len(printed.partition(".")[2])
    return 0.5 * 10.0**-decimals


SUMMARIES = [
    ("cd_categories.csv", None),
    ("ccd_summary.csv", "0"),
    ("ccd_summary.csv", "1"),
    ("mcdd_summary.csv", "0"),
    ("mcdd_summary.csv", "1"),
]


@pytest.mark.parametrize(("name", "jitter"), SUMMARIES)
def test_standard_errors_are_sd_over_root_n(name: str, jitter: str | None) -> None:
    for cat, r in _summary(name, jitter).items():
        se = float(r["sd"]) / math.sqrt(int(r["n"]))
        # printed to 2 decimals (CD) or 3-4 significant digits (CCD, MCDD)
        assert float(r["se_mean"]) == pytest.approx(se, abs=0.011, rel=0.005), (name, cat)


@pytest.mark.parametrize(("name", "jitter"), SUMMARIES)
def test_unions_pool_their_categories(name: str, jitter: str | None) -> None:
    rows = _summary(name, jitter)
    for union, members in UNIONS.items():
        assert rows[union]["members"] == "+".join(members)
        printed = union
        if name.startswith("mcdd") and union in ("H8", "H9"):  # labels swapped, see `note`
            printed = "H9" if union == "H8" else "H8"
            assert "swapped" in rows[printed]["note"]
        n = sum(int(rows[c]["n"]) for c in members)
        mean = sum(int(rows[c]["n"]) * float(rows[c]["mean"]) for c in members) / n
        assert int(rows[printed]["n"]) == n, (name, union)
        # each printed mean is off by at most half a unit of its last digit
        slack = _half_unit(rows[printed]["mean"]) + max(
            _half_unit(rows[c]["mean"]) for c in members
        )
        assert abs(float(rows[printed]["mean"]) - mean) <= slack + 1e-9, (name, union)


def test_table_5_10_p_values_follow_from_tables_5_8_and_5_9() -> None:
    zero, one = _summary("ccd_summary.csv", "0"), _summary("ccd_summary.csv", "1")
    for cat, a in zero.items():
        b = one[cat]
        assert a["p_jitter_0_vs_1"] == b["p_jitter_0_vs_1"]
        p = stats.ttest_ind_from_stats(
            float(a["mean"]), float(a["sd"]), int(a["n"]),
            float(b["mean"]), float(b["sd"]), int(b["n"]),
        ).pvalue  # fmt: skip
        if cat == "H1":  # printed 0.823 (H11's value): noted
            assert round(p, 2) == 0.90 and "H11" in a["note"]
        else:
            assert float(a["p_jitter_0_vs_1"]) == pytest.approx(p, abs=0.0015), cat


def test_nrd_run_tables_have_the_runs_of_table_5_5() -> None:
    n = {c: int(r["n"]) for c, r in _summary("cd_categories.csv").items()}
    runs: dict[str, list[dict[str, str]]] = {}
    for r in _rows("nrd_runs.csv"):
        runs.setdefault(r["category"], []).append(r)
    for cat, rows in runs.items():
        assert len(rows) == n[cat], cat
        assert [int(r["row"]) for r in rows] == list(range(1, n[cat] + 1))
    h1 = [
        {k: v for k, v in r.items() if k not in ("category", "source", "note")} for r in runs["H1"]
    ]
    h4 = [
        {k: v for k, v in r.items() if k not in ("category", "source", "note")} for r in runs["H4"]
    ]
    assert h1 == h4 and all("Table 5.16" in r["note"] for r in runs["H4"])


def test_bands_are_the_extreme_human_bounds_of_their_tables() -> None:
    bands = {r["metric"]: (float(r["lower"]), float(r["upper"])) for r in _rows("thresholds.csv")}
    for metric, name, jitter, lo, hi in [
        ("CD", "cd_categories.csv", None, "wilcoxon_ci_lower", "wilcoxon_ci_upper"),
        ("CCD", "ccd_summary.csv", "0", "ci_lower", "ci_upper"),
        ("MCDD", "mcdd_summary.csv", "0", "ci_lower", "ci_upper"),
        ("HRL", "hrl_ci.csv", "0.005", "ci_lower", "ci_upper"),
    ]:
        rows = _summary(name, jitter)
        lower = min(float(rows[c][lo]) for c in HUMANS)
        upper = max(float(rows[c][hi]) for c in HUMANS)
        assert bands[metric] == (lower, upper), metric
    # NRD R: neither bound is in Table 5.15 (they come from the runs; test_stats_intervals).
    printed = _summary("nrd_r_ci.csv")
    assert bands["NRD_R"][0] not in {float(r["ci_lower"]) for r in printed.values()}
    assert bands["NRD_R"][1] not in {float(r["ci_lower"]) for r in printed.values()}


def test_classification_rows_add_up_except_where_noted() -> None:
    by_metric: dict[str, dict[str, dict[str, str]]] = {}
    for r in _rows("classification.csv"):
        if r["phase"] == "validation":
            by_metric.setdefault(r["metric"], {})[r["category"]] = r

    def total(r: dict[str, str]) -> int:
        return int(r["assessed_non_human"]) + int(r["assessed_human"])

    runs = {c: total(by_metric["CD"][c]) for c in (*HUMANS, "BOT")}
    assert runs == {"H1": 21, "H2": 23, "H3": 22, "H4": 18, "BOT": 6}
    for metric, rows in by_metric.items():
        for cat, n in runs.items():
            if (metric, cat) == ("NRD_R", "H4"):
                assert total(rows[cat]) == 17 and rows[cat]["note"]
            else:
                assert total(rows[cat]) == n, (metric, cat)
        assert total(rows["all_humans"]) == sum(runs[c] for c in HUMANS)
        for col in ("assessed_non_human", "assessed_human"):
            summed = sum(int(rows[c][col]) for c in HUMANS)
            if metric in ("CCD", "NRD_R"):
                assert rows["all_humans"]["note"]
            else:
                assert int(rows["all_humans"][col]) == summed, (metric, col)
    iia = [r for r in _rows("classification.csv") if r["phase"] == "iia"]
    assert [r["metric"] for r in iia] == ["CD", "CCD", "NRD_R", "HRL"]
    assert {total(r) for r in iia} == {37}


def test_sample_trace_is_table_5_1() -> None:
    rows = _rows("sample_trace.csv")
    assert len(rows) == 8 and list(rows[0]) == ["timestamp_ms", "x", "y", "z", "vx", "vy"]
    t = [int(r["timestamp_ms"]) for r in rows]
    assert t[0] == 1288187592014 and t[-1] == 1288187593749
    assert all(200 <= b - a <= 300 for a, b in zip(t, t[1:], strict=False))  # about 250 ms
