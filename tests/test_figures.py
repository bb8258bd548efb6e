"""What the report's figures show: the network behind the routes, one colour per run with a
legend of runs, axes in metres from the terrain's corner, the configuration's destination
(not where a trace stopped), heading histograms drawn from every configuration, interval
labels that never meet."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any, cast

import matplotlib.colors as mcolors
import numpy as np
import psycopg
import pytest
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.text import Text

from service.report import figures
from service.stats.bands import published_profile
from tests.support.graphs import ensure_grid
from tests.support.stats import Terrain, add_run

UNIT_M = 0.01905


@pytest.fixture(scope="module")
def terrain(database_url: str) -> Iterator[tuple[dict[str, Any], dict[str, list[int]], int]]:
    """A 10 × 8 grid (origin 1000, 2000) with two configurations; H1 runs (one stopping
    short), IIA runs on both configurations, one A* run."""
    g = ensure_grid(database_url, "figure_grid", 10, 8, spacing=500.0, origin=(1000.0, 2000.0))
    with psycopg.connect(database_url) as conn:
        cfgs = []
        for name, a, b in (("west-east", "g0_1", "g9_6"), ("south-north", "g2_0", "g7_7")):
            row = conn.execute(
                "INSERT INTO iia.route_config (terrain_id, name, start_id, dest_id)"
                " SELECT %s, %s, a.id, b.id FROM iia.navpoint a, iia.navpoint b"
                " WHERE a.terrain_id = %s AND b.terrain_id = %s AND a.ext_id = %s"
                "   AND b.ext_id = %s RETURNING id",
                (g.id, name, g.id, g.id, a, b),
            ).fetchone()
            assert row is not None
            cfgs.append(int(row[0]))
        conn.commit()
        t = Terrain(g.id, g.name, cfgs)
        runs: dict[str, list[int]] = {"H1": [], "IIA": [], "BOT": []}
        for k in range(3):
            runs["H1"].append(add_run(conn, t, "H1", 0.5, 10 + k))
        for k in range(12):
            runs["IIA"].append(add_run(conn, t, "IIA", 0.4, 100 + k, config=k % 2))
        runs["BOT"].append(add_run(conn, t, "BOT", 0.0, 5))
        short = runs["H1"][0]  # this walker gave up half way
        conn.execute(
            "DELETE FROM iia.observation WHERE run_id = %s AND seq > (SELECT max(seq) / 2"
            " FROM iia.observation WHERE run_id = %s)",
            (short, short),
        )
        conn.commit()
        info = {"id": g.id, "name": g.name, "srid": 0, "unit_m": UNIT_M, "source": "grid"}
        yield info, runs, short


def _colour(line: Any) -> str:
    return str(mcolors.to_hex(line.get_color()))


def test_route_map_has_network_legend_runs_and_metre_axes(
    terrain: tuple[dict[str, Any], dict[str, list[int]], int],
    database_url: str,
    tmp_path_factory: pytest.TempPathFactory,
) -> None:
    info, runs, short = terrain
    out = tmp_path_factory.mktemp("figs")
    with psycopg.connect(database_url) as conn:
        assert len(figures.route_figures(conn, info, out)) == 2  # for a person to look at
    figs = dict(figures.route_figure_list(psycopg.connect(database_url), info))
    assert set(figs) == {"route_west-east", "route_south-north"}
    fig = figs["route_west-east"]
    overview, h1, iia = (ax for ax in fig.axes if ax.get_visible())
    # titles say what is shown
    assert "every category" in overview.get_title() and "category IIA" not in overview.get_title()
    assert "IIA*, 6 runs, one colour each" in iia.get_title()
    leg = overview.get_legend()
    assert leg is not None
    legend = [t.get_text() for t in leg.get_texts()]
    assert legend[:4] == ["walkable network", "H1: 3 runs", "IIA*: 6 runs", "A* (BOT): 1 run"]
    assert {"start", "destination", "end of a trace short of the destination"} <= set(legend)
    # the network behind: every reachspec of the frame, in metres
    nets = [c for c in overview.collections if isinstance(c, LineCollection)]
    with psycopg.connect(database_url) as conn:
        n_edges = conn.execute(
            "SELECT count(*) FROM iia.reachspec WHERE terrain_id = %s", (info["id"],)
        ).fetchone()[0]  # type: ignore[index]
        first = conn.execute(
            "SELECT ST_X(geom), ST_Y(geom) FROM iia.observation WHERE run_id = %s ORDER BY seq"
            " LIMIT 1",
            (runs["IIA"][0],),
        ).fetchone()
    assert len(nets) == 1 and len(nets[0].get_segments()) == n_edges
    # one colour per IIA* run, each in the legend by its id
    iia_lines: list[Any] = [
        ln for ln in iia.get_lines() if str(ln.get_label()).startswith("IIA* run")
    ]
    assert len(iia_lines) == 6 and len({_colour(ln) for ln in iia_lines}) == 6
    labels = {ln.get_label().split()[2] for ln in iia_lines}
    assert labels == {str(r) for r in runs["IIA"][0::2]}
    # metres from the terrain's south-west corner (1000, 2000)
    assert "m east" in iia.get_xlabel() and "m north" in iia.get_ylabel()
    line = next(ln for ln in iia_lines if ln.get_label().split()[2] == str(runs["IIA"][0]))
    assert first is not None
    assert line.get_xdata()[0] == pytest.approx((first[0] - 1000.0) * UNIT_M)
    assert line.get_ydata()[0] == pytest.approx((first[1] - 2000.0) * UNIT_M)
    # the destination is the configuration's (g9_6), not where the short trace ended
    h1_lines: list[Any] = list(h1.get_lines())
    dest = next(ln for ln in h1_lines if ln.get_label() == "destination")
    assert dest.get_xdata()[0] == pytest.approx(9 * 500 * UNIT_M)
    assert dest.get_ydata()[0] == pytest.approx((2000 + 6 * 500 - 2000) * UNIT_M)
    ends = next(ln for ln in h1_lines if ln.get_label().startswith("end of a trace"))
    assert len(ends.get_xdata()) == 1  # only the walker who gave up
    # a scale bar on every panel
    assert all(
        any(type(a).__name__ == "AnchoredSizeBar" for a in ax.artists) for ax in (overview, h1, iia)
    )


def test_heading_histograms_draw_from_every_configuration() -> None:
    rows = [(i, "IIA", i % 3, 0.0) for i in range(1, 61)] + [(100, "H1", None, 0.0)]
    chosen = figures.stratified_runs(rows, per_category=10)
    assert [cfg for _, cfg, _ in chosen["IIA"]] == [0, 1, 2] * 3 + [0]
    assert [rid for rid, _, _ in chosen["IIA"]][:3] == [3, 1, 2]
    assert chosen["H1"] == [(100, None, 0.0)]


def test_heading_histogram_titles_name_runs_and_configurations(
    terrain: tuple[dict[str, Any], dict[str, list[int]], int], database_url: str
) -> None:
    info, _, _ = terrain
    with psycopg.connect(database_url) as conn:
        fig = figures.heading_histogram_figure(conn, info)
    assert fig is not None
    titles = {ax.get_title().split(":")[0]: ax.get_title() for ax in fig.axes if ax.get_visible()}
    assert "of 12 runs on 2 configurations" in titles["IIA*"]
    assert "of 3 runs on 1 configuration" in titles["H1"]
    for ax in fig.axes:
        if ax.get_visible():
            heights = [cast(Any, p).get_height() for p in ax.patches]
            assert sum(heights) == pytest.approx(100.0)  # shares of the samples


def _texts(fig: Figure) -> list[Text]:
    """The texts drawn: annotations, titles, axis labels, legend entries, and the tick labels
    of ticks inside the view."""
    fig.canvas.draw()
    out: list[Text] = []
    for ax in fig.axes:
        out += [*ax.texts, ax.title, ax.xaxis.label, ax.yaxis.label]
        legend = ax.get_legend()
        if legend is not None:
            out += list(legend.get_texts())
        for axis, (lo, hi) in ((ax.xaxis, ax.get_xlim()), (ax.yaxis, ax.get_ylim())):
            for tick in axis.get_major_ticks():
                if min(lo, hi) <= tick.get_loc() <= max(lo, hi):
                    out.append(tick.label1)
    return [t for t in out if t.get_visible() and t.get_text().strip()]


def test_interval_labels_never_collide() -> None:
    cats = ["H1", "H2", "H3", "H4", "BOT", "IIA", "H6", "H7", "H8", "H9", "H10", "H11"]
    rows = [
        {
            "category": c,
            "metric": "cd",
            "interval": {
                "method": "wilcoxon",
                "lower": 1.2 + 0.01 * k,
                "upper": 1.25 + 0.01 * k,
                "estimate": 1.22 + 0.01 * k,
                "confidence": 0.95,
            },
        }  # fmt: skip
        for k, c in enumerate(cats)
    ]
    fig = figures.interval_figure(rows, [published_profile()], {"name": "t"}, "cd")
    assert fig is not None
    texts = _texts(fig)
    renderer = fig.canvas.get_renderer()  # type: ignore[attr-defined]
    boxes = [(t.get_text(), t.get_window_extent(renderer)) for t in texts]
    figbox = fig.bbox
    for name, b in boxes:
        assert b.x0 >= figbox.x0 - 1 and b.x1 <= figbox.x1 + 1, name
        assert b.y0 >= figbox.y0 - 1 and b.y1 <= figbox.y1 + 1, name
    for i, (na, a) in enumerate(boxes):
        for nb, b in boxes[i + 1 :]:
            assert not a.overlaps(b), (na, nb)
    assert len(fig.axes[0].texts) == 2 * len(rows)  # every bound is written
    assert "CD by category (95 %)" in fig.axes[0].get_title()
    assert np.isfinite(fig.axes[0].get_ylim()).all()
