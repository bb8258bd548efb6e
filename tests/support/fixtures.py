"""The pytest fixtures every test module may use (tests/conftest.py registers them): the
app's `client` on the session's database, and `db`, a connection whose work is committed
when the test ends (the `conn` fixture of conftest rolls back instead)."""

from __future__ import annotations

from collections.abc import Iterator

import psycopg
import pytest
from fastapi.testclient import TestClient

from service.app import create_app
from service.settings import Settings


@pytest.fixture(scope="module")
def client(settings: Settings) -> Iterator[TestClient]:
    """The service's app on the session's database, one per test module."""
    with TestClient(create_app(settings)) as c:
        yield c


@pytest.fixture
def db(database_url: str) -> Iterator[psycopg.Connection]:
    """A connection to the session's database, committed at the end (psycopg's `connect`)."""
    with psycopg.connect(database_url) as c:
        yield c
