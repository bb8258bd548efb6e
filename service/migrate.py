"""Forward-only schema migrations (`migrations/NNNN_name.sql`) and re-runnable SQL (`sql/*.sql`).

Each migration runs once, in its own transaction, and is recorded in
`iia_meta.schema_migration` with its checksum; an applied migration whose file changed is an
error. The files in `sql/` (views and functions) are applied in name order after the
migrations whenever any of them changed, so a second `iia migrate` changes nothing.
"""

from __future__ import annotations

import hashlib
import re
from dataclasses import dataclass, field
from pathlib import Path

import psycopg

from service.resources import shipped

MIGRATIONS_DIR = shipped("migrations")
SQL_DIR = shipped("sql")
_NAME = re.compile(r"^(\d{4})_[a-z0-9_]+\.sql$")
# Any constant works; it keeps two concurrent `iia migrate` runs from interleaving.
_LOCK_KEY = 0x11A_2013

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


def current_version(conn: psycopg.Connection) -> int:
    row = conn.execute("SELECT coalesce(max(version), 0) FROM iia_meta.schema_migration").fetchone()
    return int(row[0]) if row else 0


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
    files = sql_files()
    wanted = {p.name: _checksum(p) for p in files}
    have: dict[str, str] = dict(
        conn.execute("SELECT name, checksum FROM iia_meta.sql_file").fetchall()
    )
    if not force and wanted == have:
        return False
    with conn.transaction():
        for path in files:
            conn.execute(path.read_text())  # a project file, not user text
        conn.execute("DELETE FROM iia_meta.sql_file")
        for name, checksum in wanted.items():
            conn.execute(
                "INSERT INTO iia_meta.sql_file (name, checksum) VALUES (%s, %s)", (name, checksum)
            )
    return True
