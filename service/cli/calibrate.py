"""`iia profile list|show|save|delete`, `iia calibrate` and `iia realism`."""

from __future__ import annotations

import json
from typing import Any

import typer

from service.cli.common import cli_connection, fail, print_json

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
    from service.profiles import get_profile

    with cli_connection() as conn:
        print_json(get_profile(conn, name))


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


def calibrate_command(
    terrain: str = typer.Option(..., "--terrain", help="The terrain's name."),
    category: str = typer.Option(..., "--human-category", help="The human category to fit."),
    profile: str = typer.Option(..., "--profile", help="Name of the profile to save."),
    configs: list[str] = typer.Option(
        None,
        "--configs",
        help="Route configurations (repeat or comma-separate); default: all"
        " with two or more runs of the category.",
    ),
    budget: int = typer.Option(100, "--budget", min=5, help="Objective evaluations."),
    seed: int = typer.Option(0, "--seed", min=0, help="Same seed, same profile."),
    runs_per_config: int = typer.Option(30, "--runs-per-config", min=1, max=1000),
    holdout: float = typer.Option(1 / 3, "--holdout", min=0, max=0.9, help="Share held out."),
    max_segments: int = typer.Option(
        500,
        "--max-segments",
        min=1,
        max=5000,
        help="Segment cap of the generated routes"
        " (a lower cap bounds the cost of wandering parameters; stored with the profile).",
    ),
    as_json: bool = _JSON,
) -> None:
    """Fit td, fov_deg, rl, inc and goal_weight to the human runs of a category; save the result
    as a parameter profile with its fit statistics (docs/calibration.md)."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from service.calibrate import CalibrationOptions, calibrate
    from service.planner.params import IIAParams
    from service.profiles import ProfileBody, check_name, save_profile

    check_name(profile)
    opts = CalibrationOptions(
        category=category,
        configs=_names(configs),
        budget=budget,
        seed=seed,
        runs_per_config=runs_per_config,
        holdout=holdout,
        max_segments=max_segments,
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

        result = calibrate(conn, terrain, opts, progress)
        body = ProfileBody(
            params=IIAParams.model_validate(result.params),
            terrain=terrain,
            description=f"calibrated to {category} on {terrain} (seed {seed}, budget {budget})",
            fit=result.fit,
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
        + ", ".join(f"{k}={v:.4g}" for k, v in result.params.items())
        + f"; objective train {fit['objective_train']:.3f}"
        + (f", held-out {held:.3f}" if held is not None else "")
        + f" (defaults {fit['objective_default_train']:.3f}); {fit['evaluations']} evaluations"
    )


def realism_command(
    terrain: str = typer.Option(..., "--terrain", help="The terrain's name."),
    category: str = typer.Option(..., "--human-category", help="The human category."),
    profiles: list[str] = typer.Option(
        None, "--profiles", help="Parameter profiles to compare (repeat or comma-separate)."
    ),
    configs: list[str] = typer.Option(None, "--configs", help="Route configurations."),
    runs_per_config: int = typer.Option(30, "--runs-per-config", min=1, max=1000),
    seed: int = typer.Option(0, "--seed", min=0),
    as_json: bool = _JSON,
) -> None:
    """A*, default IIA* and each profile against the human runs of a category: per metric the
    KS distance and the share inside the human band, and a classifier AUC (0.5: human-like)."""
    from service.realism import realism_report

    with cli_connection() as conn:
        out = realism_report(
            conn,
            terrain,
            category,
            _names(profiles) or (),
            runs_per_config=runs_per_config,
            seed=seed,
            configs=_names(configs),
        )
    if as_json:
        print_json(out)
        return
    typer.echo(f"{out['human_runs']} runs of {category} on {', '.join(out['configs'])}")
    for g in out["generators"]:
        ks = ", ".join(f"{m} {v:.2f}" for m, v in g["ks"].items())
        auc = "–" if g["auc"] is None else f"{g['auc']:.2f}"
        share = g["in_all_bands"]
        inside = "–" if share is None else f"{100 * share:.0f} %"
        typer.echo(f"{g['generator']}: AUC {auc}; KS {ks}; inside all bands {inside}")


def register(root: typer.Typer) -> None:
    root.add_typer(profile_app, name="profile")
    root.command("calibrate")(calibrate_command)
    root.command("realism")(realism_command)
