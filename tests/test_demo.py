"""`iia demo` end to end on a small scale: runs, report, summary, determinism."""

from __future__ import annotations

from pathlib import Path

import psycopg
import pytest

from service.demo import DemoOptions, run_demo
from service.planner.params import IIAParams
from service.settings import Settings
from tests.conftest import fresh_database


def _metrics(conn: psycopg.Connection, terrain: str) -> list[tuple[object, ...]]:
    return conn.execute(
        "SELECT m.category, rc.name, r.seed, round(m.cd::numeric, 9), round(m.ccd::numeric, 9),"
        " round(m.nrd_r::numeric, 9), round(m.hrl::numeric, 9), m.n_observations"
        " FROM iia.run_metrics m JOIN iia.run r ON r.id = m.run_id"
        " JOIN iia.route_config rc ON rc.id = r.route_config_id"
        " JOIN iia.terrain t ON t.id = m.terrain_id WHERE t.name = %s ORDER BY 1, 2, 3",
        (terrain,),
    ).fetchall()


@pytest.mark.slow
def test_demo_runs_reports_and_is_deterministic(tmp_path: Path) -> None:
    with fresh_database("iia_demo") as url:
        settings = Settings(database_url=url)  # type: ignore[arg-type]
        opts = DemoOptions(
            out=tmp_path / "a",
            seeds=3,
            configs=2,
            params=IIAParams(goal_weight=1.0),
            settings=settings,
        )
        with psycopg.connect(url) as conn:
            result = run_demo(conn, opts)
            first = _metrics(conn, opts.terrain)
            assert result.runs == {"BOT": 2, "IIA": 6}
            assert len(first) == 8
            assert {r[0] for r in first} == {"BOT", "IIA"}
            # A* walks the shortest path: CD close to its planned length ratio, never < 1
            assert all(float(r[3]) >= 1.0 for r in first)  # type: ignore[arg-type]
            summary = result.summary.read_text()
            assert "A* walks" in summary and "IIA*" in summary and "Mann–Whitney" in summary
            assert (tmp_path / "a" / "report.md").exists()
            assert any(p.suffix == ".png" for p in result.files)
            # the same options again (the terrain is reloaded): the same runs, value for value
            run_demo(conn, DemoOptions(**{**opts.__dict__, "out": tmp_path / "b"}))
            assert _metrics(conn, opts.terrain) == first
