"""`iia reproduce ut2004` end to end on a generated UT2004-sized navmesh (15 × 15 cells,
1,283 navpoints): every band reported, counts consistent and recounted from the stored
metrics, the published shares printed and equal to the transcribed tables."""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import networkx as nx
import numpy as np
import psycopg
import pytest
from typer.testing import CliRunner

from loaders.navmesh import NavmeshOptions, load_navmesh
from service.cli.main import app
from service.errors import InvalidInput, NotConnected
from service.reproduce import (
    ALL_FOUR,
    ENDINGS,
    LISTING_RULES,
    ReproduceOptions,
    largest_component,
    reproduce_ut2004,
)
from service.reproduce_pairs import PERIMETER_BAND, choose_pairs
from service.reproduce_report import blind_hint, endings_line, near_hint
from service.runs import get_runs
from service.stats.bands import BAND_METRICS
from service.stats.published import PUBLISHED_SHARES
from tests.conftest import DISSERTATION
from tests.support.graphs import graph, navpoint_ids
from tests.support.navmesh_maps import grid_mesh, write_pogamut

TERRAIN = "repro-grid15"
runner = CliRunner()


@pytest.fixture(scope="module")
def grid(database_url: str, tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    """The generated map, loaded (committed) for the module and dropped after it."""
    tmp = tmp_path_factory.mktemp("repro")
    with psycopg.connect(database_url, autocommit=True) as c:
        load_navmesh(c, TERRAIN, write_pogamut(tmp / "g.navmesh", grid_mesh(15)), replace=True)
        load_navmesh(
            c, "repro-metres", write_pogamut(tmp / "m.navmesh", grid_mesh(3)),
            NavmeshOptions(unit_m=1.0), replace=True,
        )  # fmt: skip
    yield TERRAIN
    with psycopg.connect(database_url, autocommit=True) as c:
        c.execute("DELETE FROM iia.terrain WHERE name IN (%s, 'repro-metres')", (TERRAIN,))


def published_bands() -> dict[str, tuple[float, float]]:
    text = (Path(__file__).parents[1] / "service/stats/published_bands.csv").read_text()
    return {
        r["metric"]: (float(r["lower"]), float(r["upper"]))
        for r in csv.DictReader(text.splitlines())
    }


def test_published_shares_match_the_tables() -> None:
    with (DISSERTATION / "classification.csv").open() as f:
        rows = [r for r in csv.DictReader(f) if r["category"] in ("IIA", "BOT")]
    expected = {
        (r["category"], r["metric"].lower()): (
            int(r["assessed_human"]),
            int(r["assessed_human"]) + int(r["assessed_non_human"]),
            r["source"],
        )
        for r in rows
    }
    got = {
        (cat, m): (s.inside, s.total, s.table)
        for cat, shares in PUBLISHED_SHARES.items()
        for m, s in shares.items()
    }
    assert got == expected


def check_result(conn: psycopg.Connection, out: dict[str, Any], pairs: int, seeds: int) -> None:
    assert len(out["pairs"]) == pairs
    lo, hi = out["window_uu"]["used"]
    assert (lo, hi) == (5000.0, 15000.0)
    for p in out["pairs"]:
        d = conn.execute(
            "SELECT ST_Distance(ST_Force2D(a.geom), ST_Force2D(b.geom)) FROM iia.navpoint a,"
            " iia.navpoint b JOIN iia.terrain t ON t.id = b.terrain_id WHERE t.name = %s"
            " AND a.terrain_id = t.id AND a.ext_id = %s AND b.ext_id = %s",
            (TERRAIN, p["start"], p["destination"]),
        ).fetchone()
        assert d is not None and math.isclose(d[0], p["distance_uu"]) and lo <= d[0] <= hi
    assert out["params"]["td"] == 4500 and out["params"]["fov_deg"] == 105
    assert out["params"]["rl"] == 1500 and out["params"]["inc"] == 400
    loco = out["follow"]["locomotion"]
    assert loco["model"] == "ut2004" and math.isclose(loco["speed_m_s"], 440 * 0.01905)
    assert (loco["accel_uu_s2"], loco["ground_friction"], loco["switch_distance_uu"]) == (
        2048,
        8,
        80,
    )
    assert out["follow"]["dt_ms"] == 250
    bands = published_bands()
    for cat, n in (("IIA", pairs * seeds), ("BOT", pairs)):
        res = out["categories"][cat]
        assert res["runs"] == n and len(res["run_ids"]) == n
        assert set(res["bands"]) == {*BAND_METRICS, ALL_FOUR}
        for key, c in res["bands"].items():
            assert c["inside"] + c["outside"] + c["unassessed"] == n, (cat, key)
        stored = conn.execute(
            "SELECT category, cd, ccd, mcdd, nrd_r, hrl FROM iia_api.run_metrics WHERE run_id = ANY(%s)",
            (res["run_ids"],),
        ).fetchall()
        assert len(stored) == n and {r[0] for r in stored} == {res["category"]}
        all_four = 0
        for i, m in enumerate(BAND_METRICS, start=1):
            inside = [r[i] is not None and bands[m][0] <= r[i] <= bands[m][1] for r in stored]
            assert res["bands"][m]["inside"] == sum(inside), (cat, m)
        for r in stored:
            vals = dict(zip(BAND_METRICS, r[1:], strict=True))
            all_four += all(
                vals[m] is not None and bands[m][0] <= vals[m] <= bands[m][1]
                for m in ("cd", "ccd", "nrd_r", "hrl")
            )
        assert res["bands"][ALL_FOUR]["inside"] == all_four
        for m, s in PUBLISHED_SHARES[cat].items():
            assert res["bands"][m]["published"]["inside"] == s.inside
    check_endings(conn, out["categories"]["IIA"])


def no_endings() -> dict[str, dict[str, int]]:
    """Every way of ending, with no route."""
    return {e: {"runs": 0, "at_once": 0} for e in ENDINGS}


def check_endings(conn: psycopg.Connection, iia: dict[str, Any]) -> None:
    """The endings against each stored run's segments, as `GET /runs/{id}` gives them."""
    expected = no_endings()
    for run in get_runs(conn, iia["run_ids"]):
        last = run["segments"][-1]
        ending = (last["fallback"] or "in_sight") if last["kind"] == "final" else "reached"
        expected[ending]["runs"] += 1
        expected[ending]["at_once"] += len(run["segments"]) == 1
    assert iia["endings"] == expected
    assert sum(e["runs"] for e in expected.values()) == iia["runs"]


def test_reproduce_end_to_end(grid: str, conn: psycopg.Connection) -> None:
    out = reproduce_ut2004(conn, grid, ReproduceOptions(pairs=2, seeds=3, seed=5))
    check_result(conn, out, 2, 3)
    again = reproduce_ut2004(conn, grid, ReproduceOptions(pairs=2, seeds=3, seed=5, keep=False))
    assert again["pairs"] == out["pairs"]  # same seed, same pairs (configurations reused)
    for cat in ("IIA", "BOT"):
        assert again["categories"][cat]["bands"] == out["categories"][cat]["bands"]
        assert again["categories"][cat]["run_ids"] == []
    earlier = reproduce_ut2004(
        conn, grid, ReproduceOptions(pairs=2, seeds=3, seed=5, keep=False, locomotion="constant")
    )
    assert earlier["follow"]["locomotion"]["model"] == "constant"
    assert earlier["pairs"] == out["pairs"]  # the same routes, followed the earlier way
    assert earlier["categories"]["IIA"]["bands"]["cd"]["runs"] == 6


#: `iia reproduce ut2004 --starts uniform --seed 5` drew these pairs before the start rules
#: existed (the pairs of the commit before them, on the same generated map).
UNIFORM_SEED5 = [
    ("portal/147/162", "portal/154/173", 7125.0),
    ("poly/29", "portal/212/234", 9907.384),
    ("portal/82/83", "portal/129/130", 8551.316),
]


def hull_boundary_distance(xy: np.ndarray) -> np.ndarray:
    """Each point's distance to its convex hull's boundary, on its own: Andrew's monotone
    chain, then the distance to the nearest hull edge."""
    pts = sorted(map(tuple, xy.tolist()))

    def half(seq: list[tuple[float, float]]) -> list[tuple[float, float]]:
        out: list[tuple[float, float]] = []
        for p in seq:
            while (
                len(out) >= 2
                and (
                    (out[-1][0] - out[-2][0]) * (p[1] - out[-2][1])
                    - (out[-1][1] - out[-2][1]) * (p[0] - out[-2][0])
                )
                <= 0
            ):
                out.pop()
            out.append(p)
        return out[:-1]

    hull = np.array(half(pts) + half(pts[::-1]))
    a, b = hull, np.roll(hull, -1, axis=0)
    ab = b - a
    t = np.clip(((xy[:, None, :] - a) * ab).sum(-1) / (ab * ab).sum(-1), 0.0, 1.0)
    foot = a + t[..., None] * ab
    return np.asarray(np.linalg.norm(xy[:, None, :] - foot, axis=-1).min(axis=1))


def test_perimeter_starts_lie_on_the_hull_band(grid: str, conn: psycopg.Connection) -> None:
    """The default rule: every start within 5 % of the bounding-box diagonal of the convex
    hull's boundary (computed here on its own), as many candidates as lie in that band; the
    destinations still in the window; the same seed, the same pairs."""
    tid = conn.execute("SELECT id FROM iia.terrain WHERE name = %s", (grid,)).fetchone()
    assert tid is not None
    ids, xy = largest_component(conn, int(tid[0]))
    ext = {v: k for k, v in navpoint_ids(conn, int(tid[0])).items()}
    at = {ext[int(i)]: k for k, i in enumerate(ids)}
    dist = hull_boundary_distance(xy)
    band = PERIMETER_BAND * float(np.hypot(*np.ptp(xy, axis=0)))
    opts = ReproduceOptions(pairs=6, seeds=1, seed=3, keep=False)
    out = reproduce_ut2004(conn, grid, opts)
    assert ReproduceOptions().starts == "perimeter" and out["starts"]["rule"] == "perimeter"
    assert math.isclose(out["starts"]["band_uu"], band)
    assert out["starts"]["navpoints"] == int((dist <= band + 1e-6).sum())
    assert 0 < out["starts"]["navpoints"] < len(ids) / 2
    lo, hi = out["window_uu"]["used"]
    for p in out["pairs"]:
        assert dist[at[p["start"]]] <= band + 1e-6, p
        assert lo <= p["distance_uu"] <= hi
    assert {p["config"] for p in out["pairs"]} == {
        f"ut2004-perimeter-3-{i:02d}" for i in range(1, 7)
    }
    assert reproduce_ut2004(conn, grid, opts)["pairs"] == out["pairs"]
    uniform = reproduce_ut2004(conn, grid, ReproduceOptions(pairs=6, seeds=1, seed=3, keep=False,
                                                            starts="uniform"))  # fmt: skip
    assert max(dist[at[p["start"]]] for p in uniform["pairs"]) > band  # the rule matters here


def test_uniform_starts_keep_the_earlier_pairs(grid: str, conn: psycopg.Connection) -> None:
    args = ["reproduce", "ut2004", "--terrain", grid, "--pairs", "3", "--seeds", "1",
            "--seed", "5", "--starts", "uniform", "--discard", "--json"]  # fmt: skip
    res = runner.invoke(app, args)
    assert res.exit_code == 0, res.output
    out = json.loads(res.output)
    assert out["starts"] == {"rule": "uniform", "navpoints": out["component_navpoints"],
                             "band_uu": None, "farthest_from_hull_uu": None}  # fmt: skip
    got = [(p["start"], p["destination"], round(p["distance_uu"], 3)) for p in out["pairs"]]
    assert got == UNIFORM_SEED5
    assert [p["config"] for p in out["pairs"]] == ["ut2004-5-01", "ut2004-5-02", "ut2004-5-03"]
    text = runner.invoke(app, args[:-1])
    assert text.exit_code == 0 and "starts: any navpoint" in text.output
    bad = runner.invoke(app, [*args[:-1], "--starts", "edge"])
    assert bad.exit_code == 2 and "starts is perimeter or uniform" in bad.output


def test_a_window_no_perimeter_start_fits_says_so() -> None:
    """A ring of 24 navpoints 10,000 uu from a dense core: the ring is the perimeter, and no
    ring navpoint has another within 50-200 uu, while the core's do."""
    ring = [(1e4 * math.cos(a), 1e4 * math.sin(a)) for a in np.linspace(0, 2 * math.pi, 25)[:-1]]
    core = [(100.0 * i, 100.0 * j) for i in range(10) for j in range(10)]
    xy = np.array(ring + core)
    ids = np.arange(len(xy), dtype=np.int64) + 1
    with pytest.raises(
        NotConnected, match="whose start lies on the perimeter .24 of .* use --starts"
    ):
        choose_pairs("ring", ids, xy, (50.0, 200.0), 2, 0, "perimeter")
    drawn, starts = choose_pairs("ring", ids, xy, (50.0, 200.0), 2, 0, "uniform")
    assert len(drawn) == 2 and all(s > 24 for s, _, _ in drawn) and starts.rule == "uniform"
    drawn, starts = choose_pairs("ring", ids, xy, (5000.0, 21000.0), 3, 0, "perimeter")
    assert sorted(starts.index.tolist()) == list(range(24))
    assert len(drawn) == 3 and all(s <= 24 for s, _, _ in drawn)
    with pytest.raises(NotConnected, match="no connected pair 1-2 uu apart in its largest"):
        choose_pairs("ring", ids, xy, (1.0, 2.0), 2, 0, "perimeter")


def test_cli_text_and_json(grid: str, conn: psycopg.Connection) -> None:
    args = ["reproduce", "ut2004", "--terrain", grid, "--pairs", "2", "--seeds", "3",
            "--seed", "7", "--category-prefix", "R7-", "--discard"]  # fmt: skip
    text = runner.invoke(app, args)
    assert text.exit_code == 0, text.output
    assert "followed by the ut2004 walker" in text.output
    ended = [line for line in text.output.splitlines() if line.startswith("IIA* routes ended: ")]
    assert len(ended) == 1, text.output
    for label in ("CD", "CCD", "MCDD", "NRD R", "HRL", "all four"):
        assert any(line.startswith(label + " ") for line in text.output.splitlines()), label
    for published in ("31/37 (84 %)", "30/37 (81 %)", "26/37 (70 %)", "1/6 (17 %)", "0/6 (0 %)"):
        assert published in text.output
    res = runner.invoke(app, [*args, "--json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.output)
    assert set(out["categories"]) == {"IIA", "BOT"}
    assert out["categories"]["IIA"]["category"] == "R7-IIA"
    assert out["categories"]["IIA"]["runs"] == 6 and out["categories"]["BOT"]["runs"] == 2
    assert ended[0] == endings_line(out["categories"]["IIA"]["endings"])
    assert out["kept"] is False
    # the listing's rules unless asked otherwise, stated in the text
    assert {k: out["params"][k] for k in ("no_candidate", "td_check")} == LISTING_RULES
    assert "the destination is in view by its distance alone." in text.output
    sight = runner.invoke(app, [*args, "--td-check", "sight", "--json"])
    assert sight.exit_code == 0, sight.output
    assert json.loads(sight.output)["params"]["td_check"] == "sight"
    left = conn.execute("SELECT count(*) FROM iia.run WHERE category LIKE 'R7-%%'").fetchone()
    assert left == (0,)
    configs = conn.execute("SELECT count(*) FROM iia.route_config WHERE name LIKE 'R7-%%'")
    assert configs.fetchone() == (0,)  # the pair configurations it created went with them


def test_errors(grid: str, conn: psycopg.Connection) -> None:
    with pytest.raises(InvalidInput, match="not a UT2004 map"):
        reproduce_ut2004(conn, "repro-metres", ReproduceOptions(pairs=1, seeds=1))
    with pytest.raises(NotConnected, match="no connected pair 20,000 uu or more apart"):
        reproduce_ut2004(conn, grid, ReproduceOptions(min_distance=20000, max_distance=30000))
    with pytest.raises(InvalidInput, match="starts is perimeter or uniform"):
        reproduce_ut2004(conn, grid, ReproduceOptions(starts="edge"))
    with pytest.raises(InvalidInput, match="locomotion is ut2004 or constant"):
        reproduce_ut2004(conn, grid, ReproduceOptions(locomotion="human"))
    with pytest.raises(InvalidInput, match="td_check is distance or sight"):
        reproduce_ut2004(conn, grid, ReproduceOptions(td_check="seen"))
    with pytest.raises(InvalidInput, match="at most 1000"):
        reproduce_ut2004(conn, grid, ReproduceOptions(pairs=50, seeds=100))
    res = runner.invoke(app, ["reproduce", "ut2004", "--terrain", grid, "--seeds", "500"])
    assert res.exit_code != 0


def test_pairs_come_from_the_largest_strongly_connected_component(
    database_url: str, tmp_path: Path
) -> None:
    """A floor of 4 × 4 cells above one of 6 × 6, joined by a drop (one-way): one component
    without directions, but from the lower floor the upper cannot be reached, so every pair
    lies on the lower floor (networkx's strongly connected components, independently)."""
    upper = grid_mesh(4, holes=0.0)
    lower = [[(x + 3100.0, y, z - 300.0) for x, y, z in poly] for poly in grid_mesh(6, holes=0.0)]
    path = write_pogamut(tmp_path / "drop.navmesh", upper + lower)
    with psycopg.connect(database_url, autocommit=True) as c:
        report = load_navmesh(
            c, "repro-drop", path, NavmeshOptions(jump_gap=150, max_drop=400), replace=True
        )
        assert report.counts["components_after_links"] == 1
        try:
            row = c.execute("SELECT id FROM iia.terrain WHERE name = 'repro-drop'").fetchone()
            assert row is not None
            tid = int(row[0])
            g = graph(c, tid)
            strong = max(nx.strongly_connected_components(g), key=len)
            assert nx.is_weakly_connected(g) and len(strong) < g.number_of_nodes()
            ids, _ = largest_component(c, tid)
            assert set(int(i) for i in ids) == strong
            res = reproduce_ut2004(c, "repro-drop", ReproduceOptions(pairs=3, seeds=1, keep=False))
            ext = navpoint_ids(c, tid)
            assert len(res["pairs"]) == 3 and res["component_navpoints"] == len(strong)
            for pair in res["pairs"]:
                assert ext[pair["start"]] in strong and ext[pair["destination"]] in strong
            assert res["categories"]["IIA"]["runs"] == 3 and res["categories"]["BOT"]["runs"] == 3
        finally:
            c.execute("DELETE FROM iia.terrain WHERE name = 'repro-drop'")


def test_the_endings_sentence() -> None:
    endings = no_endings()
    endings["in_sight"] = {"runs": 5, "at_once": 0}
    assert endings_line(endings) == ("IIA* routes ended: 5 with the destination in view within TD.")
    endings["no_candidate"] = {"runs": 4, "at_once": 3}
    endings["widen_cap"] = {"runs": 1, "at_once": 0}
    assert endings_line(endings) == (
        "IIA* routes ended: 5 with the destination in view within TD, 4 with no candidate"
        " left (A* to the destination) (3 at once), 1 with the widening cap (A* to the"
        " destination); at once: the first segment was the final A*, so the route is its"
        " pair's A* route."
    )


def test_the_blind_hint_comes_at_a_quarter() -> None:
    endings = no_endings()
    endings["no_candidate"] = {"runs": 6, "at_once": 4}
    assert blind_hint(endings, 17, "DOM-Core") is None  # 4 < 17 / 4
    hint = blind_hint(endings, 16, "DOM-Core")
    assert hint is not None and hint.startswith("4 of 16 routes found no candidate")
    assert "iia load navmesh --terrain DOM-Core --sight-gap W --replace FILE" in hint
    assert blind_hint(endings, 0, "DOM-Core") is None


def test_the_near_hint_comes_at_a_quarter() -> None:
    endings = no_endings()
    endings["in_sight"] = {"runs": 10, "at_once": 5}
    assert near_hint(endings, 21, 4500.0) is None  # 5 < 21 / 4
    hint = near_hint(endings, 20, 4500.0)
    assert hint is not None and hint.startswith("5 of 20 routes had the destination in view")
    assert "within TD (4,500 uu)" in hint and "--min-distance" in hint
    endings["no_candidate"] = {"runs": 5, "at_once": 5}  # not counted: no candidate, not near
    assert near_hint(endings, 21, 4500.0) is None
