"""`iia load observations`, `iia export`, `iia follow` and `iia metrics`."""

from __future__ import annotations

import csv
import os
import sys
from pathlib import Path
from typing import TYPE_CHECKING

import typer

from service.cli.common import (
    cli_connection,
    cli_errors,
    err_console,
    fail,
    json_model,
    print_json,
)
from service.metric_catalogue import CCD_JITTER_DEG, HRL_JITTER_DEG, V_MIN

if TYPE_CHECKING:
    from loaders.observations import LoadResult

#: Files larger than this get a progress bar.
PROGRESS_BYTES = 8 << 20
#: Loaded runs listed one by one (id, category, observations) in the text report up to this.
LIST_RUNS = 20


def observations_cmd(
    files: list[Path] = typer.Argument(None, help="CSV, NDJSON or GPX logs."),
    terrain_name: str = typer.Option(..., "--terrain", help="Terrain the runs belong to."),
    category: str = typer.Option(None, "--category", help="Category of the runs (H1, BOT…)."),
    subject: str = typer.Option(None, "--subject", help="Subject of the runs."),
    config: str = typer.Option(None, "--config", help="Route configuration name."),
    source: str = typer.Option("human", "--source", help="human or imported."),
    manifest: Path = typer.Option(
        None, "--manifest", help="CSV: file, category, subject, config, run."
    ),
    run_column: str = typer.Option("run", "--run-column", help="Run key column of a log."),
    jobs_n: int = typer.Option(
        2, "--jobs", min=1, max=64, help="Processes loading a big multi-run CSV log at once."
    ),
    as_json: bool = typer.Option(False, "--json", help="Print the report as JSON."),
) -> None:
    """Load observation logs, each run whole or not at all; a run already stored is skipped."""
    if source not in ("human", "imported"):
        fail("--source must be human or imported")
    from rich.progress import BarColumn, DownloadColumn, Progress, TimeRemainingColumn

    from loaders.observation_files import Job, load_jobs, read_manifest, terrain
    from loaders.observations import RunMeta

    defaults = RunMeta(category or "", subject, config, source)
    jobs: list[Job] = [Job(Path(f), defaults) for f in files or []]
    if manifest is not None:
        jobs += read_manifest(manifest, defaults)
    if not jobs:
        fail("give log files or --manifest")
    total = sum(j.path.stat().st_size for j in jobs if j.path.is_file())
    with cli_connection() as conn:
        t = terrain(conn, terrain_name)
        if total >= PROGRESS_BYTES and sys.stderr.isatty():
            with Progress(
                "[progress.description]{task.description}",
                BarColumn(),
                DownloadColumn(),
                TimeRemainingColumn(),
                console=err_console(),
            ) as bar:
                task = bar.add_task("loading", total=total)
                result = load_jobs(
                    conn,
                    t,
                    jobs,
                    run_column=run_column,
                    on_bytes=lambda n: bar.advance(task, n),
                    workers=jobs_n,
                )
        else:
            result = load_jobs(conn, t, jobs, run_column=run_column, workers=jobs_n)
    _report(result, as_json)
    if result.count("rejected") or result.count("unknown"):
        raise typer.Exit(2)


def _report(result: LoadResult, as_json: bool) -> None:
    if as_json:
        print_json(result.as_dict())
        return
    unknown = result.count("unknown")
    typer.echo(
        f"{result.count('loaded')} run(s) loaded ({result.observations} observations), "
        f"{result.count('duplicate')} already stored, {result.count('rejected')} rejected"
        + (f", {unknown} unknown (the connection was lost at their commit)" if unknown else "")
    )
    loaded = [r for r in result.runs if r.status == "loaded"]
    for r in result.runs:
        if r.status == "loaded":
            if len(loaded) <= LIST_RUNS:
                typer.echo(f"loaded: {r.file} {r.key or ''} = run {r.run_id} ({r.category}, "
                           f"{r.observations} observations)")  # fmt: skip
        elif r.status == "duplicate":
            typer.echo(f"already stored: {r.file} {r.key or ''} = run {r.run_id}")
        elif r.status in ("rejected", "unknown"):
            err_console().print(f"[red]rejected:[/] {r.error}", highlight=False, soft_wrap=True)
        for warning in r.warnings or []:
            err_console().print(f"[yellow]warning:[/] run {r.run_id} ({r.file} {r.key or ''}):"
                              f" {warning}", highlight=False, soft_wrap=True)  # fmt: skip
    if len(loaded) > LIST_RUNS:
        ids = [r.run_id or 0 for r in loaded]
        typer.echo(f"loaded runs {min(ids)}…{max(ids)} (--json lists them one by one)")


def export_cmd(
    run: int = typer.Option(..., "--run", help="Id of the run."),
    fmt: str = typer.Option("csv", "--format", help="csv or ndjson."),
    out: Path = typer.Option(None, "--out", help="File to write; default standard output."),
) -> None:
    """Write a run's observations (timestamp_ms, x, y, z, vx, vy, vz, yaw) as CSV or NDJSON.
    A run without observations writes nothing and exits 1, saying how to get some."""
    from service.export import check_run, observation_chunks
    from service.runs import no_observations_hint

    if fmt not in ("csv", "ndjson"):
        fail(f"--format must be csv or ndjson, not {fmt!r}")
    with cli_connection() as conn:
        n = check_run(conn, run)
        if n == 0:
            fail(no_observations_hint(conn, run), 1)
        stream = out.open("w", encoding="utf-8", newline="") if out else sys.stdout
        try:
            for chunk in observation_chunks(conn, run, fmt):  # type: ignore[arg-type]
                stream.write(chunk)
            stream.flush()
        except BrokenPipeError:  # `iia export … | head`: the reader has all it wanted
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
            return
        finally:
            if out:
                stream.close()
    if out:
        err_console().print(f"{n} observations of run {run} written to {out}", highlight=False)


def follow_cmd(
    run: int = typer.Option(..., "--run", help="Id of a planned run (IIA* or A*)."),
    speed: float = typer.Option(None, "--speed", help="Units/s; default the terrain's."),
    dt_ms: int = typer.Option(250, "--dt-ms", help="Sampling interval in ms."),
    jitter_ms: float = typer.Option(0.0, "--jitter-ms", help="SD of the interval in ms."),
    smooth_radius: float = typer.Option(
        0.0, "--smooth-radius", help="Corner arc radius of the constant-speed bot (units)."
    ),
    seed: int = typer.Option(0, "--seed", help="Seed of the walk (speed, pauses, jitter, …)."),
    locomotion: str = typer.Option(
        None,
        "--locomotion",
        help='The walker as JSON, e.g. \'{"model": "human", "pause_per_km": 2}\'.',
    ),
    sensor: str = typer.Option(
        None, "--sensor", help="A sensor model as JSON, e.g. '{\"noise_sd_m\": 3}'."
    ),
    profile: str = typer.Option(
        None, "--profile", help="Walk with this parameter profile's locomotion and sensor."
    ),
) -> None:
    """Turn a planned route into observations of its run (replacing earlier ones)."""
    from pydantic import ValidationError

    from service.follow import FollowParams, follow_run
    from service.locomotion import LocomotionParams
    from service.sensor import SensorParams

    opts = {"speed": speed, "dt_ms": dt_ms, "jitter_ms": jitter_ms, "seed": seed}
    try:
        req = FollowParams.model_validate(
            {**opts, "smooth_radius": smooth_radius, "profile": profile}
        )
    except ValidationError as exc:
        e = exc.errors()[0]
        fail(f"{'.'.join(str(p) for p in e['loc'])}: {e['msg']}", 2)
    req.locomotion = json_model(LocomotionParams, locomotion, "--locomotion")
    req.sensor = json_model(SensorParams, sensor, "--sensor")
    from service.follow_limits import check_follow_cost
    from service.settings import Settings

    with cli_connection() as conn:
        check_follow_cost(conn, run, speed, dt_ms, Settings().follow_max_samples)
        stats = follow_run(conn, run, req)
    print_json(stats.as_dict())


def metrics_cmd(
    run: int = typer.Option(None, "--run", help="One run's metrics."),
    terrain_name: str = typer.Option(None, "--terrain", help="All runs of a terrain."),
    v_min: float = typer.Option(
        V_MIN,
        "--v-min",
        help="Moving threshold in m/s, converted by each run's terrain unit_m"
        f" (default {V_MIN} m/s = 1 uu/s).",
    ),
    ccd_jitter: float = typer.Option(
        CCD_JITTER_DEG, "--ccd-jitter-deg", help="CCD jitter, degrees."
    ),
    hrl_jitter: float = typer.Option(
        HRL_JITTER_DEG, "--hrl-jitter-deg", help="HRL jitter, degrees."
    ),
    as_json: bool = typer.Option(False, "--json", help="JSON output."),
    as_csv: bool = typer.Option(False, "--csv", help="CSV output (one row per run)."),
    refresh: bool = typer.Option(
        False, "--refresh", help="Recompute the stored metrics (all runs, or --terrain's)."
    ),
    jobs: int = typer.Option(
        2, "--jobs", min=1, max=64, help="--refresh: database connections working at once."
    ),
) -> None:
    """Realism metrics (CD, CCD, MCDD, NRD, HRL, FCD, times, lengths) of runs."""
    from service.metrics import (
        MetricParams,
        metrics_of_run,
        metrics_of_terrain,
        refresh_metrics,
        refresh_metrics_parallel,
    )

    if refresh:
        if run is not None:
            fail("--refresh takes --terrain or nothing (all runs)")
        if jobs == 1:
            with cli_connection() as conn:
                print_json({"refreshed_runs": refresh_metrics(conn, terrain_name)})
            return
        from service.db import translate_errors
        from service.settings import Settings

        with cli_errors(), translate_errors():
            url = Settings().resolved_database_url()
            print_json({"refreshed_runs": refresh_metrics_parallel(url, terrain_name, jobs=jobs)})
        return
    if (run is None) == (terrain_name is None):
        fail("give exactly one of --run and --terrain")
    params = MetricParams(v_min, ccd_jitter, hrl_jitter)
    with cli_connection() as conn:
        if run is not None:
            rows = [metrics_of_run(conn, run, params)]
        else:
            rows = metrics_of_terrain(conn, terrain_name, params)
    if as_csv:
        fields = [k for k in rows[0] if k != "params"] if rows else ["run_id"]
        w = csv.DictWriter(sys.stdout, fieldnames=fields, extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)
    elif as_json or run is None:
        print_json(rows[0] if run is not None else rows)
    else:
        for key, value in rows[0].items():
            typer.echo(f"{key:>24}: {value}")


def register(root: typer.Typer) -> None:
    from service.cli import load

    load.app.command("observations")(observations_cmd)
    root.command("export")(export_cmd)
    root.command("follow")(follow_cmd)
    root.command("metrics")(metrics_cmd)
