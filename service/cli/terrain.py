"""`iia terrain list|show`."""

from __future__ import annotations

import typer

from service.cli.common import cli_connection, print_columns, print_json

app = typer.Typer(help="Inspect the stored terrains.")


@app.command("list")
def list_cmd(as_json: bool = typer.Option(False, "--json", help="Print JSON.")) -> None:
    """List the terrains with their counts."""
    from service.terrains import list_terrains

    with cli_connection() as conn:
        rows = list_terrains(conn)
    if as_json:
        print_json(rows)
        return
    header = ("name", "srid", "unit_m", "navpoints", "reachspecs", "obstacles", "configs")
    body = [
        (r["name"], str(r["srid"]), f"{r['unit_m']:g}", str(r["navpoints"]),
         str(r["reachspecs"]), str(r["obstacles"]), str(r["route_configs"]))
        for r in rows
    ]  # fmt: skip
    print_columns(header, body)


@app.command()
def show(name: str, as_json: bool = typer.Option(False, "--json", help="Print JSON.")) -> None:
    """Counts, extent, units and connected components of one terrain."""
    from service.terrains import terrain_info

    with cli_connection() as conn:
        info = terrain_info(conn, name)
    if as_json:
        print_json(info)
        return
    for key, value in info.items():
        typer.echo(f"{key:>18}: {value}")


def register(root: typer.Typer) -> None:
    root.add_typer(app, name="terrain")
