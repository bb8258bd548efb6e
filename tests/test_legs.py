"""Trace-only terrains and legs: a GPS walk loaded into a terrain without a navigation graph,
cut into legs whose ends, samples and straight lines are known; a stop's position noise
ends no leg; legs on a navigation graph get route configurations between snapped ends."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import psycopg
import pytest
from typer.testing import CliRunner

from service.cli.main import app as cli
from service.legs import LegOptions, cut_points
from tests.support.graphs import ensure_grid

START_UTM = (590_000.0, 5_970_000.0)  # EPSG:32632, in Lübeck


def _walk() -> np.ndarray:
    """x, y (UTM metres) every second: 600 m east at 1.25 m/s, a 120 s stop with ±1.5 m of
    noise, 600 m north."""
    rng = np.random.default_rng(1)
    east = [(START_UTM[0] + 1.25 * i, START_UTM[1]) for i in range(481)]
    x1 = east[-1][0]
    stop = [
        (x1 + rng.uniform(-1.5, 1.5), START_UTM[1] + rng.uniform(-1.5, 1.5)) for _ in range(120)
    ]
    north = [(x1, START_UTM[1] + 1.25 * i) for i in range(1, 481)]
    return np.array(east + stop + north)


def _gpx(path: Path, xy: np.ndarray) -> Path:
    from pyproj import Transformer

    to_wgs = Transformer.from_crs(32632, 4326, always_xy=True)
    lon, lat = to_wgs.transform(xy[:, 0], xy[:, 1])
    points = "".join(
        f'<trkpt lat="{la:.8f}" lon="{lo:.8f}"><time>2024-05-01T10:{i // 60:02d}:{i % 60:02d}Z'
        "</time></trkpt>"
        if i < 3600
        else ""
        for i, (la, lo) in enumerate(zip(lat, lon, strict=True))
    )
    path.write_text(
        '<?xml version="1.0"?><gpx version="1.1" xmlns="http://www.topografix.com/GPX/1/1">'
        f"<trk><name>test-walk</name><trkseg>{points}</trkseg></trk></gpx>",
        encoding="utf-8",
    )
    return path


def test_cut_points_ignore_the_noise_of_a_stop() -> None:
    legs = cut_points(np.column_stack([_walk(), np.zeros(1081)]), 1.0, LegOptions(leg_m=300))
    assert [b - a for a, b in legs] == [240, 240, 360, 240]
    assert legs[0] == (0, 240) and legs[-1][1] == 1080
    with pytest.raises(Exception, match="leg_m"):
        cut_points(np.zeros((3, 3)), 1.0, LegOptions(leg_m=0))


def test_a_gps_walk_on_a_trace_only_terrain_cut_into_legs(
    database_url: str, tmp_path: Path
) -> None:
    run = CliRunner().invoke
    bad = run(cli, ["terrain", "create", "gps-bad", "--srid", "4326"])
    assert bad.exit_code == 2 and "not projected" in bad.output
    made = run(cli, ["terrain", "create", "gps-walks", "--utm-from", "data/gpx/luebeck-walk.gpx"])
    assert made.exit_code == 0 and "EPSG:32632" in made.output, made.output
    gpx = _gpx(tmp_path / "walk.gpx", _walk())
    load = ["load", "observations", str(gpx), "--terrain", "gps-walks", "--category", "WALK"]
    assert run(cli, [*load, "--subject", "lisa"]).exit_code == 0
    args = ["legs", "--terrain", "gps-walks", "--from-category", "WALK", "--category", "LEG"]
    out = run(cli, [*args, "--leg-m", "300", "--json"])
    assert out.exit_code == 0, out.output
    report = json.loads(out.output)
    assert report["legs"] == 4 and report["walks"] == 1 and report["configs"] == 0
    again = run(cli, [*args, "--leg-m", "300"])
    assert again.exit_code == 2 and "--replace" in again.output
    assert run(cli, [*args, "--leg-m", "300", "--replace"]).exit_code == 0
    with psycopg.connect(database_url) as conn:
        rows = conn.execute(
            "SELECT r.subject, r.route_config_id, m.n_observations, m.straight_line_distance,"
            " m.sl_from, (SELECT min(seq) FROM iia.observation o WHERE o.run_id = r.id)"
            " FROM iia.run r JOIN iia_api.run_metrics m ON m.run_id = r.id"
            " JOIN iia.terrain t ON t.id = r.terrain_id"
            " WHERE t.name = 'gps-walks' AND r.category = 'LEG' ORDER BY r.id"
        ).fetchall()
    # the legs share their end samples and cover the walk; projected back and forth, a
    # metre of the filter is a few millimetres off, so a cut may move by a sample or two
    samples = [r[2] for r in rows]
    assert sum(n - 1 for n in samples) == 1080
    assert sorted(samples)[:3] == pytest.approx([241] * 3, abs=8)
    assert max(samples) == pytest.approx(361, abs=8)  # the leg with the stop in it
    assert all(
        r[0] == "lisa" and r[1] is None and r[4] == "observations" and r[5] == 0 for r in rows
    )
    assert [r[3] for r in rows] == pytest.approx([300.0] * 4, abs=10.0)


def test_legs_on_a_navigation_graph_get_route_configurations(
    database_url: str, tmp_path: Path
) -> None:
    grid = ensure_grid(database_url, "legs-grid", 10, 10, spacing=100.0, unit_m=1.0)
    lines = ["timestamp_ms,x,y,z,vx,vy"]
    for i in range(0, 801):  # 800 units east along j = 2 at 1 unit/s, 3 units off the line
        lines.append(f"{i * 1000},{i},{203},0,1,0")
    log = tmp_path / "walk.csv"
    log.write_text("\n".join(lines) + "\n", encoding="utf-8")
    run = CliRunner().invoke
    load = ["load", "observations", str(log), "--terrain", "legs-grid", "--category", "W"]
    assert run(cli, load).exit_code == 0
    args = ["legs", "--terrain", "legs-grid", "--from-category", "W", "--category", "WL"]
    out = run(cli, [*args, "--leg-m", "200", "--json"])
    assert out.exit_code == 0, out.output
    assert json.loads(out.output)["configs"] == 4
    with psycopg.connect(database_url) as conn:
        rows = conn.execute(
            "SELECT c.name, s.ext_id, d.ext_id, m.sl_from, m.straight_line_distance"
            " FROM iia.run r JOIN iia.route_config c ON c.id = r.route_config_id"
            " JOIN iia.navpoint s ON s.id = c.start_id JOIN iia.navpoint d ON d.id = c.dest_id"
            " JOIN iia_api.run_metrics m ON m.run_id = r.id WHERE r.terrain_id = %s"
            " AND r.category = 'WL' ORDER BY r.id",
            (grid.id,),
        ).fetchall()
    assert [(r[1], r[2]) for r in rows] == [
        ("g0_2", "g2_2"),
        ("g2_2", "g4_2"),
        ("g4_2", "g6_2"),
        ("g6_2", "g8_2"),
    ]
    assert all(r[3] == "route_config" and math.isclose(r[4], 200.0) for r in rows)
    assert rows[0][0].endswith("-leg1")
