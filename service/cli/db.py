"""`iia db start|stop|url|status` and `iia migrate`."""

from __future__ import annotations

from typing import TYPE_CHECKING

import typer

from service.cli.common import cli_errors, err_console

if TYPE_CHECKING:
    from service.localdb import LocalCluster

app = typer.Typer(help="The project-owned local PostgreSQL + PostGIS + pgRouting cluster.")


def _database_url() -> str:
    from service.settings import Settings

    return Settings().resolved_database_url()


def _cluster() -> LocalCluster:
    from service.localdb import LocalCluster
    from service.settings import Settings

    return LocalCluster(Settings().state_dir)


@app.command()
def start(
    replica: bool = typer.Option(
        False,
        "--replica",
        help="Also start a streaming hot standby of it (made once with pg_basebackup -R, on"
        " its own port) and print the IIA_READ_DATABASE_URLS line that sends reads to it.",
    ),
) -> None:
    """Install what is missing, initialise the cluster once, start it, create the database."""
    with cli_errors():
        cluster = _cluster()
        url = cluster.start()
    err_console().print(f"local database running: {_redact(url)}")
    if replica:
        from service.localreplica import LocalReplica

        with cli_errors():
            standby = LocalReplica(cluster)
            replica_url = standby.start()
        err_console().print(f"read replica running: {_redact(replica_url)} ({standby.pgdata})")
        typer.echo(f"IIA_READ_DATABASE_URLS={replica_url}")


@app.command()
def stop() -> None:
    """Stop the local cluster and its read replica, if any (their data is kept)."""
    from service.localreplica import LocalReplica

    with cli_errors():
        cluster = _cluster()
        standby = LocalReplica(cluster)
        if standby.exists() and standby.stop():
            err_console().print("replica stopped")
        was = cluster.stop()
    err_console().print("stopped" if was else "not running")


@app.command()
def url() -> None:
    """Print the connection URL every command uses (IIA_DATABASE_URL, else the local cluster)."""
    with cli_errors():
        typer.echo(_database_url())


@app.command()
def status() -> None:
    """Say whether the local cluster runs, and its read replica if there is one."""
    from service.localreplica import LocalReplica

    with cli_errors():
        cluster = _cluster()
        typer.echo("running" if cluster.running() else "stopped")
        standby = LocalReplica(cluster)
        if standby.exists():
            if not standby.running():
                typer.echo(f"replica: stopped (port {standby.port()})")
            else:
                lag = standby.lag_bytes()
                behind = "unknown" if lag is None else f"{lag} bytes"
                typer.echo(f"replica: running on port {standby.port()}, replay behind: {behind}")


def _redact(url: str) -> str:
    import re

    return re.sub(r"://([^:/@]+):[^@]*@", r"://\1:***@", url)


def migrate_command() -> None:
    """Bring the database to the current schema version (a no-op when it is current)."""
    from service.migrate import migrate

    with cli_errors():
        report = migrate(_database_url())
    if report.applied:
        err_console().print(
            f"applied {len(report.applied)} migration(s): {', '.join(report.applied)}"
        )
    if report.sql_reapplied:
        err_console().print("views and functions in sql/ (re)applied")
    if not report.changed:
        err_console().print("database is current; nothing to do")


@app.command("create-readonly-role")
def create_readonly_role_command(
    role: str = typer.Argument("iia_reader", help="Name of the role."),
    password: str = typer.Option(
        ..., prompt=True, hide_input=True, envvar="IIA_READONLY_PASSWORD", help="Its password."
    ),
) -> None:
    """Create a role that can only read (for a GET-only service: IIA_DATABASE_URL with it)."""
    from service.db import connect
    from service.roles import create_readonly_role

    with cli_errors(), connect() as conn:
        create_readonly_role(conn, role, password)
    err_console().print(f"read-only role {role!r} ready")
