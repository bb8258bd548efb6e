"""`write_report` / `iia report` on a small terrain: every file, real data in every figure."""

from __future__ import annotations

import csv
from collections.abc import Iterator
from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import psycopg
import pytest
from typer.testing import CliRunner

from service.attribution import OSM_ATTRIBUTION
from service.cli.main import app
from service.errors import InvalidInput
from service.report import figures, write_report
from tests.support.stats import Terrain, create_terrain, drop_terrain, populate

TABLES = (
    "summary",
    "intervals",
    "bands",
    "classification_reference",
    "classification_published",
    "mann_whitney",
    "runs",
    "nrd_runs",
)


#: A terrain with stored runs and the connection that made them.
World = tuple[psycopg.Connection, Terrain]
#: The report's folder and the files it wrote.
Report = tuple[Path, list[Path]]


@pytest.fixture(scope="module")
def osm_terrain(database_url: str) -> Iterator[World]:
    with psycopg.connect(database_url) as conn:
        terrain = create_terrain(conn, srid=32632, source="OSM Overpass extract")
        populate(conn, terrain, per_category=4, seed=31)
        yield conn, terrain
        drop_terrain(conn, terrain)


@pytest.fixture(scope="module")
def report(osm_terrain: World, tmp_path_factory: pytest.TempPathFactory) -> Report:
    conn, t = osm_terrain
    out = tmp_path_factory.mktemp("report") / "rep"
    return out, write_report(conn, t.name, out)


def _colour_fraction(path: Path) -> float:
    """Share of clearly coloured pixels (data), as opposed to white, black and grey (frame)."""
    img = mpimg.imread(path)[..., :3]
    chroma = img.max(axis=2) - img.min(axis=2)
    return float((chroma > 0.25).mean())


@pytest.mark.slow
def test_report_writes_every_promised_file(osm_terrain: World, report: Report) -> None:
    _, t = osm_terrain
    out, paths = report
    names = {p.name for p in paths}
    for table in TABLES:
        assert f"{table}.csv" in names and f"{table}.md" in names
    expected_png = (
        {f"route_route{k + 1}.png" for k in range(len(t.configs))}
        | {"heading_histograms.png"}
        | {f"intervals_{m}.png" for m in ("cd", "ccd", "mcdd", "nrd_r", "hrl")}
    )
    assert expected_png <= names
    assert "report.md" in names
    for p in paths:
        assert p.exists() and p.stat().st_size > 0, p
    assert sorted(p.name for p in out.iterdir()) == sorted(names)
    for p in paths:
        if p.suffix == ".png":
            img = mpimg.imread(p)
            assert img.shape[0] > 200 and img.shape[1] > 200
            assert float(img[..., :3].std()) > 0.02, p  # not blank
            assert _colour_fraction(p) > 0.001, p  # coloured data drawn, not only axes


@pytest.mark.slow
def test_report_tables_hold_the_stored_statistics(osm_terrain: World, report: Report) -> None:
    conn, t = osm_terrain
    tmp_path = report[0]
    with open(tmp_path / "summary.csv", newline="") as f:
        rows = {(r["category"], r["metric"]): r for r in csv.DictReader(f)}
    x = np.array(
        [
            r[0]
            for r in conn.execute(
                "SELECT ccd FROM iia_api.run_metrics WHERE terrain_id = %s AND category IN ('H1', 'H2')",
                (t.id,),
            ).fetchall()
        ]
    )
    h6 = rows[("H6", "ccd")]
    assert int(h6["n"]) == 8 and h6["members"] == "H1+H2"
    assert float(h6["mean"]) == pytest.approx(x.mean()) and float(h6["sd"]) == pytest.approx(
        x.std(ddof=1)
    )
    with open(tmp_path / "runs.csv", newline="") as f:
        assert len(list(csv.DictReader(f))) == 20
    with open(tmp_path / "classification_reference.csv", newline="") as f:
        cls = {(r["metric"], r["category"]): r for r in csv.DictReader(f)}
    bot = cls[("cd", "BOT")]
    assert int(bot["assessed_human"]) + int(bot["assessed_non_human"]) == 4
    md = (tmp_path / "report.md").read_text()
    assert OSM_ATTRIBUTION in md and "![intervals_cd](intervals_cd.png)" in md
    assert "| metric | category |" in (tmp_path / "summary.md").read_text()


def test_osm_detection() -> None:
    assert figures.terrain_is_osm({"srid": 32632, "source": None})
    assert figures.terrain_is_osm({"srid": 0, "source": "OpenStreetMap extract"})
    assert not figures.terrain_is_osm({"srid": 0, "source": "UT2004 McKenna"})
    assert figures.unit_label(0.01905) == "uu" and figures.unit_label(1.0) == "m"


def test_report_of_a_terrain_without_runs(database_url: str, tmp_path: Path) -> None:
    with psycopg.connect(database_url) as conn:
        t = create_terrain(conn)
        try:
            with pytest.raises(InvalidInput, match="no runs"):
                write_report(conn, t.name, tmp_path)
        finally:
            drop_terrain(conn, t)


@pytest.mark.slow
def test_cli_report_on_a_game_terrain(database_url: str, tmp_path: Path) -> None:
    with psycopg.connect(database_url) as conn:
        t = create_terrain(conn, srid=0, source="UT2004 navpoint dump")
        try:
            populate(conn, t, per_category=2, seed=41)
            out = tmp_path / "o"
            r = CliRunner().invoke(app, ["report", "--terrain", t.name, "--out", str(out)])
            assert r.exit_code == 0, r.output
            assert str(out / "intervals_hrl.png") in r.stdout
            assert OSM_ATTRIBUTION not in (out / "report.md").read_text()
        finally:
            drop_terrain(conn, t)
    r = CliRunner().invoke(app, ["report", "--terrain", "missing", "--out", str(tmp_path)])
    assert r.exit_code == 2 and "no terrain named" in r.output


def _sections(md: str) -> list[str]:
    return [line[3:] for line in md.splitlines() if line.startswith("## ")]


def test_report_opens_with_the_summary_and_figures_and_appends_the_runs(
    report: tuple[Path, list[Path]],
) -> None:
    """Overview, basic statistics, figures, then the other tables; the per-run tables are
    linked CSV appendices, not hundreds of rows in report.md; no empty table or row."""
    out = report[0]
    md = (out / "report.md").read_text()
    sections = _sections(md)
    assert sections[:2] == ["Basic statistics by category", "Figures"], sections
    assert sections[-1] == "Appendices"
    assert (
        "Metrics per run" not in sections and "Normalized route direction per run" not in sections
    )
    assert "| run_id |" not in md and "(no data)" not in md
    assert "- [runs.csv](runs.csv) ([Markdown](runs.md)): metrics per run, 20 rows" in md
    assert md.index("![heading_histograms]") < md.index("## Confidence intervals by category")
    assert md.splitlines()[4].startswith(
        "20 runs with observations (BOT 4, H1 4, H2 4, H3 4, H4 4)"
    )
    with open(out / "bands.csv", newline="") as f:
        bands = list(csv.DictReader(f))
    assert bands and all(b["lower"] and b["upper"] for b in bands)


def test_a_report_without_human_runs_leaves_out_what_has_no_data(
    database_url: str, tmp_path: Path
) -> None:
    """No human runs: no reference bands, so no band-less rows and no reference
    classification (every run would be unassessed); the report names what it left out."""
    with psycopg.connect(database_url) as conn:
        t = create_terrain(conn, srid=32632, source="OSM Overpass extract")
        try:
            populate(conn, t, per_category=3, seed=7)
            conn.execute("DELETE FROM iia.run WHERE terrain_id = %s AND category <> 'BOT'", (t.id,))
            conn.commit()
            names = {p.name for p in write_report(conn, t.name, tmp_path)}
            assert "classification_reference.csv" not in names
            assert "classification_published.csv" in names
            with open(tmp_path / "bands.csv", newline="") as f:
                bands = list(csv.DictReader(f))
            assert {b["profile"] for b in bands} == {"published"}
            assert all(b["lower"] and b["upper"] for b in bands)
            md = (tmp_path / "report.md").read_text()
            assert "No band: reference cd" in md
            assert "No data for: " in md and "Classification of runs by the reference bands" in md
            assert "| reference |" not in md
        finally:
            drop_terrain(conn, t)
