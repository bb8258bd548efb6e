"""`iia reproduce ut2004`: the dissertation's chapter 6 experiment on a loaded UT2004 map."""

from __future__ import annotations

import typer

from service.cli.common import cli_connection, print_json

reproduce_app = typer.Typer(help="Reproduce the dissertation's experiments on loaded terrains.")


@reproduce_app.command("ut2004")
def ut2004_command(
    terrain: str = typer.Option(..., "--terrain", help="A loaded UT2004 map (unit 0.01905 m)."),
    pairs: int = typer.Option(8, "--pairs", min=1, max=50, help="Start-destination pairs."),
    seeds: int = typer.Option(20, "--seeds", min=1, max=100, help="IIA* routes per pair."),
    seed: int = typer.Option(0, "--seed", min=0, help="Draws the pairs and the IIA* seeds."),
    min_distance: float | None = typer.Option(
        None,
        "--min-distance",
        min=0,
        help="Shortest start-destination distance (uu); default 5000, or half the map's span"
        " on smaller maps.",
    ),
    max_distance: float = typer.Option(
        15000.0,
        "--max-distance",
        min=0,
        help="Longest start-destination distance (uu); clipped to the map.",
    ),
    prefix: str = typer.Option(
        "", "--category-prefix", help="Prefix of the run categories (IIA, BOT) and pair names."
    ),
    no_candidate: str = typer.Option(
        "widen", "--no-candidate", help="widen (the dissertation's listing) or final."
    ),
    td_check: str = typer.Option(
        "distance",
        "--td-check",
        help="distance (the listing's checkDestination: within TD is in view) or sight"
        " (within TD and a clear sight line, the service's default).",
    ),
    yaw_rate: float | None = typer.Option(
        None,
        "--yaw-rate",
        min=1,
        max=100000,
        help="The bot's yaw rate (deg/s); default: the pawn's 20000 rotation units/s (109.9).",
    ),
    locomotion: str = typer.Option(
        "ut2004",
        "--locomotion",
        help="ut2004 (the engine's physics and Pogamut's path following) or constant (a"
        " constant 440 uu/s along the polyline, the earlier follower).",
    ),
    starts: str = typer.Option(
        "perimeter",
        "--starts",
        help="perimeter (the dissertation's: starts near the map's outer boundary, Appendix"
        " D.1) or uniform (any navpoint).",
    ),
    discard: bool = typer.Option(False, "--discard", help="Delete the runs afterwards."),
    as_json: bool = typer.Option(False, "--json", help="Print JSON."),
) -> None:
    """Pick pairs, plan IIA* (tuned parameters) and A*, follow them with the UT2004 bot and
    print the published and the reproduced shares inside the published bands."""
    from service.reproduce import BOT_YAW_RATE_DEG_S, ReproduceOptions, reproduce_ut2004
    from service.reproduce_report import report_lines

    opts = ReproduceOptions(
        pairs=pairs,
        seeds=seeds,
        seed=seed,
        min_distance=min_distance,
        max_distance=max_distance,
        category_prefix=prefix,
        no_candidate=no_candidate,
        td_check=td_check,
        yaw_rate_deg_s=BOT_YAW_RATE_DEG_S if yaw_rate is None else yaw_rate,
        keep=not discard,
        locomotion=locomotion,
        starts=starts,
    )
    with cli_connection() as conn:
        result = reproduce_ut2004(conn, terrain, opts)
    if as_json:
        print_json(result)
        return
    for line in report_lines(result):
        typer.echo(line)


def register(root: typer.Typer) -> None:
    root.add_typer(reproduce_app, name="reproduce")
