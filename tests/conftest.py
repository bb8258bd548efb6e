"""Test fixtures: a disposable, migrated database per test session (per xdist worker,
`tests.support.database.fresh_database`), its settings and connections, and the shared
fixtures of tests/support/fixtures.py (`client`, `db`)."""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import psycopg
import pytest

from service.settings import Settings
from tests.support.database import fresh_database
from tests.support.fixtures import client, db

__all__ = ["client", "db", "fresh_database"]  # the shared fixtures, registered here

# Tests read only the repository: the demo data in data/, the dissertation's tables in
# tests/fixtures/dissertation/ (tests/fixtures/README.md). tests/open_guard.py fails the
# session when a test opens anything beside the repository.
pytest_plugins = ["tests.open_guard"]
ROOT = Path(__file__).resolve().parent.parent
DATA = ROOT / "data"
DISSERTATION = ROOT / "tests" / "fixtures" / "dissertation"


@pytest.fixture(scope="session")
def database_url() -> Iterator[str]:
    """URL of a fresh database with the current schema; dropped after the session."""
    with fresh_database() as url:
        yield url


@pytest.fixture(scope="session")
def settings(database_url: str) -> Settings:
    """Settings pointing at the disposable database (as IIA_DATABASE_URL would)."""
    return Settings(database_url=database_url)  # type: ignore[arg-type]


@pytest.fixture(scope="session", autouse=True)
def _env_database_url(database_url: str) -> Iterator[None]:
    """Every command run by a test (CLI, app) sees the disposable database."""
    old = os.environ.get("IIA_DATABASE_URL")
    os.environ["IIA_DATABASE_URL"] = database_url
    yield
    if old is None:
        os.environ.pop("IIA_DATABASE_URL", None)
    else:
        os.environ["IIA_DATABASE_URL"] = old


@pytest.fixture
def conn(database_url: str) -> Iterator[psycopg.Connection]:
    """A connection to the disposable database (autocommit off; rolled back at the end)."""
    with psycopg.connect(database_url) as c:
        yield c
        c.rollback()
