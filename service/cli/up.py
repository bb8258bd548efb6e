"""`iia up`: the main job — database, schema, demo terrains, and the service on localhost."""

from __future__ import annotations

import json
import shlex

import typer

from service.cli.common import cli_errors, err_console


def example_request(host: str, port: int) -> str:
    """A curl command that plans a route of the shipped realistic walker on the demo terrain."""
    body = json.dumps({"config": "altona-3", "profile": "realistic-walker", "seed": 3})
    return (
        f"curl -s -X POST http://{host}:{port}/terrains/altona/routes "
        f"-H 'Content-Type: application/json' -d {shlex.quote(body)}"
    )


def up(
    host: str | None = typer.Option(None, "--host", help="Bind address (default: IIA_HOST)."),
    port: int | None = typer.Option(None, "--port", help="Port (default: IIA_PORT)."),
    no_serve: bool = typer.Option(
        False, "--no-serve", help="Set up and load the demo terrains, then exit."
    ),
) -> None:
    """Start the database (unless IIA_DATABASE_URL is set), migrate, load the demo terrains
    (Altona with route configurations; Helsinki with buildings as obstacles), the shipped
    realistic profile and GPS walks, and serve."""
    from service.db import connect
    from service.demo_data import ensure_demo_terrains, ensure_demo_walks, ensure_shipped_profiles
    from service.localdb import LocalCluster
    from service.migrate import migrate
    from service.settings import Settings
    from service.terrains import terrain_info

    settings = Settings()
    with cli_errors():
        if settings.database_url is None:
            LocalCluster(settings.state_dir).start()
        migrate(settings.resolved_database_url())
        with connect(settings) as conn:
            for message in ensure_demo_terrains(conn):
                err_console().print(message, highlight=False)
            for name in ensure_shipped_profiles(conn):
                err_console().print(f"installed parameter profile {name!r} (data/profiles)")
            ensure_demo_walks(conn)
            info = terrain_info(conn, "altona")
    err_console().print(
        f"terrain altona: {info['navpoints']} navpoints, {info['reachspecs']} reachspecs, "
        f"{info['route_configs']} route configurations, {info['components']} component(s), "
        f"EPSG:{info['srid']}",
        highlight=False,
    )
    host = host or settings.host
    port = port or settings.port
    if no_serve:
        return
    err_console().print(
        f"\nservice on http://{host}:{port}  (route viewer; start page: /start; API docs: /docs)"
    )
    err_console().print(
        "try:\n  " + example_request(host, port) + "\n", highlight=False, soft_wrap=True
    )
    import uvicorn

    from service.app import create_app

    uvicorn.run(create_app(settings), host=host, port=port)


def register(root: typer.Typer) -> None:
    root.command("up")(up)
