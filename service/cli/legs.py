"""`iia legs`: cut long walks into legs, each a run of its own (service/legs.py)."""

from __future__ import annotations

import typer

from service.cli.common import cli_connection, print_json


def legs_command(
    terrain: str = typer.Option(..., "--terrain", help="The walks' terrain."),
    from_category: str = typer.Option(..., "--from-category", help="Category of the walks."),
    category: str = typer.Option(..., "--category", help="Category of the legs."),
    leg_m: float = typer.Option(400.0, "--leg-m", min=1, help="Walked metres per leg."),
    min_step_m: float = typer.Option(
        5.0, "--min-step-m", min=0, help="Moves shorter than this do not count as walked."
    ),
    min_sl_m: float = typer.Option(
        50.0, "--min-sl-m", min=0, help="Skip legs whose straight line is shorter."
    ),
    snap_m: float = typer.Option(
        30.0, "--snap-m", min=0, help="Route configurations only within this snap distance."
    ),
    replace: bool = typer.Option(False, "--replace", help="Cut walks cut before again."),
    as_json: bool = typer.Option(False, "--json", help="Print JSON."),
) -> None:
    """Cut every walk of a category into legs of about --leg-m metres (docs/calibration.md)."""
    from service.legs import LegOptions, cut_legs

    opts = LegOptions(leg_m=leg_m, min_step_m=min_step_m, min_sl_m=min_sl_m, snap_m=snap_m)
    with cli_connection() as conn:
        report = cut_legs(conn, terrain, from_category, category, opts, replace=replace)
        conn.commit()
    if as_json:
        print_json(report.as_dict())
        return
    typer.echo(
        f"{report.legs} legs of {report.walks} walk(s) stored as category {category!r}"
        f" ({report.configs} route configurations; {report.skipped_loops} loops skipped)"
    )


def register(root: typer.Typer) -> None:
    root.command("legs")(legs_command)
