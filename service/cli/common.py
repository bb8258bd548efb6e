"""Helpers shared by the CLI command groups: settings, output, error reporting.

The CLI starts fast (`iia --help` in well under a second): the command modules import
typer and the standard library only, and everything else (psycopg, pydantic, rich, numpy…)
inside the commands that use it. tests/test_cli_startup.py guards that.
"""

from __future__ import annotations

import functools
import json
import sys
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from typing import TYPE_CHECKING, Any, NoReturn, TypeVar

import typer

if TYPE_CHECKING:
    import psycopg
    from pydantic import BaseModel
    from rich.console import Console
    from rich.table import Table

    from service.errors import DomainError


@functools.cache
def err_console() -> Console:
    """rich's console on standard error, made on first use."""
    from rich.console import Console

    return Console(stderr=True)


#: The CLI's words for the remedy of a domain error whose `option` detail names the keyword
#: (Python) or field (HTTP) that resolves it.
OPTION_HINTS = {
    "replace": "use --replace to replace it",
    "max_snap_distance": "a larger --max-snap-distance allows a longer snap",
}


def cli_message(exc: DomainError) -> str:
    """The error's message, with the CLI's hint when it names an option."""
    hint = OPTION_HINTS.get(str(exc.details.get("option")))
    return f"{exc.message}; {hint}" if hint else exc.message


def fail(message: str, code: int = 1) -> NoReturn:
    err_console().print(f"[bold red]error:[/] {message}", highlight=False, soft_wrap=True)
    raise typer.Exit(code)


@contextmanager
def cli_errors() -> Iterator[None]:
    """Print domain errors as one clear line and exit non-zero, instead of a traceback."""
    from service.errors import DomainError
    from service.localdb import ClusterError

    try:
        yield
    except DomainError as exc:
        fail(cli_message(exc), 2 if exc.status < 500 else 3)
    except ClusterError as exc:
        fail(str(exc), 3)


@contextmanager
def cli_connection() -> Iterator[psycopg.Connection]:
    """A database connection for a CLI command, with domain errors reported cleanly."""
    from service.db import connect
    from service.migrate import schema_problem
    from service.settings import Settings

    with cli_errors(), connect(Settings()) as conn:
        if why := schema_problem(conn):
            fail(why, 3)
        conn.rollback()  # the check's read transaction; the command starts its own
        yield conn


#: Statement timeout of the long batch commands (report, demo), instead of the service's.
BATCH_STATEMENT_TIMEOUT = "15min"


@contextmanager
def batch_connection() -> Iterator[psycopg.Connection]:
    """A CLI connection for batch work, whose statements may run longer than a request's."""
    with cli_connection() as conn:
        conn.execute(
            "SELECT set_config('statement_timeout', %s, false)", (BATCH_STATEMENT_TIMEOUT,)
        )
        conn.commit()
        yield conn


M = TypeVar("M", bound="BaseModel")


def json_model(model: type[M], text: str | None, option: str) -> M | None:
    """An option's JSON text as `model` (None when not given); a clear error and exit 2."""
    from pydantic import ValidationError

    if text is None:
        return None
    try:
        return model.model_validate(json.loads(text))
    except json.JSONDecodeError as exc:
        fail(f"{option} is not JSON: {exc.msg}", 2)
    except ValidationError as exc:
        e = exc.errors()[0]
        fail(f"{option}: {'.'.join(str(p) for p in e['loc']) or 'value'}: {e['msg']}", 2)


def print_json(data: Any) -> None:
    sys.stdout.write(json.dumps(data, indent=2, default=str) + "\n")


def new_table(*columns: str, **options: Any) -> Table:
    """A rich table (rich imported on first use)."""
    from rich.table import Table

    return Table(*columns, **options)


def print_table(table: Table) -> None:
    """Print a rich table on standard output."""
    from rich.console import Console

    Console().print(table)


def print_columns(header: Sequence[str], rows: Sequence[Sequence[str]]) -> None:
    """A plain table, columns aligned by spaces (names left, numbers right): cheap to print,
    easy to read and to cut apart in a script."""
    widths = [max(len(v) for v in col) for col in zip(header, *rows, strict=True)]
    numeric = [all(_is_number(r[k]) for r in rows) and bool(rows) for k in range(len(header))]
    for line in (header, *rows):
        cells = [
            v.rjust(w) if num else v.ljust(w)
            for v, w, num in zip(line, widths, numeric, strict=True)
        ]
        typer.echo("  ".join(cells).rstrip())


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True
