"""The `iia` console script: one Typer app, one module per command group."""

from __future__ import annotations

import typer

from service.cli import (
    build,
    calibrate,
    db,
    demo,
    fit,
    load,
    observations,
    route,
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
    terrain,
    load,
    build,
    route,
    serve,
    observations,
    stats_cmd,
    up,
    demo,
    calibrate,
    fit,
):
    module.register(app)

if __name__ == "__main__":
    app()
