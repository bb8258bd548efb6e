"""A run's stored observations written back out, as CSV or NDJSON, streamed.

The layout is the loaders' (docs/observations.md): `timestamp_ms, x, y, z, vx, vy, vz, yaw`, in time
order, numbers in Python's shortest round-trip form, so loading an export into the same
terrain finds the run already stored (the content hash is over the parsed values), and into
another one gives the same metrics. That is how a followed IIA* or A* route reaches a game
engine or a simulation as a trajectory of a synthetic character.

Two readers: `observation_chunks` (the CLI) streams from a server-side cursor on one
connection; `observation_pages` (the HTTP export) reads page by page by `seq`, taking a
pooled connection for each page only, so a client that reads slowly, or not at all, holds
no database connection and no transaction while it dawdles. Each page carries the run
row's version (`xmin`): if the run's observations are replaced during an export (a new
follow), the export stops with `RunChanged` instead of mixing two walks.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager
from typing import Literal

import psycopg

from service.db import end_read
from service.errors import Conflict
from service.runs import no_run

Format = Literal["csv", "ndjson"]
MEDIA_TYPES: dict[str, str] = {"csv": "text/csv", "ndjson": "application/x-ndjson"}
COLUMNS = ("timestamp_ms", "x", "y", "z", "vx", "vy", "vz", "yaw")
#: Rows fetched from the server-side cursor at a time, and lines per written chunk.
BATCH = 5000
#: Rows per page of the HTTP export (a chunk of about 100 KB): the memory a slow client
#: can hold up in the service, besides the socket's buffers.
PAGE = 2000

_ROWS = """
SELECT t_ms, ST_X(geom), ST_Y(geom), ST_Z(geom), vx, vy, vz, yaw
FROM iia.observation WHERE run_id = %s ORDER BY seq
"""


# One statement, so the page and the run's version come from one snapshot. A page is a range
# of `seq` (written 0, 1, 2, … by the loaders; gaps only make a page short), so it costs
# `page` rows whatever the table's statistics say; `seq > after ORDER BY seq LIMIT n`
# sorted every remaining row of the run while the statistics did not know them yet.
_PAGE = """
SELECT (SELECT r.xmin::text FROM iia.run r WHERE r.id = %(run)s), t_ms, ST_X(geom), ST_Y(geom),
       ST_Z(geom), vx, vy, vz, yaw
FROM iia.observation
WHERE run_id = %(run)s AND seq > %(lo)s AND seq <= %(hi)s
ORDER BY seq
"""
_VERSION = "SELECT xmin::text FROM iia.run WHERE id = %s"


class RunChanged(Conflict):
    """The run's observations were replaced (or the run deleted) while it was exported."""


def check_run(conn: psycopg.Connection, run_id: int) -> int:
    """The run's number of observations; NotFound for an unknown run."""
    return export_state(conn, run_id)[0]


def export_state(conn: psycopg.Connection, run_id: int) -> tuple[int, str, int]:
    """The run's number of observations, its row version and its last `seq` (-1: none);
    NotFound for an unknown run."""
    row = conn.execute(
        "SELECT o.n, r.xmin::text, o.last FROM iia.run r, LATERAL (SELECT count(*) AS n,"
        " coalesce(max(seq), -1) AS last FROM iia.observation WHERE run_id = r.id) o"
        " WHERE r.id = %s",
        (run_id,),
    ).fetchone()
    if row is None:
        raise no_run(run_id)
    return int(row[0]), str(row[1]), int(row[2])


def _csv_number(v: float | int | None) -> str:
    return "" if v is None else repr(v)


def _text(rows: list[tuple[object, ...]], fmt: Format) -> str:
    if fmt == "csv":
        return "".join(",".join(map(_csv_number, r)) + "\n" for r in rows)  # type: ignore[arg-type]
    return "".join(
        json.dumps(dict(zip(COLUMNS, r, strict=True)), separators=(",", ":")) + "\n" for r in rows
    )


def observation_pages(
    connection: Callable[[], AbstractContextManager[psycopg.Connection]],
    run_id: int,
    fmt: Format,
    version: str,
    last_seq: int,
    *,
    page: int = PAGE,
) -> Iterator[str]:
    """The run's observations up to `last_seq` as text chunks, one page per `connection()`
    (taken and given back for each page); RunChanged when the run's version is no longer
    `version`."""
    if fmt == "csv":
        yield ",".join(COLUMNS) + "\n"
    lo = -1
    while lo < last_seq:
        hi = lo + page
        with connection() as conn:
            rows = conn.execute(_PAGE, {"run": run_id, "lo": lo, "hi": hi}).fetchall()
            now = rows[0][0] if rows else _version(conn, run_id)
            end_read(conn)
        if now != version:
            raise RunChanged(f"run {run_id} changed while it was exported", run_id=run_id)
        if rows:
            yield _text([r[1:] for r in rows], fmt)
        lo = hi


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
                yield _text(rows, fmt)
    finally:
        end_read(conn)


def _version(conn: psycopg.Connection, run_id: int) -> str | None:
    row = conn.execute(_VERSION, (run_id,)).fetchone()
    return None if row is None else str(row[0])
