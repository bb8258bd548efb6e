"""`iia profile list|show|save|delete`, `iia calibrate` and `iia realism`."""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

import typer

from service.cli.common import cli_connection, fail, print_json

if TYPE_CHECKING:
    import psycopg

profile_app = typer.Typer(help="Named, stored sets of IIA* parameters (parameter profiles).")

_JSON = typer.Option(False, "--json", help="Print JSON.")


def _names(values: list[str] | None) -> list[str] | None:
    out = [v.strip() for x in values or [] for v in x.split(",") if v.strip()]
    return out or None


@profile_app.command("list")
def profile_list(
    terrain: str | None = typer.Option(None, "--terrain", help="Only those usable there."),
    as_json: bool = _JSON,
) -> None:
    """List the parameter profiles (a terrain's own and the global ones with --terrain)."""
    from service.profiles import list_profiles

    with cli_connection() as conn:
        rows = list_profiles(conn, terrain)
    if as_json:
        print_json(rows)
        return
    for r in rows:
        scope = r["terrain"] or "(global)"
        params = ", ".join(
            f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}" for k, v in r["params"].items()
        )
        typer.echo(f"{r['name']}\t{scope}\t{params}")


@profile_app.command("show")
def profile_show(name: str = typer.Argument(..., help="Profile name.")) -> None:
    """Print one parameter profile as JSON (params, terrain, description, fit statistics)."""
    from service.profiles import get_param_profile

    with cli_connection() as conn:
        print_json(get_param_profile(conn, name))


@profile_app.command("save")
def profile_save(
    name: str = typer.Argument(..., help="Profile name."),
    params: str = typer.Option(
        ...,
        "--params",
        help='IIA* parameters as JSON, e.g. \'{"fov_deg": 60, "goal_weight": 0.5}\'.',
    ),
    terrain: str | None = typer.Option(None, "--terrain", help="Belongs to this terrain only."),
    description: str | None = typer.Option(None, "--description"),
    locomotion: str | None = typer.Option(
        None, "--locomotion", help="How its routes are walked, as JSON (docs/locomotion.md)."
    ),
    sensor: str | None = typer.Option(
        None, "--sensor", help="How its walks are recorded, as JSON (docs/locomotion.md)."
    ),
) -> None:
    """Create or replace a parameter profile."""
    from pydantic import ValidationError

    from service.profiles import ProfileBody, save_profile

    try:
        body = ProfileBody.model_validate(
            {
                "params": json.loads(params),
                "terrain": terrain,
                "description": description,
                "locomotion": json.loads(locomotion) if locomotion else None,
                "sensor": json.loads(sensor) if sensor else None,
            }
        )
    except json.JSONDecodeError as exc:
        fail(f"--params, --locomotion or --sensor is not JSON: {exc.msg}", 2)
    except ValidationError as exc:
        e = exc.errors()[0]
        fail(f"{'.'.join(str(p) for p in e['loc'])}: {e['msg']}", 2)
    with cli_connection() as conn:
        out = save_profile(conn, name, body)
        conn.commit()
    typer.echo(f"saved profile {out['name']}")


@profile_app.command("delete")
def profile_delete(name: str = typer.Argument(..., help="Profile name.")) -> None:
    """Delete a parameter profile."""
    from service.profiles import delete_profile

    with cli_connection() as conn:
        delete_profile(conn, name)
        conn.commit()
    typer.echo(f"deleted profile {name}")


def _worker_connection() -> psycopg.Connection:
    """Another connection to the same database, for a planning worker."""
    import psycopg

    from service.settings import Settings

    url = Settings().resolved_database_url()
    return psycopg.connect(url, connect_timeout=10, application_name="iia-calibrate")


_HUMAN_TERRAIN = typer.Option(
    None,
    "--human-terrain",
    help="Terrain(s) of the human runs (repeat or comma-separate): another terrain or a"
    " trace-only one; default: --terrain. Generated runs then go on pairs matching the"
    " walks' straight lines.",
)
_RUNS_PER_WALK = typer.Option(2, "--runs-per-walk", min=1, max=100, help="Generated runs per walk.")
_WORKERS = typer.Option(2, "--workers", min=1, max=16, help="Connections planning in parallel.")
_SEED = typer.Option(0, "--seed", min=0, help="Same seed, same result.")
_MEASUREMENT = typer.Option(
    "raw",
    "--measurement",
    help="Measurement profile applied alike to human and generated runs (docs/measurement.md):"
    " raw, gps (for 1 s GPS walks) or a saved one.",
)


def calibrate_command(
    terrain: str = typer.Option(..., "--terrain", help="The terrain to plan on."),
    category: str = typer.Option(..., "--human-category", help="The human category to fit."),
    profile: str = typer.Option(..., "--profile", help="Name of the profile to save."),
    human_terrains: list[str] = _HUMAN_TERRAIN,
    configs: list[str] = typer.Option(
        None, "--configs", help="Only human walks of these route configurations."
    ),
    budget: int = typer.Option(100, "--budget", min=5, help="Objective evaluations."),
    seed: int = _SEED,
    runs_per_walk: int = _RUNS_PER_WALK,
    holdout: float = typer.Option(1 / 3, "--holdout", min=0, max=0.9, help="Share held out."),
    holdout_by: str = typer.Option(
        "run", "--holdout-by", help="Hold out whole runs, subjects (all legs of a walk) or configs."
    ),
    max_segments: int = typer.Option(
        500,
        "--max-segments",
        min=1,
        max=5000,
        help="Segment cap of the generated routes"
        " (a lower cap bounds the cost of wandering parameters; stored with the profile).",
    ),
    start_profile: str | None = typer.Option(
        None,
        "--start-profile",
        help="Start from this profile's IIA* parameters, locomotion and sensor"
        " (e.g. one written by `iia fit locomotion`).",
    ),
    sensor: bool | None = typer.Option(
        None,
        "--sensor/--no-sensor",
        help="Record the generated walks with a sensor model; default: when the humans are"
        " on a real-world terrain (GPS), or as the start profile says.",
    ),
    search: list[str] = typer.Option(
        None,
        "--search",
        help="Search only these route parameters (repeat or comma-separate, e.g."
        " route_noise); the others stay at the start's values. Default: all.",
    ),
    measurement: str = _MEASUREMENT,
    workers: int = _WORKERS,
    as_json: bool = _JSON,
) -> None:
    """Fit IIA* (td, fov_deg, rl, inc, goal_weight, route_noise, patience) and then the walker (turn rate, wander,
    pauses, sensor noise) to the human walks of a category; save the result as a parameter
    profile with its fit statistics and held-out realism (docs/calibration.md)."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from service.calibrate import CalibrationOptions, calibrate, calibration_start
    from service.calibration.inmemory import measurer
    from service.calibration.walks import HOLDOUT_BY
    from service.planner.params import IIAParams
    from service.profiles import ProfileBody, check_name, save_profile

    check_name(profile)
    if holdout_by not in HOLDOUT_BY:
        fail(f"--holdout-by must be one of {', '.join(HOLDOUT_BY)}", 2)
    humans = tuple(_names(human_terrains) or ())
    with cli_connection() as conn:
        start, walker = calibration_start(
            conn, terrain, humans, profile=start_profile, sensor=sensor
        )
        measure = measurer(conn, measurement)
    opts = CalibrationOptions(
        category=category,
        human_terrains=humans,
        start=start,
        walker=walker,
        measurer=measure,
        configs=_names(configs),
        budget=budget,
        seed=seed,
        runs_per_walk=runs_per_walk,
        holdout=holdout,
        holdout_by=holdout_by,  # type: ignore[arg-type]
        max_segments=max_segments,
        workers=workers,
        search=_names(search),
    )
    columns = (
        TextColumn("[progress.description]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
    )
    with cli_connection() as conn, Progress(*columns, transient=True) as bar:
        task = bar.add_task("calibrating", total=None)

        def progress(done: int, total: int, best: float) -> None:
            bar.update(task, completed=done, total=total, description=f"best {best:.3f}")

        result = calibrate(conn, terrain, opts, progress, connect=_worker_connection)
        fitted = result.walker
        body = ProfileBody(
            params=IIAParams.model_validate(result.params),
            terrain=terrain,
            description=f"calibrated to {category} (seed {seed}, budget {budget})",
            fit=result.fit,
            locomotion=getattr(fitted, "locomotion", None),
            sensor=getattr(fitted, "sensor", None),
        )
        save_profile(conn, profile, body)
        conn.commit()
    out: dict[str, Any] = {"profile": profile, "params": result.params, **result.fit}
    out.pop("trace", None)
    if as_json:
        print_json(out)
        return
    fit = result.fit
    held = fit["objective_heldout"]
    typer.echo(
        f"profile {profile}: "
        + ", ".join(
            f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in result.params.items()
        )
        + f"; objective train {fit['objective_train']:.3f}"
        + (f", held-out {held:.3f}" if held is not None else "")
        + f" (start {fit['objective_start_train']:.3f}); {fit['evaluations']} evaluations;"
        + f" {len(fit['walks_train'])} walks fitted, {len(fit['walks_heldout'])} held out"
    )
    real = fit.get("heldout_realism")
    if real is not None:
        parts = []
        for label in ("calibrated", "start"):
            auc = (real.get(label) or {}).get("auc")
            if auc is not None:
                parts.append(f"{label} {auc['auc']:.2f} [{auc['lower']:.2f}–{auc['upper']:.2f}]")
        typer.echo(f"held-out walks: classifier AUC {', '.join(parts)} (0.5: indistinguishable)")


def realism_command(
    terrain: str = typer.Option(..., "--terrain", help="The terrain to plan on."),
    category: str = typer.Option(..., "--human-category", help="The human category."),
    profiles: list[str] = typer.Option(
        None, "--profiles", help="Parameter profiles to compare (repeat or comma-separate)."
    ),
    human_terrains: list[str] = _HUMAN_TERRAIN,
    configs: list[str] = typer.Option(
        None, "--configs", help="Only human walks of these route configurations."
    ),
    heldout_of: str | None = typer.Option(
        None, "--heldout-of", help="Only the walks this calibrated profile held out."
    ),
    runs_per_walk: int = _RUNS_PER_WALK,
    seed: int = _SEED,
    figure: Path | None = typer.Option(
        None, "--figure", help="Also draw the distributions into this PNG file."
    ),
    measurement: str = _MEASUREMENT,
    workers: int = _WORKERS,
    as_json: bool = _JSON,
) -> None:
    """Can you tell them apart? A*, the dissertation's IIA* and each profile against the
    human walks of a category: classifier AUC with its interval, the metric that gives each
    generator away, KS and Anderson–Darling distances, and the shares inside the human
    bands (tolerance and CI) beside the humans' own ceiling (docs/calibration.md)."""
    from service.calibration.inmemory import measurer
    from service.realism import heldout_walks, realism_report, realism_rows

    with cli_connection() as conn:
        walks = heldout_walks(conn, heldout_of) if heldout_of else None
        measure = measurer(conn, measurement)
        out = realism_report(
            conn,
            terrain,
            category,
            _names(profiles) or (),
            human_terrains=tuple(_names(human_terrains) or ()),
            runs_per_walk=runs_per_walk,
            seed=seed,
            configs=_names(configs),
            walks=walks,
            measurer=measure,
            connect=_worker_connection,
            workers=workers,
            figure=figure,
        )
    if as_json:
        print_json(out)
        return
    tol = out["tolerance"]
    ceiling = tol["leave_one_out_all"]
    typer.echo(
        f"{out['human_runs']} walks of {category} ({', '.join(out['human_terrains'])},"
        f" measured {out['measurement']});"
        f" generated on {terrain} ({out['pairs']} pairs, {runs_per_walk} per walk);"
        f" humans inside all their own tolerance bands (leave-one-out):"
        f" {'–' if ceiling is None else f'{100 * ceiling:.0f} %'}"
    )
    for row in realism_rows(out):
        ks = ", ".join(f"{m} {row[f'ks_{m}']:.2f}" for m in out["features"])
        auc = "–" if row["auc"] is None else f"{row['auc']:.2f} [{row['auc_ci']}]"
        inside = row["in_tolerance_bands"]
        share = "–" if inside is None else f"{100 * inside:.0f} %"
        typer.echo(
            f"{row['generator']}: AUC {auc}, given away by {row['giveaway']}; KS {ks};"
            f" inside all tolerance bands {share}"
        )


def register(root: typer.Typer) -> None:
    root.add_typer(profile_app, name="profile")
    root.command("calibrate")(calibrate_command)
    root.command("realism")(realism_command)
