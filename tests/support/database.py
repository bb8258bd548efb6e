"""The one "fresh migrated database" of tests and benchmarks: a database with a random
name on the test server (IIA_TEST_ADMIN_URL, else the project's local cluster, started on
demand), migrated unless told otherwise, dropped afterwards: never a developer's data."""

from __future__ import annotations

import os
import uuid
from collections.abc import Callable, Iterator
from contextlib import contextmanager

import psycopg
from psycopg import sql
from psycopg.conninfo import make_conninfo


def admin_url() -> str:
    """A URL of the test server's `postgres` database, with a role that may create databases."""
    if url := os.environ.get("IIA_TEST_ADMIN_URL"):
        return url
    from service.localdb import LocalCluster
    from service.settings import Settings

    cluster = LocalCluster(Settings().state_dir)
    cluster.start()
    return cluster.url("postgres")


@contextmanager
def fresh_database(
    prefix: str = "iia_test",
    *,
    migrated: bool = True,
    prepare: Callable[[str], object] | None = None,
) -> Iterator[str]:
    """The URL of a new database `<prefix>_<random>`, migrated (unless `migrated` is False)
    or given to `prepare` instead (e.g. to build an older schema); dropped on exit."""
    from service.migrate import migrate

    admin = admin_url()
    name = f"{prefix}_{uuid.uuid4().hex[:12]}"
    with psycopg.connect(admin, autocommit=True) as conn:
        conn.execute(sql.SQL("CREATE DATABASE {}").format(sql.Identifier(name)))
    url = make_conninfo(admin, dbname=name)
    try:
        if prepare is not None:
            prepare(url)
        elif migrated:
            migrate(url)
        yield url
    finally:
        with psycopg.connect(admin, autocommit=True) as conn:
            conn.execute(
                sql.SQL("DROP DATABASE IF EXISTS {} WITH (FORCE)").format(sql.Identifier(name))
            )
