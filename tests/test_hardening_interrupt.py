"""D12 (issue 19): a bulk load whose connections are killed half-way reports exactly the runs
that were committed (it said "0 run(s) loaded … 1 rejected" while 88 of 100 were stored).
The backends of the load are terminated once some batches are committed; whenever that
happens, the report and the database must agree."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import psycopg
import pytest

from loaders import observation_parallel
from loaders.observation_files import Job, load_jobs
from loaders.observations import LoadResult, RunMeta
from service.terrains import Terrain
from tests.support.terrains import insert_terrain

RUNS, ROWS = 100, 1500
APP = "iia-hl-interrupt"


def _log(path: Path) -> Path:
    with path.open("w") as f:
        f.write("run,timestamp_ms,x,y,z,vx,vy\n")
        for r in range(RUNS):
            f.writelines(f"r{r},{i * 250},{i * 0.5 + r},{r},0,2,0\n" for i in range(ROWS))
    return path


def _terrain(url: str) -> Terrain:
    with psycopg.connect(url) as conn:
        tid, name = insert_terrain(conn, prefix="hl-int", unit_m=1.0)
    return Terrain(tid, name, 0, 1.0, 1.4)


def _killer(url: str, tid: int, after: int, done: threading.Event) -> threading.Thread:
    """Terminate the load's backends once `after` of its runs are committed."""

    def run() -> None:
        with psycopg.connect(url, autocommit=True) as conn:
            while not done.is_set():
                row = conn.execute("SELECT count(*) FROM iia.run WHERE terrain_id = %s", (tid,))
                if int(row.fetchone()[0]) >= after:  # type: ignore[index]
                    conn.execute(
                        "SELECT pg_terminate_backend(pid) FROM pg_stat_activity"
                        " WHERE application_name = %s",
                        (APP,),
                    )
                    return
                time.sleep(0.02)

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    return thread


def _stored(url: str, tid: int) -> set[int]:
    with psycopg.connect(url) as conn:
        return {int(r[0]) for r in conn.execute("SELECT id FROM iia.run WHERE terrain_id = %s",
                                                (tid,))}  # fmt: skip


def _check(result: LoadResult, stored: set[int]) -> None:
    loaded = {r.run_id for r in result.runs if r.status == "loaded"}
    assert stored, "the test interrupted the load before anything was committed"
    assert loaded == stored, (len(loaded), len(stored))
    assert result.count("unknown") == 0
    interrupted = [r for r in result.runs if r.key is None and r.status == "rejected"]
    assert interrupted and f"{len(stored)} run(s) of the file are stored" in str(
        interrupted[-1].error
    ), [r.error for r in interrupted]


@pytest.mark.parametrize("workers", [1, 2])
def test_an_interrupted_load_reports_what_was_committed(
    database_url: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, workers: int
) -> None:
    monkeypatch.setattr(observation_parallel, "PARALLEL_BYTES", 1)
    t = _terrain(database_url)
    path = _log(tmp_path / "many.csv")
    done = threading.Event()
    killer = _killer(database_url, t.id, 33, done)
    try:
        with psycopg.connect(database_url, application_name=APP) as conn:
            result = load_jobs(conn, t, [Job(path, RunMeta("H1"))], workers=workers)
    finally:
        done.set()
        killer.join(timeout=10)
    stored = _stored(database_url, t.id)
    assert len(stored) < RUNS, "the load finished before it was interrupted"
    _check(result, stored)
