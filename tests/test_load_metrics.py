"""The loader stores the metrics of the runs it loads from their samples in memory
(loaders/observation_metrics.py); they equal `iia_api.compute_run_metrics`, the SQL definition,
on the same stored runs (to 1e-9, as tests/test_metrics_numpy.py compares), for runs with
and without yaw, stops, repeated positions, a route configuration (SL from its navpoints)
and both kinds of terrain unit."""

from __future__ import annotations

import math
import random
from pathlib import Path

import psycopg
import pytest
from psycopg.rows import dict_row

from loaders.observation_files import Job, load_jobs, terrain
from loaders.observations import RunMeta
from service.measure.metrics import METRIC_KEYS, batch_metrics, row_of
from service.measure.store import run_contexts
from service.measure.trace import load_traces
from tests.support.terrains import insert_terrain
from tests.test_metrics_numpy import assert_same


def _terrain(conn: psycopg.Connection, unit_m: float) -> str:
    tid, name = insert_terrain(conn, prefix="lm", unit_m=unit_m, walk_speed=440.0)
    conn.execute(
        "INSERT INTO iia.navpoint (terrain_id, ext_id, geom) VALUES"
        " (%s, 'a', ST_MakePoint(3, -1, 0)), (%s, 'b', ST_MakePoint(900, 400, 2))",
        (tid, tid),
    )
    conn.execute(
        "INSERT INTO iia.route_config (terrain_id, name, start_id, dest_id)"
        " SELECT %s, 'ab', a.id, b.id FROM iia.navpoint a, iia.navpoint b"
        " WHERE a.terrain_id = %s AND b.terrain_id = %s AND a.ext_id = 'a' AND b.ext_id = 'b'",
        (tid, tid, tid),
    )
    conn.commit()
    return name


def _log(path: Path, runs: int, seed: int) -> None:
    rng = random.Random(seed)
    lines = ["run,category,config,timestamp_ms,x,y,z,vx,vy,vz,yaw"]
    for k in range(runs):
        t, x, y, h = 0, rng.uniform(-50, 50), rng.uniform(-50, 50), rng.uniform(-3, 3)
        config = "ab" if k % 3 == 0 else ""
        yaw_on = k % 2 == 0
        for _ in range(rng.randint(1, 120)):
            t += rng.choice([1, 100, 250, 1000])
            h += rng.choice([0.0, 0.0, 0.01, -0.3, 0.9]) * math.sqrt(2)
            step = rng.choice([0.0, 0.0, 0.5, 3.0, 40.0])
            x, y = x + step * math.cos(h), y + step * math.sin(h)
            speed = rng.choice([0.0, 0.005, 1.0, 60.0])
            yaw = f"{rng.uniform(-70000, 70000):.3f}" if yaw_on and rng.random() < 0.8 else ""
            lines.append(
                f"r{k},H1,{config},{t},{x!r},{y!r},{step / 10!r},"
                f"{speed * math.cos(h)!r},{speed * math.sin(h)!r},0,{yaw}"
            )
    path.write_text("\n".join(lines) + "\n")


@pytest.mark.parametrize("unit_m", [0.01905, 1.0])
def test_loaded_metrics_equal_the_sql(database_url: str, tmp_path: Path, unit_m: float) -> None:
    with psycopg.connect(database_url) as conn:
        name = _terrain(conn, unit_m)
        path = tmp_path / "walks.csv"
        _log(path, 70, seed=int(unit_m * 1000))  # more than one batch of 32 runs
        result = load_jobs(conn, terrain(conn, name), [Job(path, RunMeta("H1"))])
        ids = [r.run_id for r in result.runs if r.status == "loaded" and r.run_id is not None]
        assert len(ids) == 70
        with conn.cursor(row_factory=dict_row) as cur:
            stored = cur.execute(
                "SELECT * FROM iia.run_metric_store WHERE run_id = ANY(%s) ORDER BY run_id", (ids,)
            ).fetchall()
            want = cur.execute(
                "SELECT * FROM iia_api.compute_run_metrics(%s) ORDER BY run_id", (ids,)
            ).fetchall()
        assert [r["run_id"] for r in stored] == sorted(ids) == [r["run_id"] for r in want]
        for got, exp in zip(stored, want, strict=True):
            assert_same(got, exp)
            for key in ("terrain_id", "category", "subject", "route_config_id", "source"):
                assert got[key] == exp[key]
            assert got["sl_from"] == exp["sl_from"]
        assert {r["sl_from"] for r in stored} == {"route_config", "observations"}
        dirty = conn.execute("SELECT count(*) FROM iia.run_metric_dirty").fetchone()
        assert dirty == (0,)
        # stored by the loader, not by the SQL at COMMIT: bit for bit numpy's values, which
        # differ from the SQL's in the last bits somewhere (other summation order)
        traces = load_traces(conn, ids)
        ctx = run_contexts(conn, ids)
        cols = batch_metrics(
            [traces[r] for r in sorted(ids)],
            sl_from=[ctx[r].sl_points for r in sorted(ids)],
            v_min=0.01905 / unit_m,
        )
        mine = [row_of(cols, i) for i in range(len(ids))]
        assert [{k: r[k] for k in METRIC_KEYS} for r in stored] == mine
        assert any(r[k] != w[k] for r, w in zip(stored, want, strict=True) for k in METRIC_KEYS)
