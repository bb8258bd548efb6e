"""A run's stored observations written back out, as CSV or NDJSON, streamed.

The layout is the loaders' (docs/observations.md): `timestamp_ms, x, y, z, vx, vy, vz, yaw`, in time
order, numbers in Python's shortest round-trip form, so loading an export into the same
terrain finds the run already stored (the content hash is over the parsed values), and into
another one gives the same metrics. That is how a followed IIA* or A* route reaches a game
engine or a simulation as a trajectory of a synthetic character.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from typing import Literal

import psycopg

from service.errors import NotFound

Format = Literal["csv", "ndjson"]
MEDIA_TYPES: dict[str, str] = {"csv": "text/csv", "ndjson": "application/x-ndjson"}
COLUMNS = ("timestamp_ms", "x", "y", "z", "vx", "vy", "vz", "yaw")
#: Rows fetched from the server-side cursor at a time, and lines per written chunk.
BATCH = 5000

_ROWS = """
SELECT t_ms, ST_X(geom), ST_Y(geom), ST_Z(geom), vx, vy, vz, yaw
FROM iia.observation WHERE run_id = %s ORDER BY seq
"""


def check_run(conn: psycopg.Connection, run_id: int) -> int:
    """The run's number of observations; NotFound for an unknown run."""
    row = conn.execute(
        "SELECT (SELECT count(*) FROM iia.observation o WHERE o.run_id = r.id)"
        " FROM iia.run r WHERE r.id = %s",
        (run_id,),
    ).fetchone()
    if row is None:
        raise NotFound(f"no run with id {run_id}", field="run_id")
    return int(row[0])


def no_observations_hint(conn: psycopg.Connection, run_id: int) -> str:
    """Why a run has nothing to export, and how to give it observations."""
    row = conn.execute("SELECT source FROM iia.run WHERE id = %s", (run_id,)).fetchone()
    if row is not None and row[0] in ("iia", "astar"):
        return (
            f"run {run_id} has no observations: it is a planned route that was never followed;"
            f" `iia follow --run {run_id}` (POST /runs/{run_id}/follow) samples it"
        )
    return (
        f"run {run_id} has no observations yet: load its log with `iia load observations`"
        f" (POST /runs/{run_id}/observations)"
    )


def _num(v: float | int | None) -> str:
    return "" if v is None else repr(v)


def observation_chunks(conn: psycopg.Connection, run_id: int, fmt: Format) -> Iterator[str]:
    """The run's observations as text chunks of the format, header (CSV) first.

    Reads through a server-side cursor in one read-only transaction, so memory stays flat
    whatever the run's length; the transaction is rolled back at the end.
    """
    if fmt == "csv":
        yield ",".join(COLUMNS) + "\n"
    try:
        with conn.cursor(name=f"export_{run_id}") as cur:
            cur.itersize = BATCH
            cur.execute(_ROWS, (run_id,))
            while rows := cur.fetchmany(BATCH):
                if fmt == "csv":
                    yield "".join(",".join(map(_num, r)) + "\n" for r in rows)
                else:
                    yield "".join(
                        json.dumps(dict(zip(COLUMNS, r, strict=True)), separators=(",", ":")) + "\n"
                        for r in rows
                    )
    finally:
        conn.rollback()
