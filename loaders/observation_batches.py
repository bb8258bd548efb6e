"""Load a whole observation log: runs grouped by key, each stored whole or not at all.

`load_rows` reads consecutive rows by run key. A malformed row rejects its run (file:line,
field, reason) and the rest of that run is skipped; the other runs of the log still load. A
run whose content hash is stored for the terrain already is a duplicate, reported with the
stored run's id.

Runs are committed in batches of at most `BATCH_RUNS` runs or `BATCH_ROWS` samples. A short
run (fewer than `CHUNK_ROWS` samples) is validated whole in memory first, so a batch of them
is written with one duplicate look-up, one COPY and one INSERT; a long run streams by COPY
in chunks inside its own savepoint. If the batch's combined write fails in the server (a
concurrent load of the same samples, say), it is redone one run per savepoint, so only the
offending run fails. The stored metrics of the batch are computed in one pass at its
COMMIT; if the COMMIT fails (a value the metrics cannot take), the batch's short runs are
redone one run per transaction, so again only the offending run fails. A crash loses at
most the open batch; loading the same log again stores just what is missing.

What a load reports is what was committed: when the connection is lost, the open batch's
runs are reported `rejected` (not stored), or `unknown` when the connection went during
their COMMIT (`loaders.observation_files` then looks them up on a new connection).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass

import psycopg
from psycopg import errors as pgerr

from loaders import observation_metrics
from loaders.observations import (
    CHUNK_ROWS,
    LoadResult,
    NotContiguous,
    Row,
    RunMeta,
    RunOutcome,
    RunRows,
    RunSamples,
    RunWriter,
    not_contiguous,
    stored_run_with_hash,
)
from service.errors import LoadError

#: Runs and samples committed together.
BATCH_RUNS = 32
BATCH_ROWS = 100_000

_INSERT_RUNS = """
INSERT INTO iia.run (id, terrain_id, route_config_id, category, subject, source, ext_key,
                     content_sha256, notes) OVERRIDING SYSTEM VALUE
SELECT * FROM unnest(%s::bigint[], %s::integer[], %s::integer[], %s::text[], %s::text[],
                     %s::text[], %s::text[], %s::text[], %s::text[])
"""

RunValues = tuple[int, int, int | None, str, str | None, str, str | None, str, str]


class _Duplicate(Exception):
    """A long run's samples are stored already: its savepoint rolls back."""


@dataclass
class _Pending:
    """A validated short run, not written yet: its run row and its samples."""

    outcome: RunOutcome
    values: RunValues
    samples: RunSamples

    @property
    def sha(self) -> str:
        return self.values[7]

    @property
    def run(self) -> tuple[int, RunSamples]:
        return self.values[0], self.samples


class _Batch:
    """The runs since the last COMMIT; they count as loaded once it succeeds."""

    def __init__(self, conn: psycopg.Connection, writer: RunWriter) -> None:
        self.conn = conn
        self.writer = writer
        self.pending: list[_Pending] = []
        self.written: list[RunOutcome] = []
        self.rows = 0

    def begin(self) -> None:
        """Open the batch's transaction, so `conn.transaction()` makes savepoints. It writes
        the observations of runs it inserts only, which their insert marks for the metrics,
        so the observation insert trigger need not mark them again (migration 0025)."""
        if self.conn.info.transaction_status == psycopg.pq.TransactionStatus.IDLE:
            self.conn.execute("SELECT set_config('iia.load_new_runs', 'on', true)")

    def add(self, outcome: RunOutcome, pending: _Pending | None) -> None:
        if pending is not None:
            self.pending.append(pending)
        else:
            self.written.append(outcome)
        self.rows += outcome.observations
        if len(self.pending) + len(self.written) >= BATCH_RUNS or self.rows >= BATCH_ROWS:
            self.commit()

    def outcomes(self) -> list[RunOutcome]:
        return self.written + [p.outcome for p in self.pending]

    def commit(self) -> None:
        """Write the pending runs, then COMMIT (the batch's metrics are computed there); if
        the COMMIT fails, the short runs are redone one per transaction and the long ones
        (streamed, no longer in memory) say why they were not stored."""
        try:
            self._write_pending()
        except psycopg.OperationalError:
            raise  # the connection is gone: the load is interrupted
        try:
            self.conn.commit()
        except psycopg.OperationalError:
            for o in self.outcomes():
                if o.status in ("loaded", "pending"):
                    o.status = "unknown"  # lost during COMMIT: stored or not, unknown here
            raise
        except psycopg.Error as exc:
            self.conn.rollback()
            reason = _reason(exc)
            for o in self.written:
                if o.status in ("loaded", "pending"):
                    o.status, o.run_id, o.observations = "rejected", None, 0
                    o.error = f"{o.file}: not stored ({reason}); load the file again"
            for p in self.pending:
                if p.outcome.status in ("loaded", "pending"):
                    self._redo(p)
        self.pending, self.written, self.rows = [], [], 0

    def _redo(self, p: _Pending) -> None:
        """One short run in its own transaction, after its batch's COMMIT failed."""
        o = p.outcome
        o.status = "pending"
        try:
            self._write_one(p)
            self.conn.commit()
        except psycopg.OperationalError:
            o.status = "unknown"
            raise
        except psycopg.Error as exc:
            self.conn.rollback()
            o.status, o.run_id, o.observations = "rejected", None, 0
            line = f":{o.first_line}" if o.first_line else ""
            o.error = f"{o.file}{line}: the database refused the run at commit ({_reason(exc)})"

    def _write_pending(self) -> None:
        if not self.pending:
            return
        shas = [p.sha for p in self.pending]
        known: dict[str, int] = dict(
            self.conn.execute(
                "SELECT content_sha256, id FROM iia.run"
                " WHERE terrain_id = %s AND content_sha256 = ANY(%s)",
                (self.writer.terrain_id, shas),
            ).fetchall()
        )
        fresh: list[_Pending] = []
        for p in self.pending:
            other = known.get(p.sha)
            if other is not None:  # stored already, or earlier in this log
                p.outcome.status, p.outcome.run_id = "duplicate", int(other)
            else:
                known[p.sha] = p.values[0]
                fresh.append(p)
        if not fresh:
            return
        columns = [list(c) for c in zip(*(p.values for p in fresh), strict=True)]
        try:
            with self.conn.transaction():
                self.writer.copy_runs(p.run for p in fresh)
                self.conn.execute(_INSERT_RUNS, columns)
                _store_metrics(self.conn, fresh)
        except psycopg.Error:
            for p in fresh:
                self._write_one(p)
        else:
            for p in fresh:
                p.outcome.status, p.outcome.run_id = "loaded", p.values[0]

    def _write_one(self, p: _Pending) -> None:
        """One run in its own savepoint: after the batch's combined write failed."""
        o = p.outcome
        try:
            with self.conn.transaction():
                other = stored_run_with_hash(self.conn, self.writer.terrain_id, p.sha)
                if other is not None:
                    o.status, o.run_id = "duplicate", other
                    return
                self.writer.copy_runs([p.run])
                self.conn.execute(_INSERT_RUNS, [[v] for v in p.values])
                _store_metrics(self.conn, [p])
            o.status, o.run_id = "loaded", p.values[0]
        except pgerr.UniqueViolation:  # another session stored the same samples first
            o.status = "duplicate"
            o.run_id = stored_run_with_hash(self.conn, self.writer.terrain_id, p.sha)
        except psycopg.Error as exc:
            o.status, o.run_id, o.observations = "rejected", None, 0
            line = f":{o.first_line}" if o.first_line else ""
            o.error = f"{o.file}{line}: the database refused the run ({_reason(exc)})"


def _store_metrics(conn: psycopg.Connection, runs: list[_Pending]) -> None:
    """The written short runs' metrics, from their samples in memory (not at COMMIT)."""
    observation_metrics.store_loaded_metrics(conn, [(p.values[0], p.samples.array) for p in runs])


def _reason(exc: psycopg.Error) -> str:
    text = str(exc).splitlines()[0] if str(exc) else ""
    return f"{type(exc).__name__}: {text}"


def interrupted(outcomes: list[RunOutcome]) -> None:
    """Mark the runs of a batch that was never committed as not stored."""
    for o in outcomes:
        if o.status in ("loaded", "pending"):
            o.status, o.run_id, o.observations = "rejected", None, 0
            o.error = f"{o.file}: not stored: the load was interrupted before its commit"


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
    """Load every run of one log, each run whole or not at all. `conn` must be idle."""
    result = result if result is not None else LoadResult()
    writer = RunWriter(conn, terrain_id, srid, file)
    # Asynchronous commit is safe for these batches: a load is idempotent, so a crash that
    # loses the last commits is repaired by loading the same log again.
    conn.execute("SET synchronous_commit = off")
    conn.commit()
    try:
        return _load_all(conn, writer, file, rows, meta, ext_key, on_rows, result)
    finally:
        if not (conn.closed or conn.broken):
            conn.rollback()
            conn.execute("RESET synchronous_commit")
            conn.commit()


def _load_all(
    conn: psycopg.Connection,
    writer: RunWriter,
    file: str,
    rows: Iterable[Row],
    meta: RunMeta,
    ext_key: str | None,
    on_rows: Callable[[int], None],
    result: LoadResult,
) -> LoadResult:
    it = iter(rows)
    seen: set[str | None] = set()
    batch = _Batch(conn, writer)
    row: Row | None = next(it, None)
    try:
        while row is not None:
            group = RunRows(it, row.key)
            key = row.key if row.key is not None else ext_key
            outcome = RunOutcome(file=file, key=key, status="rejected", first_line=row.line)
            result.runs.append(outcome)
            batch.begin()
            pending = None
            try:
                if row.key in seen:
                    raise not_contiguous(file, row.key, row.line)
                if type(row.rec) is NotContiguous:  # its first rows went to another process
                    raise row.rec
                seen.add(row.key)
                pending = _load_one(writer, row, group, meta, key, outcome, on_rows)
            except _Duplicate:
                pass
            except pgerr.UniqueViolation:  # another session stored the same samples first
                outcome.status = "duplicate"
                outcome.run_id = stored_run_with_hash(conn, writer.terrain_id, writer.last_sha)
            except LoadError as exc:
                outcome.status, outcome.run_id, outcome.observations = "rejected", None, 0
                outcome.error = exc.message
                group.drain()
            if outcome.status in ("loaded", "pending"):
                batch.add(outcome, pending)
            row = group.next_row
        batch.commit()
    except BaseException:
        interrupted(batch.outcomes())
        if not (conn.closed or conn.broken):
            conn.rollback()
        raise
    return result


def _load_one(
    writer: RunWriter,
    first: Row,
    group: RunRows,
    meta: RunMeta,
    key: str | None,
    outcome: RunOutcome,
    on_rows: Callable[[int], None],
) -> _Pending | None:
    """Validate one run; a short one is returned for the batch's combined write (nothing of
    it is written yet), a long one is written here, streamed inside its own savepoint (a long
    run that fails rolls back alone), and None is returned."""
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
    outcome.category = category
    for name, value, most in (
        ("category", category, 50),
        ("subject", subject, 200),
        ("run", key, 500),
    ):
        if value is not None and len(value) > most:
            raise LoadError(
                writer.file, f"longer than {most} characters", line=first.line, field=name
            )
    config_id = writer.config_id(config, first.line)
    run_id = writer.next_run_id()
    rows = writer.start(first, group)
    head = writer.take(rows)
    if len(head) < CHUNK_ROWS:
        samples = writer.finish(head)
        on_rows(len(samples))
        outcome.observations, outcome.status = len(samples), "pending"
        return _Pending(outcome, _values(writer, run_id, config_id, category, subject, meta,
                                         key, samples.sha), samples)  # fmt: skip
    with writer.conn.transaction():
        n, sha = writer.stream(head, rows, run_id, on_rows)
        outcome.observations = n
        other = stored_run_with_hash(writer.conn, writer.terrain_id, sha)
        if other is not None:  # the same samples are stored (or loaded earlier in this batch)
            outcome.status, outcome.run_id = "duplicate", other
            raise _Duplicate
        values = _values(writer, run_id, config_id, category, subject, meta, key, sha)
        writer.conn.execute(_INSERT_RUNS, [[v] for v in values])
    outcome.status, outcome.run_id = "loaded", run_id
    return None


def _values(
    writer: RunWriter,
    run_id: int,
    config_id: int | None,
    category: str,
    subject: str | None,
    meta: RunMeta,
    key: str | None,
    sha: str,
) -> RunValues:
    return (run_id, writer.terrain_id, config_id, category, subject, meta.source, key, sha,
            f"loaded from {writer.file}")  # fmt: skip
