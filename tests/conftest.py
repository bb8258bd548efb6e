"""Test fixtures: a disposable, migrated database per test session (per xdist worker).

The server is IIA_TEST_ADMIN_URL when set (any PostGIS + pgRouting server, with a role that
may create databases), else the project's local cluster, started on demand. The database is
created fresh with a random name and dropped at the end: never a developer's data.
"""

from __future__ import annotations

import os
import uuid
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import psycopg
import pytest

from service.migrate import migrate
from service.settings import Settings

# Tests read only the repository: the demo data in data/, the dissertation's tables in
# tests/fixtures/dissertation/ (tests/fixtures/README.md). tests/open_guard.py fails the
# session when a test opens anything beside the repository.
pytest_plugins = ["tests.open_guard"]
ROOT = Path(__file__).resolve().parent.parent
DATA = ROOT / "data"
DISSERTATION = ROOT / "tests" / "fixtures" / "dissertation"


def _admin_url() -> str:
    if url := os.environ.get("IIA_TEST_ADMIN_URL"):
        return url
    from service.localdb import LocalCluster

    cluster = LocalCluster(Settings().state_dir)
    cluster.start()
    return cluster.url("postgres")


def _with_db(url: str, dbname: str) -> str:
    from psycopg.conninfo import make_conninfo

    return make_conninfo(url, dbname=dbname)


@contextmanager
def fresh_database(
    prefix: str = "iia_test", prepare: Callable[[str], object] = migrate
) -> Iterator[str]:
    """A new database with a random name on the test server, migrated (or given to
    `prepare`); dropped afterwards."""
    admin = _admin_url()
    name = f"{prefix}_{uuid.uuid4().hex[:12]}"
    with psycopg.connect(admin, autocommit=True) as conn:
        conn.execute(psycopg.sql.SQL("CREATE DATABASE {}").format(psycopg.sql.Identifier(name)))
    url = _with_db(admin, name)
    try:
        prepare(url)
        yield url
    finally:
        with psycopg.connect(admin, autocommit=True) as conn:
            conn.execute(
                psycopg.sql.SQL("DROP DATABASE IF EXISTS {} WITH (FORCE)").format(
                    psycopg.sql.Identifier(name)
                )
            )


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
