"""`iia demo` end to end on a small scale: A*, the dissertation's IIA* and the shipped
realistic profile, the shipped walks as the humans, report, summary, determinism."""

from __future__ import annotations

from pathlib import Path

import psycopg
import pytest

from service.calibration.inmemory import measurer
from service.calibration.walks import runs_as_walks
from service.demo import DemoOptions, run_demo
from service.settings import Settings
from tests.support.database import fresh_database


def _metrics(conn: psycopg.Connection, terrain: str) -> list[tuple[object, ...]]:
    return conn.execute(
        "SELECT m.category, rc.name, r.seed, round(m.cd::numeric, 9), round(m.ccd::numeric, 9),"
        " round(m.nrd_r::numeric, 9), round(m.hrl::numeric, 9), m.n_observations"
        " FROM iia_api.run_metrics m JOIN iia.run r ON r.id = m.run_id"
        " JOIN iia.route_config rc ON rc.id = r.route_config_id"
        " JOIN iia.terrain t ON t.id = m.terrain_id WHERE t.name = %s ORDER BY 1, 2, 3",
        (terrain,),
    ).fetchall()


@pytest.mark.slow
def test_demo_runs_reports_and_is_deterministic(tmp_path: Path) -> None:
    with fresh_database("iia_demo") as url:
        settings = Settings(database_url=url)  # type: ignore[arg-type]
        opts = DemoOptions(
            out=tmp_path / "a", seeds=3, dissertation_seeds=1, configs=2, settings=settings
        )
        with psycopg.connect(url) as conn:
            result = run_demo(conn, opts)
            first = _metrics(conn, opts.terrain)
            assert result.runs == {"BOT": 2, "REALISTIC": 6, "IIA": 2}
            assert len(first) == 10 and {r[0] for r in first} == {"BOT", "IIA", "REALISTIC"}
            assert all(float(r[3]) >= 1.0 for r in first)  # type: ignore[arg-type]
            # the realistic walker walks as its profile says (sensor: one fix a second),
            # the dissertation's runs at the bot's 250 ms
            follow: dict[str, str] = dict(
                conn.execute(
                    "SELECT DISTINCT r.category, r.params->'follow'->'locomotion'->>'model' FROM iia.run r"
                    " JOIN iia.terrain t ON t.id = r.terrain_id WHERE t.name = %s",
                    (opts.terrain,),
                ).fetchall()
            )
            assert follow == {"BOT": "constant", "IIA": "constant", "REALISTIC": "human"}
            walks = conn.execute(
                "SELECT t.name, count(*) FROM iia.run r JOIN iia.terrain t ON t.id = r.terrain_id"
                " WHERE r.category = 'LEGS' GROUP BY t.name ORDER BY t.name"
            ).fetchall()
            assert [w[0] for w in walks] == ["walk-hamburg", "walk-luebeck", "walk-stockholm"]
            summary = result.summary.read_text()
            for label in (
                "| A* | 140 |",
                "| IIA* (dissertation) | 2 |",
                "| realistic profile | 140 |",
            ):
                assert label in summary  # 2 runs beside each of the 70 legs; the 2 demo runs
            assert "Can they be told apart from real walks?" in summary and "gps" in summary
            assert (tmp_path / "a" / "report.md").exists()
            assert (tmp_path / "a" / "realism_walks.png").stat().st_size > 20_000
            # what the summary compared is the stored runs, measured with gps
            gps = measurer(conn, "gps")
            for cat in ("IIA",):
                ids = [
                    int(r[0])
                    for r in conn.execute(
                        "SELECT r.id FROM iia.run r JOIN iia.terrain t ON t.id = r.terrain_id"
                        " JOIN iia.route_config c ON c.id = r.route_config_id"
                        " WHERE t.name = %s AND r.category = %s ORDER BY c.name, r.seed",
                        (opts.terrain, cat),
                    ).fetchall()
                ]
                by_id = {w.run_id: w.metrics for w in runs_as_walks(conn, ids, gps)}
                stored = [by_id[i] for i in ids]
                assert len(stored) == len(result.measured[cat])
                for a, b in zip(stored, result.measured[cat], strict=True):
                    assert a == pytest.approx(b, rel=1e-9, abs=1e-12)
            # the same options again (the terrain is reloaded): the same runs, value for value
            again = run_demo(conn, DemoOptions(**{**opts.__dict__, "out": tmp_path / "b"}))
            assert _metrics(conn, opts.terrain) == first
            assert (
                again.summary.read_text().split("## In plain words")[0]
                == summary.split("## In plain words")[0]
            )
