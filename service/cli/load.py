"""`iia load navgraph|navmesh|configs`: terrains and route configurations from files.

`app` is the module-level Typer of the `load` group; other modules may add commands to it
(e.g. `iia load observations`).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from service.cli.common import cli_connection, print_json

if TYPE_CHECKING:
    from loaders.bulk import LoadReport

app = typer.Typer(help="Load terrains and route configurations from files.", no_args_is_help=True)

TERRAIN = typer.Option(..., "--terrain", help="Name of the terrain to create or load into.")
REPLACE = typer.Option(False, "--replace", help="Replace what exists already.")
AS_JSON = typer.Option(False, "--json", help="Print the load report as JSON.")


def print_report(report: LoadReport, as_json: bool) -> None:
    """The report as JSON, or as a few readable lines."""
    if as_json:
        print_json(report.as_dict())
        return
    counts = ", ".join(f"{v} {k}" for k, v in report.counts.items())
    typer.echo(f"terrain {report.terrain!r}: {counts}")
    dropped = {k: v for k, v in report.dropped.items() if v}
    if dropped:
        typer.echo("dropped: " + ", ".join(f"{v} {k}" for k, v in dropped.items()))
    for message in report.messages:
        typer.echo(message)


@app.command("navgraph")
def navgraph_cmd(
    file: Annotated[
        Path,
        typer.Argument(
            help="JSON dump, CSV directory or NAME.navpoints.csv, Overpass JSON or .osm.pbf."
        ),
    ],
    terrain: str = TERRAIN,
    fmt: str | None = typer.Option(
        None, "--format", help="json, csv, overpass, pbf or osm; default: from the file name."
    ),
    replace: bool = REPLACE,
    all_components: bool = typer.Option(
        False, "--all-components", help="OSM: keep every connected component, not the largest."
    ),
    as_json: bool = AS_JSON,
) -> None:
    """Create terrain TERRAIN from a navigation graph (docs/navgraph-format.md) or OSM data."""
    from loaders.navgraph import detect_format, load_navgraph
    from loaders.osm import load_osm

    with cli_connection() as conn:
        kind = detect_format(file, fmt)
        if kind in ("overpass", "pbf"):
            report = load_osm(conn, terrain, file, replace=replace, all_components=all_components)
        else:
            report = load_navgraph(conn, terrain, file, fmt=kind, replace=replace)
    print_report(report, as_json)


@app.command("configs")
def configs_cmd(
    file: Annotated[
        Path,
        typer.Argument(
            help="CSV: name,start,destination (navpoint ids) or name,start_x,start_y,dest_x,dest_y."
        ),
    ],
    terrain: str = TERRAIN,
    replace: bool = REPLACE,
    max_snap_distance: float | None = typer.Option(
        None,
        "--max-snap-distance",
        min=0,
        help="Coordinates: largest snap to a navpoint, terrain units (default: 10 % of the"
        " terrain's extent diagonal, at least 100 m).",
    ),
    as_json: bool = AS_JSON,
) -> None:
    """Load named route configurations (start/destination pairs) into terrain TERRAIN."""
    from loaders.configs import load_configs

    with cli_connection() as conn:
        report = load_configs(
            conn, terrain, file, replace=replace, max_snap_distance=max_snap_distance
        )
    print_report(report, as_json)


@app.command("navmesh")
def navmesh_cmd(
    file: Annotated[Path, typer.Argument(help="Pogamut .navmesh or OBJ polygon mesh.")],
    terrain: str = TERRAIN,
    fmt: str | None = typer.Option(
        None, "--format", help="pogamut, obj or recast; default: from the file name."
    ),
    unit_m: float = typer.Option(
        0.01905, "--unit-m", help="Metres per file unit (UT2004: 0.01905)."
    ),
    up: str | None = typer.Option(
        None, "--up", help="The file's up axis, y or z (default: Pogamut z, OBJ y)."
    ),
    tolerance: float | None = typer.Option(
        None,
        "--tolerance",
        help="Join polygons closer than this (file units; default 1e-5 of the extent).",
    ),
    links: Path | None = typer.Option(
        None,
        "--links",
        help="CSV of off-mesh links: from_x,from_y,from_z,to_x,to_y,to_z[,two_way].",
    ),
    jump_gap: float | None = typer.Option(
        None, "--jump-gap", help="Generate links between components across gaps up to this wide."
    ),
    max_drop: float = typer.Option(
        0.0, "--max-drop", help="Largest height difference of a generated link."
    ),
    max_climb: float = typer.Option(
        0.0,
        "--max-climb",
        help="A generated link rising at most this much is two-way (else a drop).",
    ),
    sight_gap: float = typer.Option(
        0.0,
        "--sight-gap",
        help="Unwalkable space narrower than this does not block sight lines (file units;"
        " default 0: all of it does).",
    ),
    largest: bool = typer.Option(
        False,
        "--largest-component",
        help="Keep navpoints only on the largest strongly connected component (drops one-way).",
    ),
    replace: bool = REPLACE,
    as_json: bool = AS_JSON,
) -> None:
    """Create terrain TERRAIN from a navigation mesh (docs/navmesh.md)."""
    from loaders.navmesh import NavmeshOptions, load_navmesh

    with cli_connection() as conn:
        options = NavmeshOptions(
            fmt=fmt, unit_m=unit_m, up=up, tolerance=tolerance, links=links,
            jump_gap=jump_gap, max_drop=max_drop, max_climb=max_climb, largest_only=largest,
            sight_gap=sight_gap,
        )  # fmt: skip
        report = load_navmesh(conn, terrain, file, options, replace=replace)
    print_report(report, as_json)


def register(root: typer.Typer) -> None:
    root.add_typer(app, name="load")
