"""Forward-only schema migrations (`migrations/NNNN_name.sql`) and re-runnable SQL (`sql/*.sql`).

Each migration runs once, in its own transaction, and is recorded in
`iia_meta.schema_migration` with its checksum; an applied migration whose file changed is an
error. The files in `sql/` (views and functions) and the SQL generated from the metric
catalogue (`service.metric_sql`) are applied in name order after the migrations whenever any
of them changed, so a second `iia migrate` changes nothing. They define everything in one
schema, `API_SCHEMA`, which is dropped and created again whole before they run: no file needs
to drop what an earlier version defined. A role that may use the schema `iia` may use the new
`API_SCHEMA` too (its grants are given again after the schema is recreated).
"""

from __future__ import annotations

import hashlib
import re
from dataclasses import dataclass, field
from pathlib import Path

import psycopg
from psycopg import sql

from service.metric_sql import generated_sql
from service.resources import shipped

MIGRATIONS_DIR = shipped("migrations")
SQL_DIR = shipped("sql")
_NAME = re.compile(r"^(\d{4})_[a-z0-9_]+\.sql$")
# Any constant works; it keeps two concurrent `iia migrate` runs from interleaving.
_LOCK_KEY = 0x11A_2013
#: The schema of the re-runnable views and functions.
API_SCHEMA = "iia_api"

META = """
CREATE SCHEMA IF NOT EXISTS iia_meta;
CREATE TABLE IF NOT EXISTS iia_meta.schema_migration (
    version    integer PRIMARY KEY,
    name       text NOT NULL,
    checksum   text NOT NULL,
    applied_at timestamptz NOT NULL DEFAULT now()
);
CREATE TABLE IF NOT EXISTS iia_meta.sql_file (
    name       text PRIMARY KEY,
    checksum   text NOT NULL,
    applied_at timestamptz NOT NULL DEFAULT now()
);
"""


class MigrationError(RuntimeError):
    """The database's recorded history disagrees with the files."""


@dataclass
class MigrationReport:
    applied: list[str] = field(default_factory=list)
    sql_reapplied: bool = False

    @property
    def changed(self) -> bool:
        return bool(self.applied) or self.sql_reapplied


def _checksum(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def migration_files() -> list[tuple[int, Path]]:
    files = []
    for path in sorted(MIGRATIONS_DIR.glob("*.sql")):
        m = _NAME.match(path.name)
        if not m:
            raise MigrationError(f"{path}: migration files are named NNNN_name.sql")
        files.append((int(m.group(1)), path))
    versions = [v for v, _ in files]
    if len(set(versions)) != len(versions):
        raise MigrationError("two migration files share a version number")
    return files


def sql_files() -> list[Path]:
    return sorted(SQL_DIR.glob("*.sql"))


def sql_sources() -> list[tuple[str, str]]:
    """(name, text) of the re-runnable SQL in the order it is applied: the files of `sql/` and
    the generated parts, by name."""
    sources = [(p.name, p.read_text()) for p in sql_files()]
    sources += list(generated_sql().items())
    return sorted(sources)


def current_version(conn: psycopg.Connection) -> int:
    row = conn.execute("SELECT coalesce(max(version), 0) FROM iia_meta.schema_migration").fetchone()
    return int(row[0]) if row else 0


def latest_version() -> int:
    """The schema version this code needs: its newest migration's."""
    files = migration_files()
    return files[-1][0] if files else 0


def schema_problem(conn: psycopg.Connection) -> str | None:
    """Why the database's schema is not the one this code needs (never migrated, an older
    version, or the views and functions of `API_SCHEMA` gone), or None when it is. A schema
    newer than the code's is no problem here: migrations only add."""
    row = conn.execute(
        "SELECT to_regclass('iia_meta.schema_migration') IS NOT NULL,"
        " to_regnamespace(%s) IS NOT NULL",
        (API_SCHEMA,),
    ).fetchone()
    if row is None or not row[0]:
        return "the database is not migrated: run `iia migrate`"
    have, need = current_version(conn), latest_version()
    if have < need:
        return (
            f"the database is at schema version {have} and this version of the service needs"
            f" {need}: run `iia migrate`"
        )
    if not row[1]:
        return f"the schema {API_SCHEMA} (the views and functions) is missing: run `iia migrate`"
    return None


def migrate(url: str) -> MigrationReport:
    """Bring the database at `url` to the current schema version."""
    report = MigrationReport()
    with psycopg.connect(url, autocommit=True) as conn:
        conn.execute("SELECT pg_advisory_lock(%s)", (_LOCK_KEY,))
        try:
            conn.execute("SET client_min_messages = warning")
            conn.execute(META)
            applied = {
                int(v): (n, c)
                for v, n, c in conn.execute(
                    "SELECT version, name, checksum FROM iia_meta.schema_migration"
                ).fetchall()
            }
            for version, path in migration_files():
                checksum = _checksum(path)
                if version in applied:
                    if applied[version][1] != checksum:
                        raise MigrationError(
                            f"{path.name} was changed after it was applied; migrations are "
                            "forward-only: add a new one"
                        )
                    continue
                with conn.transaction():
                    conn.execute(path.read_text())  # a project file, not user text
                    conn.execute(
                        "INSERT INTO iia_meta.schema_migration (version, name, checksum)"
                        " VALUES (%s, %s, %s)",
                        (version, path.name, checksum),
                    )
                report.applied.append(path.name)
            report.sql_reapplied = _apply_sql(conn, force=bool(report.applied))
        finally:
            conn.execute("SELECT pg_advisory_unlock(%s)", (_LOCK_KEY,))
    return report


def _apply_sql(conn: psycopg.Connection, force: bool) -> bool:
    sources = sql_sources()
    wanted = {name: hashlib.sha256(text.encode()).hexdigest() for name, text in sources}
    have: dict[str, str] = dict(
        conn.execute("SELECT name, checksum FROM iia_meta.sql_file").fetchall()
    )
    present = conn.execute("SELECT to_regnamespace(%s) IS NOT NULL", (API_SCHEMA,)).fetchone()
    if not force and wanted == have and present is not None and present[0]:
        return False
    schema = sql.Identifier(API_SCHEMA)
    with conn.transaction():
        _refuse_outside_dependents(conn)
        conn.execute(sql.SQL("DROP SCHEMA IF EXISTS {} CASCADE").format(schema))
        conn.execute(sql.SQL("CREATE SCHEMA {}").format(schema))
        for _, text in sources:
            conn.execute(text)  # project files and generated SQL, not user text
        _grant_like_iia(conn)
        conn.execute("DELETE FROM iia_meta.sql_file")
        for name, checksum in wanted.items():
            conn.execute(
                "INSERT INTO iia_meta.sql_file (name, checksum) VALUES (%s, %s)", (name, checksum)
            )
    return True


def _grant_like_iia(conn: psycopg.Connection) -> None:
    """Give every role with USAGE on `iia` (the read-only role of service/roles.py, a user's
    own) USAGE on the recreated `API_SCHEMA` and SELECT on its views."""
    roles = conn.execute(
        "SELECT DISTINCT a.grantee, pg_get_userbyid(a.grantee) FROM pg_namespace n,"
        " aclexplode(n.nspacl) a"
        " WHERE n.nspname = 'iia' AND a.privilege_type = 'USAGE' AND a.grantee <> n.nspowner"
    ).fetchall()
    schema = sql.Identifier(API_SCHEMA)
    for oid, role in roles:
        r = sql.SQL("PUBLIC") if oid == 0 else sql.Identifier(role)
        conn.execute(sql.SQL("GRANT USAGE ON SCHEMA {} TO {}").format(schema, r))
        conn.execute(sql.SQL("GRANT SELECT ON ALL TABLES IN SCHEMA {} TO {}").format(schema, r))


# Views (their rewrite rules) outside API_SCHEMA that use a relation, function or type in it.
_OUTSIDE_DEPENDENTS = """
SELECT DISTINCT v.oid::regclass::text
FROM pg_depend d
JOIN pg_rewrite w ON d.classid = 'pg_rewrite'::regclass AND w.oid = d.objid
JOIN pg_class v ON v.oid = w.ev_class
JOIN pg_namespace vn ON vn.oid = v.relnamespace
WHERE vn.nspname <> %(schema)s
  AND (d.refobjid IN (SELECT c.oid FROM pg_class c JOIN pg_namespace n ON n.oid = c.relnamespace
                      WHERE n.nspname = %(schema)s)
       OR d.refobjid IN (SELECT p.oid FROM pg_proc p JOIN pg_namespace n ON n.oid = p.pronamespace
                         WHERE n.nspname = %(schema)s)
       OR d.refobjid IN (SELECT t.oid FROM pg_type t JOIN pg_namespace n ON n.oid = t.typnamespace
                         WHERE n.nspname = %(schema)s))
ORDER BY 1
"""


def _refuse_outside_dependents(conn: psycopg.Connection) -> None:
    """Recreating `API_SCHEMA` would drop a user's own views built on it: name them instead."""
    rows = conn.execute(_OUTSIDE_DEPENDENTS, {"schema": API_SCHEMA}).fetchall()
    if rows:
        names = ", ".join(r[0] for r in rows)
        raise MigrationError(
            f"views outside {API_SCHEMA} use its objects, which `iia migrate` recreates: "
            f"{names}; drop them, migrate, and create them again (or build them on the "
            "tables of the schema iia)"
        )
