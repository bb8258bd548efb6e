"""Observation logs (Table 5.1) → `iia.observation`: rows, run outcomes, and the run writer.

Sources are iterators of `Row`s (`loaders.observation_formats` parses CSV and NDJSON,
`loaders.gpx` GPX). `RunWriter` validates one run's rows (time order), hashes its
normalized samples (the content hash that makes loads idempotent) and COPYs them, in chunks
for long runs (constant memory). `loaders.observation_batches.load_rows` loads a whole log;
`load_into_run` fills one existing run (the HTTP upload).
"""

from __future__ import annotations

import hashlib
import struct
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import psycopg

from service.errors import LoadError
from service.terrains import route_config_id

#: Samples handed to COPY per statement; a shorter run is COPYed with other runs.
CHUNK_ROWS = 20_000

#: (t_ms, x, y, z, vx, vy, vz | None, yaw | None)
Record = tuple[int, float, float, float, float, float, float | None, float | None]


@dataclass(frozen=True)
class RunMeta:
    """What a run is: category, subject, route configuration name, source."""

    category: str
    subject: str | None = None
    config: str | None = None
    source: str = "human"


class Row(NamedTuple):
    """One parsed line: its number, run key, metadata overrides, and a record or the error."""

    line: int
    key: str | None
    meta: tuple[str | None, str | None, str | None] | None  # category, subject, config
    rec: Record | LoadError


@dataclass
class RunOutcome:
    """The result for one run of a log."""

    file: str
    key: str | None
    status: str  # loaded | duplicate | rejected | unknown (cut off during its COMMIT)
    run_id: int | None = None
    observations: int = 0
    error: str | None = None
    first_line: int | None = None
    category: str | None = None  # asked for (a duplicate's stored run may have another)
    warnings: list[str] | None = None  # loaders.observation_checks

    def warn(self, message: str) -> None:
        self.warnings = [*(self.warnings or []), message]

    def as_dict(self) -> dict[str, Any]:
        return {k: v for k, v in self.__dict__.items() if v is not None}


@dataclass
class LoadResult:
    """All runs of one load."""

    runs: list[RunOutcome] = field(default_factory=list)

    def count(self, status: str) -> int:
        return sum(1 for r in self.runs if r.status == status)

    @property
    def observations(self) -> int:
        return sum(r.observations for r in self.runs if r.status == "loaded")

    def as_dict(self) -> dict[str, Any]:
        return {
            "loaded": self.count("loaded"),
            "duplicates": self.count("duplicate"),
            "rejected": self.count("rejected"),
            "unknown": self.count("unknown"),
            "observations": self.observations,
            "runs": [r.as_dict() for r in self.runs],
        }


def not_contiguous(file: str, key: str | None, line: int) -> LoadError:
    """The error of a run key that comes back after other runs' rows."""
    return LoadError(
        file,
        f"the rows of run {key!r} are not contiguous; group a log's rows by run",
        line=line,
        field="run",
    )


def ewkb_prefix(srid: int) -> str:
    """Hex EWKB header of a little-endian PointZ (with the SRID when it is not 0)."""
    if srid:
        return struct.pack("<BII", 1, 0xA0000001, srid).hex()
    return struct.pack("<BI", 1, 0x80000001).hex()


_XYZ = struct.Struct("<ddd").pack


def _fmt(v: float | None) -> str:
    return "\\N" if v is None else repr(v)


def copy_text(rec: Record, prefix: str) -> str:
    """A record as the COPY text of iia.observation after run_id and seq (EWKB `prefix`)."""
    t, x, y, z, vx, vy, vz, yaw = rec
    return f"{t}\t{prefix}{_XYZ(x, y, z).hex()}\t{vx!r}\t{vy!r}\t{_fmt(vz)}\t{_fmt(yaw)}\n"


class RunWriter:
    """Writes the samples of one run: validation of time order, hashing, chunked COPY."""

    def __init__(self, conn: psycopg.Connection, terrain_id: int, srid: int, file: str) -> None:
        self.conn = conn
        self.terrain_id = terrain_id
        self.prefix = ewkb_prefix(srid)
        self.file = file
        self._configs: dict[str, int] = {}
        self._ids: list[int] = []
        self._batch = 1
        self.last_sha = ""
        #: The samples of the last run `write_deferred` returned a text for (a short run),
        #: for the loader's in-memory metrics; None after a streamed run.
        self.last_records: list[Record] | None = None

    def next_run_id(self) -> int:
        """A fresh run id from the run sequence, drawn in batches that double up to 256, so
        a file of one run uses one id and a file of many saves the round trips."""
        if not self._ids:
            self._ids = [
                int(r[0])
                for r in self.conn.execute(
                    "SELECT nextval(pg_get_serial_sequence('iia.run', 'id'))"
                    " FROM generate_series(1, %s)",
                    (self._batch,),
                ).fetchall()
            ]
            self._ids.reverse()
            self._batch = min(2 * self._batch, 256)
        return self._ids.pop()

    def config_id(self, name: str | None, line: int) -> int | None:
        """The id of route configuration `name` of the terrain (LoadError if unknown)."""
        if not name:
            return None
        if name not in self._configs:
            found = route_config_id(self.conn, self.terrain_id, name)
            if found is None:
                raise LoadError(
                    self.file,
                    f"no route configuration named {name!r} on this terrain",
                    line=line,
                    field="config",
                )
            self._configs[name] = found
        return self._configs[name]

    def write(
        self, rows: Iterable[Row], first: Row, run_id: int, on_rows: Callable[[int], None]
    ) -> tuple[int, str]:
        """COPY `first` and the rows after it (one run) for `run_id`; returns (count, sha256).

        Raises LoadError on the first bad row; the caller rolls the transaction back.
        """
        n, sha, body = self.write_deferred(rows, first, run_id, on_rows)
        if body is not None:
            self.copy_bodies([body])
        return n, sha

    def write_deferred(
        self, rows: Iterable[Row], first: Row, run_id: int, on_rows: Callable[[int], None]
    ) -> tuple[int, str, str | None]:
        """Like `write`, but a run of fewer than CHUNK_ROWS samples is not written: its
        validated COPY text is returned (count, sha256, text) for the caller to COPY with
        other runs. A longer run is streamed by COPY in chunks, and the text is None."""
        digest = hashlib.sha256()
        rid = f"{run_id}\t"
        prefix = self.prefix
        rests: list[str] = []
        last_t: int | None = None
        last_line = 0
        seq = 0
        records: list[Record] | None = []
        for row in _chain(first, rows):
            rec = row.rec
            if isinstance(rec, LoadError):
                raise rec
            t, x, y, z, vx, vy, vz, yaw = rec
            if last_t is not None and t <= last_t:
                what = "duplicate time stamp" if t == last_t else "time goes backwards:"
                raise LoadError(
                    self.file,
                    f"{what} {t} after {last_t} on line {last_line}",
                    line=row.line,
                    field="timestamp_ms",
                )
            last_t, last_line = t, row.line
            rests.append(f"{seq}\t{copy_text(rec, prefix)}")
            if records is not None:
                records.append(rec)
            seq += 1
            if len(rests) >= CHUNK_ROWS:
                records = None  # streamed: its metrics are the SQL's, at COMMIT
                self.copy_bodies([self._body(rests, rid, digest)])
                on_rows(len(rests))
                rests = []
        body = None
        if rests:
            body = self._body(rests, rid, digest)
            on_rows(len(rests))
            if seq > len(rests):  # the run was streamed: write its last chunk too
                self.copy_bodies([body])
                body = None
        self.last_sha = digest.hexdigest()
        self.last_records = records if body is not None else None
        return seq, self.last_sha, body

    @staticmethod
    def _body(rests: list[str], rid: str, digest: Any) -> str:
        digest.update("".join(rests).encode())
        return "".join([rid + r for r in rests])

    def copy_bodies(self, bodies: Iterable[str]) -> None:
        """COPY the texts of `write_deferred` (one or many runs) in one statement."""
        with (
            self.conn.cursor() as cur,
            cur.copy(
                "COPY iia.observation (run_id, seq, t_ms, geom, vx, vy, vz, yaw) FROM STDIN"
            ) as copy,
        ):
            for body in bodies:
                copy.write(body)


def _chain(first: Row, rest: Iterable[Row]) -> Iterable[Row]:
    yield first
    yield from rest


class RunRows:
    """Iterates the rows of one run key from a shared iterator; remembers the next run's row."""

    def __init__(self, it: Any, key: str | None) -> None:
        self.it = it
        self.key = key
        self.next_row: Row | None = None

    def __iter__(self) -> RunRows:
        return self

    def __next__(self) -> Row:
        row: Row = next(self.it)
        if row.key != self.key:
            self.next_row = row
            raise StopIteration
        return row

    def drain(self) -> None:
        """Skip the rest of this run (after an error)."""
        for _ in self:
            pass


def stored_run_with_hash(conn: psycopg.Connection, terrain_id: int, sha: str) -> int | None:
    """The run of the terrain whose observations have content hash `sha`, if any."""
    row = conn.execute(
        "SELECT id FROM iia.run WHERE terrain_id = %s AND content_sha256 = %s", (terrain_id, sha)
    ).fetchone()
    return int(row[0]) if row else None


def load_into_run(
    conn: psycopg.Connection, run_id: int, file: str, rows: Iterable[Row]
) -> RunOutcome:
    """Load one run's samples into the existing, empty run `run_id`, all or nothing.

    NotFound for an unknown run, Conflict when it has observations already or when the
    terrain stores the same samples as another run; LoadError for a bad row.
    """
    from loaders.observation_checks import coverage_warnings, other_category
    from service.db import atomic
    from service.errors import Conflict
    from service.runs import no_run

    with atomic(conn):  # all or nothing
        run = conn.execute(
            "SELECT r.terrain_id, t.srid, r.category FROM iia.run r"
            " JOIN iia.terrain t ON t.id = r.terrain_id WHERE r.id = %s FOR UPDATE OF r",
            (run_id,),
        ).fetchone()
        if run is None:
            raise no_run(run_id)
        terrain_id, srid = int(run[0]), int(run[1])
        if conn.execute(
            "SELECT 1 FROM iia.observation WHERE run_id = %s LIMIT 1", (run_id,)
        ).fetchone():
            raise Conflict(f"run {run_id} has observations already", run_id=run_id)
        writer = RunWriter(conn, terrain_id, srid, file)
        it = iter(rows)
        first = next(it, None)
        if first is None:
            raise LoadError(file, "no observations")
        group = RunRows(it, first.key)
        n, sha = writer.write(group, first, run_id, lambda n: None)
        if group.next_row is not None:
            raise LoadError(
                file,
                "a body holds the samples of one run only",
                line=group.next_row.line,
                field="run",
            )
        other = stored_run_with_hash(conn, terrain_id, sha)
        if other is not None:
            note = other_category(conn, other, run[2])
            message = f"run {other} stores these observations already"
            raise Conflict(f"{message}; {note}" if note else message, run_id=other)
        conn.execute("UPDATE iia.run SET content_sha256 = %s WHERE id = %s", (sha, run_id))
        warnings = coverage_warnings(conn, [run_id]).get(run_id)
    return RunOutcome(file=file, key=None, status="loaded", run_id=run_id, observations=n,
                      category=run[2], warnings=warnings)  # fmt: skip
