"""`iia demo`: the dissertation's experiment on the Altona terrain beside the realistic
walker and real GPS walks, with progress bars."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import typer

from service.cli.common import batch_connection, err_console

if TYPE_CHECKING:
    from rich.progress import TaskID


def demo(
    out: Path = typer.Option(Path("demo-report"), "--out", help="Report directory."),
    seeds: int = typer.Option(
        10, "--seeds", min=0, max=1000, help="Runs of the realistic profile per configuration."
    ),
    dissertation_seeds: int = typer.Option(
        3,
        "--dissertation-seeds",
        min=0,
        max=1000,
        help="Runs of the dissertation's IIA* per configuration (about 2 s of planning each).",
    ),
    profile: str = typer.Option(
        "realistic-walker",
        "--profile",
        help="The realistic profile (installed from data/profiles).",
    ),
    walks: bool = typer.Option(
        True, "--walks/--no-walks", help="Compare with the shipped GPS walks (data/gpx)."
    ),
    base_seed: int = typer.Option(2013, "--seed", min=0, help="First seed; seeds are consecutive."),
    configs: int | None = typer.Option(
        None, "--configs", min=1, help="Use only the first N route configurations."
    ),
    terrain: str = typer.Option("demo-altona", "--terrain", help="Name of the demo's terrain."),
    humans: Path | None = typer.Option(
        None, "--humans", help="Manifest CSV of human observation logs to load and compare."
    ),
    goal_weight: float = typer.Option(
        0.0, "--goal-weight", min=0, max=1, help="Of the dissertation's IIA* (its default 0)."
    ),
    td: float | None = typer.Option(None, "--td", min=0, help="Of the dissertation's IIA*."),
    workers: int = typer.Option(2, "--workers", min=1, max=16, help="Parallel connections."),
) -> None:
    """A*, the dissertation's IIA* and the realistic profile on every route configuration of
    Altona: plan, follow, measure, assess, report, and compare with real GPS walks."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeElapsedColumn

    from service.demo import DemoOptions, run_demo
    from service.planner.params import IIAParams

    opts = DemoOptions(
        out=out,
        terrain=terrain,
        seeds=seeds,
        dissertation_seeds=dissertation_seeds,
        profile=profile,
        walks=walks,
        base_seed=base_seed,
        configs=configs,
        params=IIAParams(goal_weight=goal_weight, td=td, patience_mode="off"),
        humans=humans,
        workers=workers,
    )
    with Progress(
        "[progress.description]{task.description}",
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        console=err_console(),
    ) as bar:
        tasks: dict[str, TaskID] = {}

        def progress(stage: str, done: int, total: int) -> None:
            if stage not in tasks:
                tasks[stage] = bar.add_task(f"plan + follow {stage}", total=total)
            bar.update(tasks[stage], completed=done)

        with batch_connection() as conn:
            err_console().print(f"loading terrain {terrain!r} (Altona, OpenStreetMap)…")
            result = run_demo(conn, opts, progress)
    err_console().print(
        f"{sum(result.runs.values())} runs on {len(result.configs)} route configurations; "
        f"report: {out}/report.md, summary: {result.summary}"
    )
    err_console().print("seconds: " + ", ".join(f"{k} {v:.1f}" for k, v in result.seconds.items()))
    typer.echo(result.summary.read_text())


def register(root: typer.Typer) -> None:
    root.command("demo")(demo)
