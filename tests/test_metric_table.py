"""The stored metrics table `iia.run_metric_store`: always equal to the on-the-fly computation.

After a load, an HTTP-style load into an existing run, a follow, a re-follow, a change of a
run's category / route configuration, and a route configuration's re-snap, the stored row
equals `iia_api.compute_run_metrics` at the defaults; a deleted run leaves no row; a rejected or
duplicate load leaves none either; `iia metrics --refresh` rebuilds a lost row.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import psycopg
import pytest
from psycopg.rows import dict_row
from typer.testing import CliRunner

from loaders.observation_files import Job, load_jobs, terrain
from loaders.observation_formats import csv_rows
from loaders.observations import RunMeta, load_into_run
from service.cli.main import app as cli
from service.follow import follow_run
from service.metric_catalogue import COLUMNS as CATALOGUE_COLUMNS
from service.metric_sql import IDENTITY
from tests.support.terrains import insert_terrain
from tests.test_follow import planned_run

#: compute_run_metrics' result: the run's identity, then the catalogue's columns in order.
COLUMNS = [*IDENTITY, *CATALOGUE_COLUMNS]


def stored(db: psycopg.Connection, rid: int) -> dict[str, Any] | None:
    with db.cursor(row_factory=dict_row) as cur:
        cur.execute("SELECT * FROM iia.run_metric_store WHERE run_id = %s", (rid,))
        row = cur.fetchone()
    db.rollback()
    return row


def fresh(db: psycopg.Connection, rid: int) -> dict[str, Any] | None:
    with db.cursor(row_factory=dict_row) as cur:
        cur.execute("SELECT * FROM iia_api.compute_run_metrics(ARRAY[%s]::bigint[])", (rid,))
        row = cur.fetchone()
    db.rollback()
    return row


def assert_current(db: psycopg.Connection, rid: int) -> dict[str, Any]:
    """The stored row of `rid` equals the on-the-fly computation, column by column."""
    s, f = stored(db, rid), fresh(db, rid)
    assert s is not None and f is not None
    assert list(f) == COLUMNS
    for c in COLUMNS:
        a, b = s[c], f[c]
        if isinstance(b, float) and math.isnan(b):
            assert isinstance(a, float) and math.isnan(a), c
        else:
            assert a == b, c
    return s


def zigzag_csv(path: Path, n: int, phase: float = 0.0) -> Path:
    lines = ["timestamp_ms,x,y,z,vx,vy"]
    for i in range(n):
        x, y = 10.0 * i, 5.0 * math.sin(i / 3 + phase)
        lines.append(f"{1000 + 250 * i},{x},{y},0,{40.0},{20.0 * math.cos(i / 3 + phase)}")
    path.write_text("\n".join(lines) + "\n")
    return path


def new_terrain(db: psycopg.Connection) -> str:
    _, name = insert_terrain(db, prefix="mt")
    db.commit()
    return name


def test_loaded_run_is_stored_and_rejected_duplicate_leave_no_row(
    db: psycopg.Connection, tmp_path: Path
) -> None:
    name = new_terrain(db)
    log = zigzag_csv(tmp_path / "a.csv", 200)
    res = load_jobs(db, terrain(db, name), [Job(log, RunMeta("H1", subject="s1"))])
    rid = res.runs[0].run_id
    assert rid is not None
    s = assert_current(db, rid)
    assert s["n_observations"] == 200 and s["category"] == "H1" and s["subject"] == "s1"
    assert s["path_length"] == pytest.approx(fresh(db, rid)["path_length"])  # type: ignore[index]
    before = db.execute("SELECT count(*) FROM iia.run_metric_store").fetchone()
    again = load_jobs(db, terrain(db, name), [Job(log, RunMeta("H1"))])
    assert again.runs[0].status == "duplicate"
    bad = tmp_path / "bad.csv"
    bad.write_text("timestamp_ms,x,y,z,vx,vy\n1,0,0,0,1,1\n2,1,x,0,1,1\n")
    assert load_jobs(db, terrain(db, name), [Job(bad, RunMeta("H1"))]).runs[0].status == "rejected"
    assert db.execute("SELECT count(*) FROM iia.run_metric_store").fetchone() == before
    assert db.execute("SELECT count(*) FROM iia.run_metric_dirty").fetchone() == (0,)


def test_load_into_an_existing_run(db: psycopg.Connection, tmp_path: Path) -> None:
    name = new_terrain(db)
    rid = int(
        db.execute(  # type: ignore[index]
            "INSERT INTO iia.run (terrain_id, category, source)"
            " SELECT id, 'H2', 'human' FROM iia.terrain WHERE name = %s RETURNING id",
            (name,),
        ).fetchone()[0]
    )
    db.commit()
    assert stored(db, rid) is None  # no observations, no metrics
    log = zigzag_csv(tmp_path / "b.csv", 50, phase=1.0)
    with log.open("rb") as f:
        load_into_run(db, rid, "body", csv_rows(f, str(log)))
    assert assert_current(db, rid)["n_observations"] == 50


def test_follow_refollow_metadata_changes_and_delete(db: psycopg.Connection) -> None:
    rid = planned_run(db)
    follow_run(db, rid, speed=100.0)
    first = assert_current(db, rid)
    follow_run(db, rid, speed=100.0, dt_ms=100, jitter_ms=20, seed=3)
    second = assert_current(db, rid)
    assert second["n_observations"] > first["n_observations"]
    assert second["computed_at"] >= first["computed_at"]
    db.execute("UPDATE iia.run SET category = 'H3', subject = 'x' WHERE id = %s", (rid,))
    db.commit()
    assert assert_current(db, rid)["category"] == "H3"
    # a route configuration whose destination differs from the run's: SL changes
    cfg = db.execute(
        "INSERT INTO iia.route_config (terrain_id, name, start_id, dest_id)"
        " SELECT r.terrain_id, 'c', r.start_id, r.navpoints[2] FROM iia.run r WHERE r.id = %s"
        " RETURNING id",
        (rid,),
    ).fetchone()[0]  # type: ignore[index]
    db.execute("UPDATE iia.run SET route_config_id = %s WHERE id = %s", (cfg, rid))
    db.commit()
    with_cfg = assert_current(db, rid)
    assert with_cfg["sl_from"] == "route_config"
    assert with_cfg["straight_line_distance"] == pytest.approx(100.0)
    db.execute(
        "UPDATE iia.route_config c SET dest_id = r.dest_id FROM iia.run r"
        " WHERE r.id = %s AND c.id = %s",
        (rid, cfg),
    )
    db.commit()
    assert assert_current(db, rid)["straight_line_distance"] == pytest.approx(500.0)
    db.execute("DELETE FROM iia.run WHERE id = %s", (rid,))
    db.commit()
    assert stored(db, rid) is None
    assert db.execute("SELECT count(*) FROM iia.run_metric_dirty").fetchone() == (0,)


def test_refresh_command_rebuilds_lost_rows(db: psycopg.Connection) -> None:
    rid = planned_run(db)
    follow_run(db, rid)
    want = assert_current(db, rid)
    name = db.execute(
        "SELECT t.name FROM iia.terrain t JOIN iia.run r ON r.terrain_id = t.id WHERE r.id = %s",
        (rid,),
    ).fetchone()[0]  # type: ignore[index]
    db.execute("DELETE FROM iia.run_metric_store WHERE run_id = %s", (rid,))
    db.commit()
    assert stored(db, rid) is None
    out = CliRunner().invoke(cli, ["metrics", "--refresh", "--terrain", name])
    assert out.exit_code == 0, out.output
    assert '"refreshed_runs": 1' in out.output
    assert assert_current(db, rid)["cd"] == want["cd"]


def test_parallel_refresh_recomputes_every_run_in_chunks(
    db: psycopg.Connection, database_url: str, tmp_path: Path
) -> None:
    from service.metrics import refresh_metrics_parallel

    name = new_terrain(db)
    files = [zigzag_csv(tmp_path / f"z{k}.csv", 12 + k, phase=k / 5) for k in range(7)]
    result = load_jobs(db, terrain(db, name), [Job(f, RunMeta("H1")) for f in files])
    rids = [r.run_id for r in result.runs if r.run_id is not None]
    assert result.count("loaded") == 7 == len(rids)
    want = {rid: stored(db, rid) for rid in rids}
    db.execute("DELETE FROM iia.run_metric_store WHERE run_id = ANY(%s)", (rids,))
    db.commit()
    assert refresh_metrics_parallel(database_url, name, jobs=3, chunk=2) == 7
    for rid in rids:
        got = assert_current(db, rid)
        # the loader stored numpy's value (loaders/observation_metrics.py), the refresh the
        # SQL's: equal to rounding (the order of a float sum), as tests/test_metrics_numpy.py
        assert got["path_length"] == pytest.approx(want[rid]["path_length"], rel=1e-12)  # type: ignore[index]


def test_upgrade_recomputes_stored_rows_when_the_definitions_change(
    db: psycopg.Connection, database_url: str
) -> None:
    """sql/80's backfill: re-applied with the same definitions it only fills missing rows;
    when their digest (iia_meta.metric_digest) differs, as after an upgrade that changed a
    definition, it recomputes every stored row."""
    from service.migrate import migrate

    rid = planned_run(db)
    follow_run(db, rid)
    want = assert_current(db, rid)
    db.execute("UPDATE iia.run_metric_store SET cd = -1 WHERE run_id = %s", (rid,))
    db.execute("DELETE FROM iia_meta.sql_file")  # makes migrate re-apply sql/
    db.commit()
    migrate(database_url)
    assert stored(db, rid)["cd"] == -1  # type: ignore[index]  # same digest: kept
    db.execute("UPDATE iia_meta.metric_digest SET digest = 'an older definition'")
    db.execute("DELETE FROM iia_meta.sql_file")
    db.commit()
    migrate(database_url)
    assert assert_current(db, rid)["cd"] == want["cd"]
