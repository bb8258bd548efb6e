"""Realism metrics of runs (docs/metrics.md): thin look-ups of the SQL in `sql/30_metrics.sql`.

The formulas live in SQL only (`iia_api.compute_run_metrics`). At the defaults of docs/metrics.md the
metrics are read from the stored table (`iia_api.run_metrics`, kept current by triggers in the
writing transaction); other parameters are computed on the fly. This module binds the
parameters and shapes the rows for the CLI and the HTTP API.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

import psycopg
from psycopg.rows import dict_row

from service.db import atomic
from service.errors import InvalidInput
from service.metric_catalogue import CCD_JITTER_DEG, HRL_JITTER_DEG, V_MIN
from service.runs import require_run
from service.terrains import terrain_id


@dataclass(frozen=True)
class MetricParams:
    """The thresholds of the metrics: v_min in m/s, the jitters in degrees."""

    v_min: float = V_MIN
    ccd_jitter_deg: float = CCD_JITTER_DEG
    hrl_jitter_deg: float = HRL_JITTER_DEG

    def check(self) -> MetricParams:
        if not (
            self.v_min >= 0 and 0 <= self.ccd_jitter_deg <= 180 and 0 <= self.hrl_jitter_deg <= 180
        ):
            raise InvalidInput("v_min must be >= 0 and the jitters within 0..180 degrees")
        return self

    def as_tuple(self) -> tuple[float, float, float]:
        return (self.v_min, self.ccd_jitter_deg, self.hrl_jitter_deg)

    @property
    def stored(self) -> bool:
        """Whether these are the defaults, whose values the table `iia.run_metric_store` holds."""
        return self.as_tuple() == (V_MIN, CCD_JITTER_DEG, HRL_JITTER_DEG)


def _plain_ints(row: dict[str, Any]) -> dict[str, Any]:
    """The metric row with its int-valued columns as plain `int`."""
    return {k: (int(v) if isinstance(v, int) else v) for k, v in row.items()}


def metrics_of_run(
    conn: psycopg.Connection, run_id: int, params: MetricParams | None = None
) -> dict[str, Any]:
    """The metrics of one run; NotFound for an unknown run or one without observations."""
    p = (params or MetricParams()).check()
    with conn.cursor(row_factory=dict_row) as cur:
        if p.stored:
            cur.execute("SELECT * FROM iia_api.run_metrics WHERE run_id = %s", (run_id,))
        else:
            cur.execute(
                "SELECT * FROM iia_api.compute_run_metrics(ARRAY[%s]::bigint[], %s, %s, %s)",
                (run_id, *p.as_tuple()),
            )
        row = cur.fetchone()
    if row is None:
        require_run(conn, run_id, observed=True)
        raise InvalidInput(f"run {run_id} has no metrics", field="run_id")  # too few samples
    out = _plain_ints(row)
    out["params"] = p.__dict__
    return out


def metrics_of_terrain(
    conn: psycopg.Connection, terrain: str, params: MetricParams | None = None
) -> list[dict[str, Any]]:
    """The metrics of every run of a terrain that has observations, by run id."""
    p = (params or MetricParams()).check()
    tid = terrain_id(conn, terrain)
    with conn.cursor(row_factory=dict_row) as cur:
        if p.stored:
            cur.execute(
                "SELECT * FROM iia_api.run_metrics WHERE terrain_id = %s ORDER BY run_id", (tid,)
            )
        else:
            cur.execute(
                "SELECT * FROM iia_api.compute_run_metrics("
                " ARRAY(SELECT id FROM iia.run WHERE terrain_id = %s), %s, %s, %s)"
                " ORDER BY run_id",
                (tid, *p.as_tuple()),
            )
        return [_plain_ints(r) for r in cur.fetchall()]


def refresh_metrics(conn: psycopg.Connection, terrain: str | None = None) -> int:
    """Recompute the stored metrics of every run (of `terrain`), e.g. of runs loaded before
    the table existed; one transaction. Returns the number of runs with metrics."""
    with atomic(conn):
        if terrain is None:
            row = conn.execute(
                "SELECT iia_api.refresh_run_metrics(ARRAY(SELECT id FROM iia.run))"
            ).fetchone()
        else:
            row = conn.execute(
                "SELECT iia_api.refresh_run_metrics(ARRAY(SELECT id FROM iia.run"
                " WHERE terrain_id = %s))",
                (terrain_id(conn, terrain),),
            ).fetchone()
    return int(row[0]) if row else 0


#: Runs per statement of a parallel refresh: big enough for the bulk plan, small enough to
#: spread over the workers evenly.
REFRESH_CHUNK_RUNS = 500


def refresh_metrics_parallel(
    url: str, terrain: str | None = None, *, jobs: int = 2, chunk: int = REFRESH_CHUNK_RUNS
) -> int:
    """Recompute the stored metrics of every run (of `terrain`) on `jobs` connections at once.

    It opens its own connections, so it is their boundary: the runs are split into chunks
    of `chunk` run ids, each recomputed and committed on its own (a failure leaves the chunks done so far recomputed and the others as they were), so
    the work spreads over the server's cores. Returns the number of runs with metrics.
    """
    with psycopg.connect(url) as conn:
        if terrain is None:
            rows = conn.execute("SELECT id FROM iia.run ORDER BY id").fetchall()
        else:
            tid = terrain_id(conn, terrain)
            rows = conn.execute(
                "SELECT id FROM iia.run WHERE terrain_id = %s ORDER BY id", (tid,)
            ).fetchall()
    ids = [int(r[0]) for r in rows]
    chunks = [ids[i : i + chunk] for i in range(0, len(ids), chunk)]

    def work(part: list[list[int]]) -> int:
        done = 0
        with psycopg.connect(url) as c:
            c.execute("SET statement_timeout = 0")
            for ch in part:
                row = c.execute("SELECT iia_api.refresh_run_metrics(%s)", (ch,)).fetchone()
                c.commit()
                done += int(row[0]) if row else 0
        return done

    n = max(1, min(jobs, len(chunks)))
    with ThreadPoolExecutor(max_workers=n) as pool:
        return sum(pool.map(work, [chunks[k::n] for k in range(n)]))
