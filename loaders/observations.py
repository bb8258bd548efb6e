"""Observation logs (SPEC §6) → `iia.observation`, streamed through COPY, each run atomic.

Sources are iterators of `Row`s (`loaders.observation_formats` parses CSV and NDJSON,
`loaders.gpx` GPX). `load_rows` groups consecutive rows by run key and writes each run as
one unit: the run row, its samples by COPY in chunks (constant memory), and the content
hash of its normalized samples. A malformed row rolls its run back and the rest of that run
is skipped; the other runs of the file still load. A run whose hash is stored for the
terrain already is a duplicate: rolled back and reported with the stored run's id.

Each run is written in its own savepoint, and the runs are committed in batches (at most
`BATCH_RUNS` runs or `BATCH_ROWS` samples): the stored metrics of a batch are computed in
one pass at its COMMIT, which for short runs costs less than half of one pass per run. A
run is stored whole or not at all; a crash loses at most the open batch, and loading the
same log again stores just what is missing.
"""

from __future__ import annotations

import hashlib
import struct
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import psycopg
from psycopg import errors as pgerr

from service.errors import LoadError

#: Samples handed to COPY per statement.
CHUNK_ROWS = 20_000
#: Runs and samples committed together (few savepoints per transaction: more than 64
#: subtransactions would slow every other session's snapshot checks).
BATCH_RUNS = 32
BATCH_ROWS = 100_000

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
    text: str | None = None  # the record as COPY text after its seq field (see with_copy_text)


@dataclass
class RunOutcome:
    """The result for one run of a log."""

    file: str
    key: str | None
    status: str  # loaded | duplicate | rejected
    run_id: int | None = None
    observations: int = 0
    error: str | None = None
    first_line: int | None = None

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
            "observations": self.observations,
            "runs": [r.as_dict() for r in self.runs],
        }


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


def with_copy_text(rows: Iterable[Row], srid: int) -> Iterator[Row]:
    """The rows with their COPY text filled in: run in the read-ahead thread, it moves the
    formatting off the loading thread (the text, and so the content hash, are the same)."""
    prefix = ewkb_prefix(srid)
    for row in rows:
        if isinstance(row.rec, LoadError):
            yield row
        else:
            yield row._replace(text=copy_text(row.rec, prefix))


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
            row = self.conn.execute(
                "SELECT id FROM iia.route_config WHERE terrain_id = %s AND name = %s",
                (self.terrain_id, name),
            ).fetchone()
            if row is None:
                raise LoadError(
                    self.file,
                    f"no route configuration named {name!r} on this terrain",
                    line=line,
                    field="config",
                )
            self._configs[name] = int(row[0])
        return self._configs[name]

    def write(
        self, rows: Iterable[Row], first: Row, run_id: int, on_rows: Callable[[int], None]
    ) -> tuple[int, str]:
        """COPY `first` and the rows after it (one run) for `run_id`; returns (count, sha256).

        Raises LoadError on the first bad row; the caller rolls the transaction back.
        """
        digest = hashlib.sha256()
        rid = f"{run_id}\t"
        prefix = self.prefix
        rests: list[str] = []
        last_t: int | None = None
        last_line = 0
        seq = 0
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
            rests.append(f"{seq}\t{row.text or copy_text(rec, prefix)}")
            seq += 1
            if len(rests) >= CHUNK_ROWS:
                self._flush(rests, rid, digest)
                on_rows(len(rests))
                rests = []
        if rests:
            self._flush(rests, rid, digest)
            on_rows(len(rests))
        self.last_sha = digest.hexdigest()
        return seq, self.last_sha

    def _flush(self, rests: list[str], rid: str, digest: Any) -> None:
        digest.update("".join(rests).encode())
        body = "".join([rid + r for r in rests])
        with (
            self.conn.cursor() as cur,
            cur.copy(
                "COPY iia.observation (run_id, seq, t_ms, geom, vx, vy, vz, yaw) FROM STDIN"
            ) as copy,
        ):
            copy.write(body)


def _chain(first: Row, rest: Iterable[Row]) -> Iterable[Row]:
    yield first
    yield from rest


class _RunRows:
    """Iterates the rows of one run key from a shared iterator; remembers the next run's row."""

    def __init__(self, it: Any, key: str | None) -> None:
        self.it = it
        self.key = key
        self.next_row: Row | None = None

    def __iter__(self) -> _RunRows:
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


def load_rows(
    conn: psycopg.Connection,
    terrain_id: int,
    srid: int,
    file: str,
    rows: Iterable[Row],
    meta: RunMeta,
    *,
    ext_key: str | None = None,
    on_rows: Callable[[int], None] = lambda n: None,
    result: LoadResult | None = None,
) -> LoadResult:
    """Load every run of one log, each run atomic, committed in batches. `conn` must be idle."""
    result = result if result is not None else LoadResult()
    writer = RunWriter(conn, terrain_id, srid, file)
    # Asynchronous commit is safe for these batches: a load is idempotent, so a crash that
    # loses the last commits is repaired by loading the same log again.
    conn.execute("SET synchronous_commit = off")
    conn.commit()
    try:
        return _load_all(conn, writer, terrain_id, file, rows, meta, ext_key, on_rows, result)
    finally:
        conn.rollback()
        conn.execute("RESET synchronous_commit")
        conn.commit()


class _Duplicate(Exception):
    """The run's samples are stored already: its savepoint rolls back (outcome says which)."""


class _Batch:
    """The runs written since the last COMMIT; they count as loaded once it succeeds."""

    def __init__(self, conn: psycopg.Connection) -> None:
        self.conn = conn
        self.outcomes: list[RunOutcome] = []
        self.rows = 0

    def begin(self) -> None:
        """Open the batch's transaction, so each run's `conn.transaction()` is a savepoint."""
        if self.conn.info.transaction_status == psycopg.pq.TransactionStatus.IDLE:
            self.conn.execute("SELECT 1")

    def add(self, outcome: RunOutcome) -> None:
        self.outcomes.append(outcome)
        self.rows += outcome.observations
        if len(self.outcomes) >= BATCH_RUNS or self.rows >= BATCH_ROWS:
            self.commit()

    def commit(self) -> None:
        """COMMIT (the batch's metrics are computed here); on failure no run of it is stored."""
        try:
            self.conn.commit()
        except psycopg.Error as exc:
            self.conn.rollback()
            reason = f"{type(exc).__name__} at commit: {str(exc).splitlines()[0]}"
            for o in self.outcomes:
                o.status, o.run_id, o.observations = "rejected", None, 0
                o.error = f"{o.file}: not stored ({reason}); load the file again"
        self.outcomes, self.rows = [], 0


def _load_all(
    conn: psycopg.Connection,
    writer: RunWriter,
    terrain_id: int,
    file: str,
    rows: Iterable[Row],
    meta: RunMeta,
    ext_key: str | None,
    on_rows: Callable[[int], None],
    result: LoadResult,
) -> LoadResult:
    it = iter(rows)
    seen: set[str | None] = set()
    batch = _Batch(conn)
    row: Row | None = next(it, None)
    try:
        while row is not None:
            group = _RunRows(it, row.key)
            key = row.key if row.key is not None else ext_key
            outcome = RunOutcome(file=file, key=key, status="rejected", first_line=row.line)
            result.runs.append(outcome)
            batch.begin()
            try:
                if row.key in seen:
                    raise LoadError(
                        file,
                        f"the rows of run {row.key!r} are not contiguous; group a log's rows"
                        " by run",
                        line=row.line,
                        field="run",
                    )
                seen.add(row.key)
                with conn.transaction():  # a savepoint: a bad run rolls back alone
                    _load_one(conn, writer, terrain_id, row, group, meta, key, outcome, on_rows)
            except _Duplicate:
                pass
            except pgerr.UniqueViolation:  # another session stored the same samples first
                outcome.status = "duplicate"
                outcome.run_id = stored_run_with_hash(conn, terrain_id, writer.last_sha)
            except LoadError as exc:
                outcome.status, outcome.run_id, outcome.observations = "rejected", None, 0
                outcome.error = exc.message
                group.drain()
            if outcome.status == "loaded":
                batch.add(outcome)
            row = group.next_row
        batch.commit()
    except BaseException:
        conn.rollback()
        raise
    return result


def _load_one(
    conn: psycopg.Connection,
    writer: RunWriter,
    terrain_id: int,
    first: Row,
    group: _RunRows,
    meta: RunMeta,
    key: str | None,
    outcome: RunOutcome,
    on_rows: Callable[[int], None],
) -> None:
    category, subject, config = meta.category, meta.subject, meta.config
    if first.meta is not None:
        category = first.meta[0] or category
        subject = first.meta[1] or subject
        config = first.meta[2] or config
    if not category:
        raise LoadError(
            writer.file,
            "no category: give one (--category) or a category column",
            line=first.line,
            field="category",
        )
    config_id = writer.config_id(config, first.line)
    run_id = writer.next_run_id()
    n, sha = writer.write(group, first, run_id, on_rows)
    other = stored_run_with_hash(conn, terrain_id, sha)
    if other is not None:  # the same samples are stored (or loaded earlier in this batch)
        outcome.status, outcome.observations, outcome.run_id = "duplicate", n, other
        raise _Duplicate
    conn.execute(
        "INSERT INTO iia.run (id, terrain_id, route_config_id, category, subject,"
        " source, ext_key, content_sha256, notes) OVERRIDING SYSTEM VALUE"
        " VALUES (%s, %s, %s, %s, %s, %s, %s, %s, %s)",
        (
            run_id,
            terrain_id,
            config_id,
            category,
            subject,
            meta.source,
            key,
            sha,
            f"loaded from {writer.file}",
        ),
    )
    outcome.status, outcome.run_id, outcome.observations = "loaded", run_id, n


def stored_run_with_hash(conn: psycopg.Connection, terrain_id: int, sha: str) -> int | None:
    """The run of the terrain whose observations have content hash `sha`, if any."""
    row = conn.execute(
        "SELECT id FROM iia.run WHERE terrain_id = %s AND content_sha256 = %s", (terrain_id, sha)
    ).fetchone()
    return int(row[0]) if row else None


def load_into_run(
    conn: psycopg.Connection, run_id: int, file: str, rows: Iterable[Row]
) -> RunOutcome:
    """Load one run's samples into the existing, empty run `run_id` (one transaction).

    NotFound for an unknown run, Conflict when it has observations already or when the
    terrain stores the same samples as another run; LoadError for a bad row.
    """
    from service.errors import Conflict, NotFound

    run = conn.execute(
        "SELECT r.terrain_id, t.srid FROM iia.run r JOIN iia.terrain t ON t.id = r.terrain_id"
        " WHERE r.id = %s FOR UPDATE OF r",
        (run_id,),
    ).fetchone()
    if run is None:
        conn.rollback()
        raise NotFound(f"no run with id {run_id}", field="run_id")
    terrain_id, srid = int(run[0]), int(run[1])
    if conn.execute(
        "SELECT 1 FROM iia.observation WHERE run_id = %s LIMIT 1", (run_id,)
    ).fetchone():
        conn.rollback()
        raise Conflict(f"run {run_id} has observations already", run_id=run_id)
    writer = RunWriter(conn, terrain_id, srid, file)
    it = iter(rows)
    try:
        first = next(it, None)
        if first is None:
            raise LoadError(file, "no observations")
        group = _RunRows(it, first.key)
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
            raise Conflict(f"run {other} stores these observations already", run_id=other)
        conn.execute("UPDATE iia.run SET content_sha256 = %s WHERE id = %s", (sha, run_id))
        conn.commit()
    except BaseException:
        conn.rollback()
        raise
    return RunOutcome(file=file, key=None, status="loaded", run_id=run_id, observations=n)
