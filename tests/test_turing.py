"""Turing-test analysis: a synthetic judges × routes matrix with known answers."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from scipy.stats import binomtest
from typer.testing import CliRunner

from service.cli.main import app
from service.errors import LoadError
from service.stats.turing import analyse, parse_turing_csv

# Table 6.9: correct identifications (of 72) per judge A–T; 635 of 1440 in all.
TABLE_6_9 = dict(
    zip(
        "ABCDEFGHIJKLMNOPQRST",
        [34, 27, 26, 20, 14, 6, 44, 55, 42, 23, 61, 31, 50, 13, 12, 11, 17, 57, 50, 42],
        strict=True,
    )
)
ROUTES = [f"UAH{i // 3 + 1}-{i % 3 + 1}-1a" for i in range(36)] + [
    f"IIA{i // 3 + 1}-{i % 3 + 1}a" for i in range(36)
]


def _matrix_csv() -> str:
    """Judge j answers the first k_j routes (in a judge-specific rotation) correctly."""
    lines = ["route," + ",".join(TABLE_6_9)]
    cells = {j: ["F"] * 72 for j in TABLE_6_9}
    for idx, (judge, k) in enumerate(TABLE_6_9.items()):
        for m in range(k):
            cells[judge][(m + 5 * idx) % 72] = "T"
    for r, route in enumerate(ROUTES):
        lines.append(route + "," + ",".join(cells[j][r] for j in TABLE_6_9))
    return "\n".join(lines) + "\n"


def _binom_two_sided(k: int, n: int) -> float:
    """Exact two-sided p for p = 0.5 (symmetric: twice the smaller tail), by direct sum."""
    lo = sum(math.comb(n, i) for i in range(0, k + 1))
    hi = sum(math.comb(n, i) for i in range(k, n + 1))
    total: int = 2**n
    return min(1.0, 2 * min(lo, hi) / total)


def test_table_6_9_totals_and_binomial_tests() -> None:
    res = analyse(parse_turing_csv(_matrix_csv()))
    assert res["trials"] == 1440 and res["total_correct"] == 635
    assert res["expected_correct"] == 720
    assert res["percent_correct"] == pytest.approx(44.1, abs=0.05)
    for j in res["judges"]:
        assert j["responses"] == 72 and j["correct"] == TABLE_6_9[j["judge"]]
        assert round(j["percent"]) == round(100 * TABLE_6_9[j["judge"]] / 72)
    assert res["p_two_sided"] == pytest.approx(_binom_two_sided(635, 1440), rel=1e-9)
    assert res["p_two_sided"] == pytest.approx(binomtest(635, 1440).pvalue, rel=1e-12)
    better = sum(math.comb(1440, i) for i in range(635, 1441)) / 2**1440
    assert res["p_better_than_chance"] == pytest.approx(better, rel=1e-9)
    assert res["p_better_than_chance"] > 0.99  # fewer correct than chance: IIA* passes


def test_per_route_judged_human_shares() -> None:
    text = "route,j1,j2,j3,j4\nUAH1,T,T,F,T\nIIA1,T,F,F,\nIIA2,T,T,T,T\n"
    res = analyse(parse_turing_csv(text))
    routes = {r["route"]: r for r in res["routes"]}
    assert routes["UAH1"]["source"] == "human"
    assert routes["UAH1"]["judged_human_share"] == pytest.approx(3 / 4)  # T on a human = human
    assert routes["IIA1"]["judged_human"] == 2 and routes["IIA1"]["responses"] == 3
    assert routes["IIA2"]["judged_human_share"] == 0.0
    assert res["trials"] == 11 and res["total_correct"] == 8
    assert [j["responses"] for j in res["judges"]] == [3, 3, 3, 2]
    assert res["by_source"]["algorithm"]["judged_human"] == 2


def test_human_prefix_decides_the_source() -> None:
    res = analyse(parse_turing_csv("route,a\nH-1,T\nX-2,T\n"), human_prefix="H-")
    assert [r["source"] for r in res["routes"]] == ["human", "algorithm"]


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("route,a,b\nUAH1,T,Q\n", ":2: field 'b': expected T or F"),
        ("route,a\nUAH1,T,F\n", ":2: expected 2 columns"),
        ("route,a,a\nUAH1,T,F\n", ":1: judge names"),
        ("route\nUAH1\n", ":1: need a route id column"),
        ("route,a\nUAH1,T\nUAH1,F\n", ":3: route 'UAH1' appears twice"),
    ],
)
def test_malformed_matrices_name_line_and_field(text: str, needle: str) -> None:
    with pytest.raises(LoadError) as exc:
        parse_turing_csv(text, "m.csv")
    assert needle in exc.value.message and exc.value.message.startswith("m.csv")


def test_cli_turing_json(tmp_path: Path) -> None:
    f = tmp_path / "d2.csv"
    f.write_text(_matrix_csv())
    r = CliRunner().invoke(app, ["turing", str(f), "--json"])
    assert r.exit_code == 0, r.output
    data = json.loads(r.stdout)
    for key in (
        "total_correct",
        "trials",
        "expected_correct",
        "p_two_sided",
        "p_better_than_chance",
        "judges",
        "routes",
    ):
        assert key in data
    assert data["total_correct"] == 635 and len(data["routes"]) == 72
    bad = tmp_path / "bad.csv"
    bad.write_text("route,a\nUAH1,maybe\n")
    r = CliRunner().invoke(app, ["turing", str(bad), "--json"])
    assert r.exit_code == 2 and "bad.csv:2" in r.output
