"""Helpers shared by the CLI command groups: settings, output, error reporting."""

from __future__ import annotations

import json
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any, NoReturn, TypeVar

import psycopg
import typer
from pydantic import BaseModel, ValidationError
from rich.console import Console

from service.db import connect
from service.errors import DomainError
from service.settings import Settings

err_console = Console(stderr=True)


def fail(message: str, code: int = 1) -> NoReturn:
    err_console.print(f"[bold red]error:[/] {message}", highlight=False, soft_wrap=True)
    raise typer.Exit(code)


@contextmanager
def cli_errors() -> Iterator[None]:
    """Print domain errors as one clear line and exit non-zero, instead of a traceback."""
    from service.localdb import ClusterError

    try:
        yield
    except DomainError as exc:
        fail(exc.message, 2 if exc.status < 500 else 3)
    except ClusterError as exc:
        fail(str(exc), 3)


@contextmanager
def cli_connection() -> Iterator[psycopg.Connection]:
    """A database connection for a CLI command, with domain errors reported cleanly."""
    with cli_errors(), connect(Settings()) as conn:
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


M = TypeVar("M", bound=BaseModel)


def json_model(model: type[M], text: str | None, option: str) -> M | None:
    """An option's JSON text as `model` (None when not given); a clear error and exit 2."""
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
