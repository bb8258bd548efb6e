"""`iia run delete`: remove stored runs."""

from __future__ import annotations

import typer

from service.cli.common import cli_connection, print_json

app = typer.Typer(help="Manage stored runs.", no_args_is_help=True)


@app.command("delete")
def delete_cmd(
    run_ids: list[int] = typer.Argument(..., help="Ids of the runs to delete.", min=1),
    as_json: bool = typer.Option(False, "--json", help="Print the counts as JSON."),
) -> None:
    """Delete runs with their observations, segments and metrics, all in one transaction
    (nothing is deleted when an id is not a run)."""
    from service.runs import delete_runs

    with cli_connection() as conn:
        counts = delete_runs(conn, run_ids)
    if as_json:
        print_json({"run_ids": sorted(set(run_ids)), "deleted": counts})
        return
    ids = " ".join(map(str, sorted(set(run_ids))))
    typer.echo(
        f"deleted run(s) {ids}: {counts['observations']} observations, "
        f"{counts['segments']} segments, {counts['metrics']} metric rows"
    )


def register(root: typer.Typer) -> None:
    root.add_typer(app, name="run")
