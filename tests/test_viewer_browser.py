"""The route viewer in a real browser: Debian's headless Chromium driven by Playwright against a
live `iia serve` on the test database. Skips (saying why) when no browser can be had;
scripts/setup.sh installs one (apt `chromium`) where it can."""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import psycopg
import pytest
from psycopg import sql

from service.metric_catalogue import BY_NAME, STATISTICS, VALIDATED
from service.stats.assess import assess_run
from tests.support.graphs import Grid, ensure_grid
from tests.support.service import live_service
from tests.support.stats import Terrain, add_run

CHROMIUM = os.environ.get("IIA_CHROMIUM", "/usr/bin/chromium")
ARGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
]  # fmt: skip
ROUTE_RGB = (0xE6, 0x19, 0x4B)  # the first route colour of the viewer's palette
SECOND_RGB = (0x3C, 0xB4, 0x4B)
NETWORK_RGB = (0x8C, 0x96, 0xA0)
SHOTS = Path(os.environ.get("IIA_SCREENSHOTS", tempfile.gettempdir())) / "iia-viewer-shots"

playwright_api = pytest.importorskip(
    "playwright.sync_api", reason="the playwright package is not installed (pip install playwright)"
)
if not Path(CHROMIUM).exists():
    pytest.skip(
        f"no Chromium at {CHROMIUM}: install Debian's chromium (scripts/setup.sh does, as root)",
        allow_module_level=True,
    )


@pytest.fixture(scope="module")
def terrain(database_url: str) -> tuple[Grid, Terrain, list[int]]:
    """A 12 × 9 grid with one configuration and two human (H1) runs along it."""
    g = ensure_grid(database_url, "browser_grid", 12, 9, spacing=400.0, neighbours=8)
    with psycopg.connect(database_url) as conn:
        row = conn.execute(
            "INSERT INTO iia.route_config (terrain_id, name, start_id, dest_id)"
            " SELECT %s, 'across', a.id, b.id FROM iia.navpoint a, iia.navpoint b"
            " WHERE a.terrain_id = %s AND b.terrain_id = %s AND a.ext_id = 'g0_1'"
            "   AND b.ext_id = 'g11_7' RETURNING id",
            (g.id, g.id, g.id),
        ).fetchone()
        assert row is not None
        conn.commit()
        t = Terrain(g.id, g.name, [int(row[0])])
        humans = [add_run(conn, t, "H1", 0.4, 70 + k) for k in range(2)]
    return g, t, humans


@pytest.fixture(scope="module")
def service(database_url: str, terrain: Any) -> Iterator[str]:
    with live_service(database_url, ready="/ready") as base:
        yield base


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    with playwright_api.sync_playwright() as p:
        ctx = p.chromium.launch_persistent_context(
            tempfile.mkdtemp(prefix="iia-chromium-"),
            executable_path=CHROMIUM,
            headless=True,
            args=ARGS,
            viewport={"width": 1300, "height": 850},
        )
        try:
            yield ctx
        finally:
            ctx.close()


@pytest.fixture
def page(browser: Any) -> Iterator[Any]:
    pg = browser.new_page()
    errors: list[str] = []
    pg.on("pageerror", lambda e: errors.append(str(e)))
    yield pg
    pg.close()
    assert errors == [], errors


def _ready(pg: Any) -> None:
    pg.wait_for_function("document.body.dataset.state === 'ready'", timeout=30_000)


def _open(pg: Any, base: str, terrain: str) -> None:
    pg.goto(f"{base}/viewer/?terrain={terrain}")
    _ready(pg)
    pg.evaluate("viewer.settled()")


def _shot(pg: Any, name: str) -> np.ndarray:
    """A screenshot (kept in SHOTS for a person to look at) as an RGB array."""
    import matplotlib.image as mpimg

    SHOTS.mkdir(parents=True, exist_ok=True)
    path = SHOTS / f"{name}.png"
    pg.screenshot(path=str(path))
    rgb: np.ndarray = (np.asarray(mpimg.imread(path))[..., :3] * 255).round().astype(int)
    return rgb


def _near(img: np.ndarray, rgb: tuple[int, int, int], tol: int = 40) -> np.ndarray:
    close: np.ndarray = np.all(np.abs(img - np.array(rgb)) <= tol, axis=2)
    return close


def test_page_draws_the_terrain_network(page: Any, service: str, terrain: Any) -> None:
    g = terrain[0]
    tiles: list[int] = []
    page.on("response", lambda r: tiles.append(r.status) if ".mvt" in r.url else None)
    _open(page, service, g.name)
    assert page.input_value("#terrain") == g.name
    assert "108 navpoints" in page.text_content("#terrain-info")
    assert tiles and set(tiles) == {200}
    img = _shot(page, "terrain")
    box = page.locator("#map").bounding_box()
    inside = img[int(box["y"]) : int(box["y"] + box["height"]), int(box["x"]) :]
    assert _near(inside, NETWORK_RGB, 25).sum() > 2000  # the grey reachspecs are drawn
    configs = page.evaluate("viewer.state.view.configs.map(c => c.name)")
    assert configs == ["across"]


def test_plan_through_the_form_draws_the_route(
    page: Any, service: str, terrain: Any, database_url: str
) -> None:
    g = terrain[0]
    _open(page, service, g.name)
    sent: list[dict[str, Any]] = []
    page.on(
        "request",
        lambda r: (
            sent.append(json.loads(r.post_data or "{}"))
            if r.method == "POST" and r.url.endswith(f"/terrains/{g.name}/routes")
            else None
        ),
    )
    page.select_option("#plan-config", "across")
    page.fill("#seed", "11")
    page.fill("#seeds", "2")
    page.click("#params summary")
    page.fill("input[name=goal_weight]", "0.5")
    page.click("#plan-button")
    page.wait_for_function("document.querySelectorAll('#planned li').length === 2")
    _ready(page)
    body = {"algorithm": "iia", "config": "across", "params": {"goal_weight": 0.5}}
    assert sent == [{**body, "seed": 11}, {**body, "seed": 12}]
    ids = [
        int(x)
        for x in page.eval_on_selector_all("#planned li", "ls => ls.map(l => l.dataset.runId)")
    ]
    with psycopg.connect(database_url) as conn:
        stored = conn.execute(
            "SELECT id, seed, category, params->>'goal_weight' FROM iia.run WHERE id = ANY(%s)"
            " ORDER BY id",
            (ids,),
        ).fetchall()
    assert [(r[1], r[2], float(r[3])) for r in stored] == [(11, "IIA", 0.5), (12, "IIA", 0.5)]
    page.evaluate("viewer.settled()")
    img = _shot(page, "planned")
    # each route's colour lies under its path's vertices; the second (drawn on top) may
    # cover the first where they share streets
    box = page.locator("#map").bounding_box()
    red, green = _near(img, ROUTE_RGB), _near(img, SECOND_RGB)

    def hits(run_id: int, mask: np.ndarray) -> float:
        pixels = page.evaluate(f"viewer.pixelsOf('plan:{run_id}')")
        assert len(pixels) >= 2
        found = 0
        for x, y in pixels:
            xi, yi = int(round(x + box["x"])), int(round(y + box["y"]))
            found += bool(mask[yi - 2 : yi + 3, xi - 2 : xi + 3].any())
        return found / len(pixels)

    assert hits(ids[1], green) >= 0.9
    assert hits(ids[0], red | green) >= 0.9
    assert red.sum() > 100
    legend = page.eval_on_selector_all(".legend-entry", "es => es.map(e => e.textContent)")
    assert legend == [f"run {ids[0]}: IIA* seed 11", f"run {ids[1]}: IIA* seed 12"]
    colours = page.eval_on_selector_all(".legend-entry", "es => es.map(e => e.dataset.color)")
    assert len(set(colours)) == 2


def test_stored_human_run_shows_its_metrics_and_verdicts(
    page: Any, service: str, terrain: Any, database_url: str
) -> None:
    g, _, humans = terrain
    _open(page, service, g.name)
    page.click(f"#runs li[data-run-id='{humans[0]}'] button")
    page.wait_for_selector("#metrics")
    page.wait_for_selector("#verdicts")
    _ready(page)
    shown = page.eval_on_selector_all(
        "#metrics td[data-metric]",
        "ts => ts.map(t => [t.dataset.metric, t.dataset.value, t.textContent])",
    )
    with psycopg.connect(database_url) as conn:
        row = conn.execute(
            "SELECT cd, ccd, mcdd, nrd_r, hrl, n_observations FROM iia_api.run_metrics"
            " WHERE run_id = %s",
            (humans[0],),
        ).fetchone()
        published = assess_run(conn, humans[0], "published")
    assert row is not None
    # the catalogue's statistics in report order (GET /metrics), labelled with their units
    assert [m for m, _, _ in shown] == list(STATISTICS)
    labels = page.eval_on_selector_all("#metrics td[title]", "ts => ts.map(t => t.textContent)")
    assert labels[:3] == ["CD", "CCD (radians)", "MCDD (radians)"] and len(labels) == len(shown)
    by = {m: (float(v), text) for m, v, text in shown}
    for name, value in zip(
        ("cd", "ccd", "mcdd", "nrd_r", "hrl", "n_observations"), row, strict=True
    ):
        assert by[name][0] == pytest.approx(float(value), rel=1e-12), name
        assert float(by[name][1]) == pytest.approx(float(value), rel=1e-4), name
    verdict = page.text_content("#verdicts th[data-profile=published]")
    assert verdict == published["verdict"]
    assert page.locator("#run-title").text_content() == f"#{humans[0]}"
    img = _shot(page, "human-run")
    pixels = page.evaluate(f"viewer.pixelsOf('trace:{humans[0]}')")
    assert pixels and len(pixels) > 10
    assert img.shape[0] > 0


def test_compare_averages_the_validated_metrics_per_category(
    page: Any, service: str, terrain: Any, database_url: str
) -> None:
    g, t, _ = terrain
    _open(page, service, g.name)
    page.click("#compare-panel summary")
    page.select_option("#compare-config", "across")
    page.click("#compare-button")
    page.wait_for_selector("#compare-table")
    _ready(page)
    heads = page.eval_on_selector_all(
        "#compare-table th[data-metric]", "ts => ts.map(t => [t.dataset.metric, t.textContent])"
    )
    assert heads == [[m, f"mean {BY_NAME[m].label}"] for m in VALIDATED]
    rows = page.eval_on_selector_all(
        "#compare-table tr", "rs => rs.slice(1).map(r => [...r.cells].map(c => c.textContent))"
    )
    h1 = [r for r in rows if r[0].strip() == "H1"]
    assert len(h1) == 1
    with psycopg.connect(database_url) as conn:
        avgs = sql.SQL(", ").join(sql.SQL("avg({})").format(sql.Identifier(m)) for m in VALIDATED)
        means = conn.execute(
            sql.SQL(
                "SELECT count(*), {} FROM iia_api.run_metrics m JOIN iia.run r ON r.id = m.run_id"
                " WHERE r.route_config_id = %s AND r.category = 'H1'"
            ).format(avgs),
            (t.configs[0],),
        ).fetchone()
    assert means is not None and means[0] >= 2
    for shown, want in zip(h1[0][2:], means[1:], strict=True):
        assert float(shown) == pytest.approx(float(want), rel=1e-3)


def test_mark_a_turing_sheet_and_the_answers_are_stored(
    page: Any, service: str, terrain: Any, database_url: str
) -> None:
    g, _, humans = terrain
    _open(page, service, g.name)
    # two human runs and one planned, followed IIA* run
    planned = httpx.post(
        f"{service}/terrains/{g.name}/routes",
        json={"config": "across", "seed": 5, "params": {"goal_weight": 0.5}},
    )
    planned.raise_for_status()
    iia = planned.json()["run_id"]
    httpx.post(f"{service}/runs/{iia}/follow", json={}).raise_for_status()
    page.reload()
    _ready(page)
    for rid in (*humans, iia):
        page.check(f"#runs li[data-run-id='{rid}'] input.pick")
    page.click("#turing-panel summary")
    page.click("#sheet-button")
    page.wait_for_selector("#judge-link")
    _ready(page)
    href = page.get_attribute("#judge-link", "href")
    assert href is not None
    sheet_id = int(href.split("id=")[1])
    page.goto(service + href)
    _ready(page)
    page.evaluate("sheetPage.settled()")
    codes = page.eval_on_selector_all(".card", "cs => cs.map(c => c.dataset.code)")
    assert codes == ["R01", "R02", "R03"]
    text = page.content()
    for leak in ("H1", "IIA*", "run_id"):
        assert leak not in text
    page.fill("#judge", "judge-7")
    marks = {"R01": "human", "R02": "not", "R03": "human"}
    for code, value in marks.items():
        page.check(f".card[data-code='{code}'] input[value='{value}']")
    _shot(page, "sheet")
    page.click("#submit")
    page.wait_for_function("document.getElementById('done').textContent.startsWith('Stored')")
    assert page.text_content("#done") == "Stored 3 answers. Thank you, judge-7."
    with psycopg.connect(database_url) as conn:
        rows = conn.execute(
            "SELECT code, judged_human FROM iia.turing_answer WHERE sheet_id = %s AND judge = %s"
            " ORDER BY code",
            (sheet_id, "judge-7"),
        ).fetchall()
    assert rows == [("R01", True), ("R02", False), ("R03", True)]
