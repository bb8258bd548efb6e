"""Observation logs (Table 5.1) → `iia.observation`: rows, run outcomes, and the run writer.

Sources are iterators of `Row`s (`loaders.observation_formats` parses CSV and NDJSON,
`loaders.gpx` GPX). `RunWriter` validates one run's rows (time order), hashes its samples
(the content hash that makes loads idempotent) and COPYs them in PostgreSQL's binary format
(`loaders.observation_copy`), in chunks for long runs (constant memory). `loaders.observation_batches.load_rows` loads a whole log;
`load_into_run` fills one existing run (the HTTP upload).
"""

from __future__ import annotations

import hashlib
import itertools
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np
import psycopg

from loaders import observation_copy as oc
from service.errors import LoadError
from service.terrains import route_config_id

#: Samples handed to COPY per statement; a shorter run is COPYed with other runs.
CHUNK_ROWS = 20_000
#: Smallest magnitude of a value other than 0. The metrics square and multiply values and
#: their differences; PostgreSQL refuses a product that underflows to 0 (numpy rounds it),
#: so a run with values such as 1e-200 would load, and its metrics fail in SQL later.
MIN_ABS = 1e-100
#: The fields of a record, in order (the parsed sample: `oc.samples`).
FIELDS = ("timestamp_ms", "x", "y", "z", "vx", "vy", "vz", "yaw")

#: (t_ms, x, y, z, vx, vy, vz | None, yaw | None)
Record = tuple[int, float, float, float, float, float, float | None, float | None]


@dataclass(frozen=True)
class RunMeta:
    """What a run is: category, subject, route configuration name, source."""

    category: str
    subject: str | None = None
    config: str | None = None
    source: str = "human"


@dataclass(frozen=True)
class Block:
    """Consecutive samples of one run parsed at once (`loaders.observation_blocks`): their
    (n, 8) array as `loaders.observation_copy.samples` makes it, and their line numbers.
    Every value passed the parser's checks; time order and MIN_ABS are RunWriter's."""

    array: np.ndarray
    lines: np.ndarray

    def __len__(self) -> int:
        return len(self.lines)


class Row(NamedTuple):
    """One parsed line (its number, run key, metadata overrides, and a record or the error),
    or a `Block` of lines of one run (the number, key and metadata of its first line)."""

    line: int
    key: str | None
    meta: tuple[str | None, str | None, str | None] | None  # category, subject, config
    rec: Record | LoadError | Block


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


class NotContiguous(LoadError):
    """A run key that comes back after other runs' rows. In a shared load (`--jobs`) its row
    starts a new group even when this process's previous run had the same key."""


def not_contiguous(file: str, key: str | None, line: int) -> LoadError:
    """The error of a run key that comes back after other runs' rows."""
    return NotContiguous(
        file,
        f"the rows of run {key!r} are not contiguous; group a log's rows by run",
        line=line,
        field="run",
    )


@dataclass(frozen=True)
class RunSamples:
    """The validated samples of one whole run, not written yet: the array of
    `loaders.observation_copy.samples` and their content hash."""

    array: np.ndarray
    sha: str

    def __len__(self) -> int:
        return len(self.array)


class RunWriter:
    """Writes the samples of one run: validation of time order, hashing, chunked binary COPY."""

    def __init__(self, conn: psycopg.Connection, terrain_id: int, srid: int, file: str) -> None:
        self.conn = conn
        self.terrain_id = terrain_id
        self.srid = srid
        self.file = file
        self._configs: dict[str, int] = {}
        self._ids: list[int] = []
        self._batch = 1
        self.last_sha = ""
        self._last: tuple[int, int] | None = None  # time stamp and line of the last row
        self._lines: Sequence[int] | np.ndarray = []  # the lines of the samples last taken
        self._rest: Row | None = None  # the part of a block beyond the last `take`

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
        it = self.start(first, rows)
        head = self.take(it)
        if len(head) < CHUNK_ROWS:
            short = self.finish(head)
            on_rows(len(short))
            self.copy_runs([(run_id, short)])
            return len(short), short.sha
        return self.stream(head, it, run_id, on_rows)

    def start(self, first: Row, rows: Iterable[Row]) -> Iterator[Row]:
        """Begin a run at row `first`: the rows to `take` from."""
        self._last = None
        self._rest = None
        self._digest = hashlib.sha256()
        return itertools.chain((first,), rows)

    def take(self, rows: Iterator[Row], limit: int | None = None) -> np.ndarray:
        """Up to `limit` samples of the run as one array, validated (a bad row, time not
        increasing: a LoadError naming its line and field). A block is split at the limit,
        its rest taken first next time. `limit` defaults to CHUNK_ROWS."""
        limit = CHUNK_ROWS if limit is None else limit
        parts: list[np.ndarray] = []
        line_parts: list[Any] = []
        out: list[Record] = []
        lines: list[int] = []
        append, line = out.append, lines.append
        count = 0
        last_t, last_line = self._last if self._last is not None else (None, 0)
        pending = itertools.chain((self._rest,), rows) if self._rest is not None else rows
        self._rest = None
        for row in pending:
            rec = row.rec
            if type(rec) is Block:
                if out:
                    parts.append(oc.samples(out))
                    line_parts.append(lines)
                    out, lines = [], []
                    append, line = out.append, lines.append
                block = rec
                if len(block) > limit - count:
                    cut = limit - count
                    rest = Block(block.array[cut:], block.lines[cut:])
                    self._rest = Row(int(rest.lines[0]), row.key, row.meta, rest)
                    block = Block(block.array[:cut], block.lines[:cut])
                last_t, last_line = self._in_order(block, last_t, last_line)
                parts.append(block.array)
                line_parts.append(block.lines)
                count += len(block)
                if count >= limit:
                    break
                continue
            if isinstance(rec, LoadError):
                raise rec
            assert isinstance(rec, tuple)
            t = rec[0]
            if last_t is not None and t <= last_t:
                raise self._order_error(t, last_t, last_line, row.line)
            last_t, last_line = t, row.line
            append(rec)
            line(row.line)
            count += 1
            if count >= limit:
                break
        if last_t is not None:
            self._last = (last_t, last_line)
        if not parts:
            self._lines = lines
            return oc.samples(out)
        if out:
            parts.append(oc.samples(out))
            line_parts.append(lines)
        self._lines = np.concatenate([np.asarray(p, dtype=np.int64) for p in line_parts])
        return parts[0] if len(parts) == 1 else np.concatenate(parts)

    def _in_order(self, block: Block, last_t: int | None, last_line: int) -> tuple[int | None, int]:
        """The last time stamp and line of `block` after checking its time order (within
        it and after `last_t`), as `take` checks row by row."""
        if not len(block):
            return last_t, last_line
        t = block.array[:, 0]
        if last_t is not None and t[0] <= last_t:
            raise self._order_error(int(t[0]), last_t, last_line, int(block.lines[0]))
        bad = np.flatnonzero(t[1:] <= t[:-1])
        if len(bad):
            i = int(bad[0])
            raise self._order_error(
                int(t[i + 1]), int(t[i]), int(block.lines[i]), int(block.lines[i + 1])
            )
        return int(t[-1]), int(block.lines[-1])

    def _order_error(self, t: int, last_t: int, last_line: int, line: int) -> LoadError:
        what = "duplicate time stamp" if t == last_t else "time goes backwards:"
        return LoadError(
            self.file,
            f"{what} {t} after {last_t} on line {last_line}",
            line=line,
            field="timestamp_ms",
        )

    def finish(self, samples: np.ndarray) -> RunSamples:
        """The whole run's samples (all taken) with their content hash."""
        a = self._checked(samples)
        self._digest.update(oc.hash_bytes(a))
        self.last_sha = self._digest.hexdigest()
        return RunSamples(a, self.last_sha)

    def _checked(self, a: np.ndarray) -> np.ndarray:
        """`a`, the samples of the records last taken, unless one has a value nearer 0 than
        MIN_ABS (a LoadError naming its line and field)."""
        small = (a != 0) & (np.abs(a) < MIN_ABS)  # NaN (absent vz, yaw) is never small
        if small.any():
            i, j = (int(k[0]) for k in np.nonzero(small))
            raise LoadError(
                self.file,
                f"a value nearer 0 than ±{MIN_ABS:g} other than 0: {float(a[i, j])!r} (write 0)",
                line=int(self._lines[i]),
                field=FIELDS[j],
            )
        return a

    def copy_runs(self, runs: Iterable[tuple[int, RunSamples]]) -> None:
        """COPY whole runs (run id, samples) in one statement."""
        pairs = [(rid, s.array) for rid, s in runs]
        if pairs:
            ids, arrays = zip(*pairs, strict=True)
            oc.copy_body(self.conn, oc.copy_rows(ids, arrays, self.srid))

    def stream(
        self, head: np.ndarray, rows: Iterator[Row], run_id: int, on_rows: Callable[[int], None]
    ) -> tuple[int, str]:
        """COPY a long run chunk by chunk, `head` first, then the rest of `rows`; returns
        (count, sha256). Its metrics are the SQL's, at COMMIT (not held in memory)."""
        seq = 0
        chunk = head
        while len(chunk):
            a = self._checked(chunk)
            self._digest.update(oc.hash_bytes(a))
            oc.copy_body(self.conn, oc.copy_chunk([run_id], [a], [seq], self.srid))
            on_rows(len(a))
            seq += len(a)
            chunk = self.take(rows)
        self.last_sha = self._digest.hexdigest()
        return seq, self.last_sha


class RunRows:
    """Iterates the rows of one run key from a shared iterator; remembers the next run's row."""

    def __init__(self, it: Iterator[Row], key: str | None) -> None:
        self.it = it
        self.key = key
        self.next_row: Row | None = None
        self.done = False  # the run's last row was read (and the next run's first)

    def __iter__(self) -> Iterator[Row]:
        # a generator, not __next__: one frame resume per row instead of a method call
        key = self.key
        if self.done:
            return
        for row in self.it:
            # a key that comes back in a shared load: the rows of another group of the file
            if row.key != key or type(row.rec) is NotContiguous:
                self.next_row = row
                self.done = True
                return
            yield row
        self.done = True

    def drain(self) -> None:
        """Skip the rest of this run (after an error). When its rows were all read already
        (a short run found bad after it was taken whole), nothing more is read: the next
        run's first row is `next_row`."""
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
