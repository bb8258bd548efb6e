"""Connections: the service's pool, plain connections for the CLI, and error translation."""

from __future__ import annotations

import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from typing import TYPE_CHECKING

import psycopg
from psycopg import errors as pgerr
from psycopg.pq import TransactionStatus

from service.errors import (
    Conflict,
    DomainError,
    Forbidden,
    InvalidInput,
    SchemaOutdated,
    Unavailable,
)
from service.settings import Settings

if TYPE_CHECKING:
    from psycopg_pool import ConnectionPool


def _configure(conn: psycopg.Connection, statement_timeout_ms: int) -> None:
    # SET takes no bound parameters; set_config does.
    conn.execute(
        "SELECT set_config('statement_timeout', %s, false)", (f"{int(statement_timeout_ms)}ms",)
    )
    conn.execute("SET client_min_messages = warning")
    conn.commit()


def end_read(conn: psycopg.Connection) -> None:
    """End the connection's transaction when it has only read (no transaction id assigned),
    so a long computation that follows holds no snapshot and no locks; a transaction with
    writes is left to its boundary (the request, the CLI command, the loader's batch),
    which alone commits or rolls back (docs/architecture.md, "Transactions"). An aborted
    transaction is rolled back: nothing in it can be committed any more. What a read-only
    transaction holds beside its snapshot (an advisory xact lock, SET LOCAL) ends with it."""
    status = conn.info.transaction_status
    if status == TransactionStatus.INERROR:
        conn.rollback()
        return
    if status != TransactionStatus.INTRANS:
        return
    row = conn.execute("SELECT pg_current_xact_id_if_assigned() IS NULL").fetchone()
    if row is not None and row[0]:
        conn.rollback()


@contextmanager
def atomic(conn: psycopg.Connection) -> Iterator[None]:
    """An all-or-nothing unit of a service function: `conn.transaction()` after `end_read`,
    so it commits at its end when the caller had only read, and is a savepoint of the
    caller's transaction (which its boundary commits) when the caller has written."""
    end_read(conn)
    with conn.transaction():
        yield


def make_pool(settings: Settings, url: str | None = None, name: str = "iia") -> ConnectionPool:
    """A connection pool for the service (the primary's, or a replica's `url`); opened by the
    app's lifespan."""
    from psycopg_pool import ConnectionPool  # the service's only: the CLI starts without it

    timeout = settings.statement_timeout_ms
    return ConnectionPool(
        url or settings.resolved_database_url(),
        min_size=settings.pool_min_size,
        max_size=settings.pool_max_size,
        timeout=settings.pool_timeout_s,
        configure=lambda conn: _configure(conn, timeout),
        check=ConnectionPool.check_connection,
        open=False,
        name=name,
        # the worker's pid: pg_stat_activity tells the workers of `iia serve --workers` apart
        kwargs={"connect_timeout": 5, "application_name": f"iia-service/{os.getpid()}"},
    )


@contextmanager
def connect(
    settings: Settings | None = None, url: str | None = None
) -> Iterator[psycopg.Connection]:
    """A plain connection (CLI, loaders, tests), configured like the pool's."""
    settings = settings or Settings()
    with translate_errors():
        conn = psycopg.connect(
            url or settings.resolved_database_url(), connect_timeout=10, application_name="iia-cli"
        )
    try:
        _configure(conn, settings.statement_timeout_ms)
        with translate_errors():
            yield conn
    finally:
        conn.close()


def pool_exhausted(pool: ConnectionPool) -> str | None:
    """Why the pool cannot lend a connection because all are lent out, or None."""
    stats = pool.get_stats()
    in_use = stats.get("pool_size", 0) - stats.get("pool_available", 0)
    if in_use < pool.max_size:
        return None
    return (
        f"all {pool.max_size} database connections are in use"
        f" ({stats.get('requests_waiting', 0)} requests waiting)"
    )


def _unavailable(exc: psycopg.OperationalError, pool: ConnectionPool | None) -> Unavailable:
    """The 503 of an operational error: the pool's timeout (a full pool is "at capacity", a
    pool that cannot connect "unavailable"; psycopg_pool is imported only where a pool is
    made, so a CLI command starts without it), a cancelled statement, or the database gone
    (shutdown, cannot connect now, connection lost)."""
    pools = sys.modules.get("psycopg_pool")
    if pools is not None and isinstance(exc, pools.PoolTimeout):
        if pool is not None and pool_exhausted(pool) is None:
            return Unavailable(
                "the database is unavailable: the service cannot open a connection; retry shortly",
                retry_after=5,
            )
        return Unavailable("the service is at capacity; retry shortly", retry_after=2)
    if isinstance(exc, pgerr.QueryCanceled):
        return Unavailable("the query took too long and was cancelled", retry_after=5)
    return Unavailable("the database is unavailable; retry shortly", retry_after=5)


@contextmanager
def translate_errors(pool: ConnectionPool | None = None) -> Iterator[None]:
    """Turn database errors into domain errors whose messages hold no database internals.

    With `pool`, a timeout waiting for a connection says whether the pool is full (at
    capacity) or cannot connect (the database is unavailable).
    """
    try:
        yield
    except DomainError:
        raise
    except psycopg.OperationalError as exc:  # also the pool's timeout, cancel, shutdown
        raise _unavailable(exc, pool) from exc
    except (pgerr.InsufficientPrivilege, pgerr.ReadOnlySqlTransaction) as exc:
        raise Forbidden("the service's database role may not change data") from exc
    except (
        pgerr.UndefinedTable,
        pgerr.UndefinedFunction,
        pgerr.UndefinedColumn,
        pgerr.InvalidSchemaName,
    ) as exc:
        # The project's SQL names only objects its migrations make: one missing means the
        # database was not migrated to this version (or its schema iia_api was dropped).
        raise SchemaOutdated(
            "the database lacks a table, column, view or function this version of the service"
            " needs: run `iia migrate`"
        ) from exc
    except pgerr.UniqueViolation as exc:
        raise Conflict("that object exists already") from exc
    except psycopg.IntegrityError as exc:  # check, not-null, foreign key, exclusion
        diag = exc.diag
        what = diag.constraint_name or diag.column_name or "a constraint"
        raise InvalidInput(f"the data breaks {what} of {diag.table_name or 'a table'}") from exc
    except psycopg.DataError as exc:  # SQLSTATE class 22, or the client's (a NUL byte in text)
        reason = (
            "text may not contain NUL bytes"
            if "NUL" in str(exc)
            else "a value is out of range or malformed"
        )
        raise InvalidInput(reason) from exc
