"""`iia serve`: run the HTTP service (uvicorn on the `create_app` factory, 1..N workers)."""

from __future__ import annotations

import typer

MAX_WORKERS = 64


def serve(
    host: str | None = typer.Option(None, "--host", help="Bind address (default: IIA_HOST)."),
    port: int | None = typer.Option(None, "--port", help="Port (default: IIA_PORT)."),
    workers: int = typer.Option(
        1,
        "--workers",
        min=1,
        max=MAX_WORKERS,
        help="Worker processes sharing the port (uvicorn's supervisor restarts a dead one);"
        " each builds its own app and pool from the IIA_* environment, state lives only in"
        " the database. About one per core.",
    ),
) -> None:
    """Serve the API; OpenAPI docs at /docs."""
    import uvicorn

    from service.settings import Settings

    settings = Settings()
    host, port = host or settings.host, port or settings.port
    if workers == 1:
        from service.app import create_app

        uvicorn.run(create_app(settings), host=host, port=port)
    else:
        # Several workers need an import string; each process calls the factory itself.
        uvicorn.run("service.app:create_app", factory=True, workers=workers, host=host, port=port)


def register(root: typer.Typer) -> None:
    root.command("serve")(serve)
