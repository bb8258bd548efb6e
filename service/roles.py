"""A read-only database role for a service that only answers GET requests.

The role may connect, read every table and view of the `iia`, `iia_api` and `iia_meta`
schemas (also tables created later by migrations: default privileges; `iia migrate` gives its
grants on the recreated `iia_api` again), run the functions, and nothing else; its transactions are read-only by default. Writes through it fail with 403
(`forbidden`), never with a database message.
"""

from __future__ import annotations

import psycopg
from psycopg import sql

from service.db import atomic

SCHEMAS = ("iia", "iia_api", "iia_meta")


def readonly_role_sql(role: str, password: str, database: str) -> list[sql.Composed]:
    """The statements that create (or refresh the grants of) `role`; identifiers quoted."""
    r, db = sql.Identifier(role), sql.Identifier(database)
    out = [
        sql.SQL(
            "DO $do$ BEGIN IF NOT EXISTS (SELECT FROM pg_roles WHERE rolname = {name}) THEN"
            " CREATE ROLE {r} LOGIN; END IF; END $do$"
        ).format(name=sql.Literal(role), r=r),
        sql.SQL("ALTER ROLE {} LOGIN NOSUPERUSER NOCREATEDB NOCREATEROLE PASSWORD {}").format(
            r, sql.Literal(password)
        ),
        sql.SQL("ALTER ROLE {} SET default_transaction_read_only = on").format(r),
        sql.SQL("GRANT CONNECT ON DATABASE {} TO {}").format(db, r),
    ]
    for schema in map(sql.Identifier, SCHEMAS):
        out += [
            sql.SQL("GRANT USAGE ON SCHEMA {} TO {}").format(schema, r),
            sql.SQL("GRANT SELECT ON ALL TABLES IN SCHEMA {} TO {}").format(schema, r),
            sql.SQL("GRANT EXECUTE ON ALL FUNCTIONS IN SCHEMA {} TO {}").format(schema, r),
            sql.SQL("ALTER DEFAULT PRIVILEGES IN SCHEMA {} GRANT SELECT ON TABLES TO {}").format(
                schema, r
            ),
        ]
    return out


def create_readonly_role(conn: psycopg.Connection, role: str, password: str) -> None:
    """Create `role` (or refresh its grants) in the connection's database, all or nothing."""
    database = conn.info.dbname
    with atomic(conn):
        for statement in readonly_role_sql(role, password, database):
            conn.execute(statement)
