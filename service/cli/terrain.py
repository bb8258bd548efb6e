"""`iia terrain list|show|create`."""

from __future__ import annotations

from pathlib import Path

import typer

from service.cli.common import cli_connection, fail, print_columns, print_json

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


@app.command()
def create(
    name: str,
    srid: int | None = typer.Option(None, "--srid", help="EPSG code of a projected CRS (metres)."),
    utm_from: Path | None = typer.Option(
        None, "--utm-from", help="A GPX file: use the UTM zone of its first track point."
    ),
    walk_speed: float = typer.Option(1.4, "--walk-speed", help="Walking speed, m/s."),
    replace: bool = typer.Option(
        False, "--replace", help="Replace a terrain of that name (with all its runs)."
    ),
    description: str | None = typer.Option(None, "--description"),
    as_json: bool = typer.Option(False, "--json", help="Print JSON."),
) -> None:
    """Create an empty, trace-only terrain (no navigation graph) for GPS walks recorded
    elsewhere; load them with `iia load observations` and cut them with `iia legs`."""
    from service.trace_terrains import create_trace_terrain, utm_of_gpx

    if (srid is None) == (utm_from is None):
        fail("give --srid or --utm-from", 2)
    with cli_connection() as conn:
        code = srid if srid is not None else utm_of_gpx(utm_from)  # type: ignore[arg-type]
        out = create_trace_terrain(
            conn, name, code, walk_speed_m_s=walk_speed, description=description, replace=replace
        )
        conn.commit()
    if as_json:
        print_json(out)
        return
    typer.echo(f"created trace-only terrain {name!r} in EPSG:{code}")


def register(root: typer.Typer) -> None:
    root.add_typer(app, name="terrain")
