"""The `iia` console script: one Typer app, one module per command group."""

from __future__ import annotations

import os

import typer

# pydantic looks for plugins in every installed distribution's entry points the first time
# it builds a model (typer converts parameters with pydantic): 30-50 ms of each call. The
# project uses no pydantic plugin; set the variable to load some anyway.
os.environ.setdefault("PYDANTIC_DISABLE_PLUGINS", "__all__")

from service.cli import (
    build,
    calibrate,
    db,
    demo,
    fit,
    legs,
    load,
    measure_cmd,
    observations,
    reproduce,
    route,
    runs,
    serve,
    stats_cmd,
    terrain,
    up,
)

app = typer.Typer(
    help="Route realism service: IIA* routes and realism metrics on PostGIS + pgRouting.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
)
app.add_typer(db.app, name="db")
app.command("migrate")(db.migrate_command)
# `load` before `observations`: the latter adds `iia load observations` to the load group.
for module in (
    terrain, load, build, route, runs, serve, observations, legs, stats_cmd, up, demo,
    calibrate, measure_cmd, reproduce, fit,
):  # fmt: skip
    module.register(app)

if __name__ == "__main__":
    app()
