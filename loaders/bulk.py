"""Staging tables, COPY and the one-transaction rule shared by every loader.

The API is small on purpose:

- `bulk_transaction(conn)`: a transaction (or a savepoint inside the caller's) with no
  statement timeout, for a whole load; any exception rolls everything back.
- `create_staging(conn, name, columns)`: a TEMP table (dropped at commit) with a leading
  `pos bigint` identity column that numbers the rows in COPY order.
- `copy_rows(conn, name, columns, rows)`: stream Python rows into it through COPY.
- `copy_csv(conn, name, columns, stream, file=...)`: stream a CSV file's bytes through COPY
  unparsed (the server parses); a malformed value becomes a `LoadError` naming the line.
- `analyze(conn, name)`: statistics for a staging table (autovacuum never sees TEMP tables).
- `deferred_indexes(conn, table)`: for a bulk load, drop a table's plain indexes, its keys
  (primary, unique) that no foreign key needs, its foreign keys and (on request) its insert
  triggers with a transition table, and re-create them at the end (one sorted build and one
  validating join instead of row-by-row maintenance).
- `LoadReport`: counts, dropped items, messages and phase timings of a load.
"""

from __future__ import annotations

import re
import time
from collections.abc import Iterable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any, Protocol

import psycopg
from psycopg import errors as pgerr
from psycopg import sql

from service.errors import LoadError

#: Bytes handed to COPY per write when streaming a file.
CHUNK = 1 << 20

_COPY_CONTEXT = re.compile(r"COPY \S+, line (\d+)(?:, column (\w+))?")


@dataclass
class LoadReport:
    """What a load did: the terrain, row counts, what was dropped and why, and notes."""

    terrain: str
    counts: dict[str, int] = field(default_factory=dict)
    dropped: dict[str, int] = field(default_factory=dict)
    messages: list[str] = field(default_factory=list)
    seconds: dict[str, float] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        return {
            "terrain": self.terrain,
            "counts": dict(self.counts),
            "dropped": dict(self.dropped),
            "messages": list(self.messages),
            "seconds": {k: round(v, 3) for k, v in self.seconds.items()},
        }

    @contextmanager
    def timed(self, phase: str) -> Iterator[None]:
        """Add the wall time of the block to `seconds[phase]`."""
        start = time.perf_counter()
        try:
            yield
        finally:
            self.seconds[phase] = self.seconds.get(phase, 0.0) + time.perf_counter() - start


@contextmanager
def bulk_transaction(conn: psycopg.Connection) -> Iterator[psycopg.Connection]:
    """One transaction for a whole load, without the service's statement timeout.

    Commits on exit when the connection was idle; inside a transaction the caller already
    opened it is a savepoint, and the caller commits.
    """
    with conn.transaction():
        conn.execute("SET LOCAL statement_timeout = 0")
        yield conn


def create_staging(conn: psycopg.Connection, name: str, columns: Sequence[tuple[str, str]]) -> None:
    """Create TEMP table `name` (column, type)… plus `pos`, the 1-based row number in COPY order."""
    # A cached sequence: the same consecutive numbers in one session, a third cheaper COPY.
    cols: list[sql.Composable] = [sql.SQL("pos bigint GENERATED ALWAYS AS IDENTITY (CACHE 10000)")]
    cols += [sql.SQL("{} {}").format(sql.Identifier(c), sql.SQL(t)) for c, t in columns]
    conn.execute(sql.SQL("DROP TABLE IF EXISTS {}").format(sql.Identifier(name)))
    conn.execute(
        sql.SQL("CREATE TEMP TABLE {} ({}) ON COMMIT DROP").format(
            sql.Identifier(name), sql.SQL(", ").join(cols)
        )
    )


def _copy_statement(name: str, columns: Sequence[str], options: str = "") -> sql.Composed:
    return sql.SQL("COPY {} ({}) FROM STDIN{}").format(
        sql.Identifier(name), sql.SQL(", ").join(map(sql.Identifier, columns)), sql.SQL(options)
    )


def copy_rows(
    conn: psycopg.Connection, name: str, columns: Sequence[str], rows: Iterable[Sequence[Any]]
) -> int:
    """COPY `rows` (tuples in `columns` order; None is NULL) into staging table `name`."""
    n = 0
    with conn.cursor() as cur, cur.copy(_copy_statement(name, columns)) as copy:
        for row in rows:
            copy.write_row(row)
            n += 1
    return n


class Readable(Protocol):
    def read(self, n: int, /) -> bytes: ...


def copy_csv(
    conn: psycopg.Connection,
    name: str,
    columns: Sequence[str],
    stream: Readable,
    *,
    file: str,
    first_line: int = 2,
    labels: Mapping[str, str] | None = None,
) -> int:
    """COPY a CSV byte stream (header already consumed) into `name`; returns the row count.

    The server parses the values; its complaint about a row is raised as a `LoadError` with
    the file's line number (`first_line` is the line of the stream's first row) and the
    column as the file calls it (`labels`: staging column → file column).
    """
    options = " WITH (FORMAT csv)"
    try:
        with conn.cursor() as cur:
            with cur.copy(_copy_statement(name, columns, options)) as copy:
                while chunk := stream.read(CHUNK):
                    copy.write(chunk)
            return cur.rowcount
    except (psycopg.DataError, psycopg.IntegrityError) as exc:
        raise copy_error(exc, file, first_line, labels or {}) from exc


def copy_error(
    exc: psycopg.Error, file: str, first_line: int, labels: Mapping[str, str]
) -> LoadError:
    """A LoadError for a COPY failure: the file's line, the column, the server's reason."""
    diag = exc.diag
    m = _COPY_CONTEXT.search(diag.context or "")
    line = int(m.group(1)) + first_line - 1 if m else None
    column = m.group(2) if m and m.group(2) else diag.column_name
    column = labels.get(column, column) if column else None
    reason = (diag.message_primary or "malformed row").replace("double precision", "number")
    if isinstance(exc, pgerr.NotNullViolation):
        reason = "a value is required"
    return LoadError(file, reason, line=line, field=column)


def analyze(conn: psycopg.Connection, name: str) -> None:
    conn.execute(sql.SQL("ANALYZE {}").format(sql.Identifier(name)))


#: A load of at least this many rows, and at least as many as the table holds, is a bulk load.
BULK_ROWS = 100_000


def is_bulk(conn: psycopg.Connection, table: str, rows: int) -> bool:
    """Would re-building `table`'s indexes after the load be cheaper than maintaining them?"""
    row = conn.execute(
        "SELECT greatest(reltuples, 0) FROM pg_class WHERE oid = %s::regclass", (table,)
    ).fetchone()
    return rows >= BULK_ROWS and rows >= (row[0] if row else 0)


_INDEXES = """
SELECT i.indexrelid::regclass::text, pg_get_indexdef(i.indexrelid) FROM pg_index i
WHERE i.indrelid = %(t)s::regclass
  AND NOT EXISTS (SELECT 1 FROM pg_constraint c WHERE c.conindid = i.indexrelid)
  AND (NOT i.indisunique OR %(unique)s)
"""
# Unique constraints and the primary key, unless a foreign key depends on them.
_UNIQUE = """
SELECT c.conname, pg_get_constraintdef(c.oid) FROM pg_constraint c
WHERE c.conrelid = %s::regclass AND c.contype IN ('p', 'u')
  AND NOT EXISTS (SELECT 1 FROM pg_constraint f WHERE f.contype = 'f' AND f.conindid = c.conindid)
ORDER BY c.conname
"""
_FOREIGN_KEYS = """
SELECT conname, pg_get_constraintdef(oid) FROM pg_constraint
WHERE conrelid = %s::regclass AND contype = 'f' ORDER BY conname
"""
# AFTER INSERT triggers that capture the inserted rows: the capture costs even when disabled.
_INSERT_TRIGGERS = """
SELECT tgname, pg_get_triggerdef(oid) FROM pg_trigger
WHERE tgrelid = %s::regclass AND NOT tgisinternal AND tgnewtable IS NOT NULL
  AND tgtype & 4 <> 0 ORDER BY tgname
"""


@contextmanager
def deferred_indexes(
    conn: psycopg.Connection,
    table: str,
    *,
    foreign_keys: bool = True,
    unique: bool = False,
    insert_triggers: bool = False,
) -> Iterator[None]:
    """Drop `table`'s non-unique indexes and its foreign keys, and re-create them on exit.

    `unique`: also its primary key, unique constraints and unique indexes that no foreign
    key references (the caller has checked the rows: a violation on re-creation is an
    IntegrityError; a referenced key stays and is maintained). `insert_triggers`: also its AFTER INSERT triggers with a
    transition table; they do not fire for the rows inserted meanwhile, so the caller does
    their work. Inside the load's transaction: a failure restores everything. The table is
    locked (ACCESS EXCLUSIVE) until commit, so readers wait for a bulk load. The DDL
    re-created is the catalog's own (`pg_get_indexdef`, `pg_get_constraintdef`,
    `pg_get_triggerdef`).
    """
    indexes = conn.execute(_INDEXES, {"t": table, "unique": unique}).fetchall()
    uniques = conn.execute(_UNIQUE, (table,)).fetchall() if unique else []
    fks = conn.execute(_FOREIGN_KEYS, (table,)).fetchall() if foreign_keys else []
    triggers = conn.execute(_INSERT_TRIGGERS, (table,)).fetchall() if insert_triggers else []
    qualified = sql.SQL(table)  # a fixed table name from the loader, e.g. "iia.reachspec"
    for name, _ in fks + uniques:
        conn.execute(
            sql.SQL("ALTER TABLE {} DROP CONSTRAINT {}").format(qualified, sql.Identifier(name))
        )
    for name, _ in indexes:
        conn.execute(sql.SQL("DROP INDEX {}").format(sql.SQL(name)))
    for name, _ in triggers:
        conn.execute(sql.SQL("DROP TRIGGER {} ON {}").format(sql.Identifier(name), qualified))
    yield
    conn.execute("SET LOCAL maintenance_work_mem = '512MB'")
    for _, definition in indexes + triggers:
        conn.execute(sql.SQL(definition))
    for name, definition in uniques + fks:
        conn.execute(
            sql.SQL("ALTER TABLE {} ADD CONSTRAINT {} {}").format(
                qualified, sql.Identifier(name), sql.SQL(definition)
            )
        )
