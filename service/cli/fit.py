"""`iia fit locomotion`: fit the walker (and sensor) to a human category's traces."""

from __future__ import annotations

from typing import Any

import typer

from service.cli.common import cli_connection, print_json

app = typer.Typer(help="Fit models to stored human traces.", no_args_is_help=True)
#: Sensor fields read off the sampling directly.
MEASURED = ("interval_ms", "dropout_rate", "dropout_mean_s")


@app.command("locomotion")
def fit_locomotion_cmd(
    terrain: str = typer.Option(..., "--terrain", help="The terrain of the human runs."),
    category: str = typer.Option(..., "--human-category", help="Category of the human runs."),
    profile: str = typer.Option(
        ..., "--profile", help="Parameter profile to store the walk in (created if missing)."
    ),
    seed: int = typer.Option(
        0, "--seed", min=0, help="Seed of the simulations; same seed, same fit."
    ),
    as_json: bool = typer.Option(False, "--json", help="The whole fit report as JSON."),
) -> None:
    """Fit the walker's speed, pauses, turn rate and wander (and, for GPS-like traces, the
    sensor: interval, outages, position noise) to the traces of a human category, and store
    them in a parameter profile, keeping its IIA* parameters (docs/locomotion.md#fitting)."""
    from service.locomotion import LocomotionParams
    from service.locomotion_fit import fit_category
    from service.sensor import SensorParams

    with cli_connection() as conn:
        out = fit_category(conn, terrain, category, profile, seed=seed)
        conn.commit()
    if as_json:
        print_json(out)
        return
    fit: dict[str, Any] = out["fit"]
    typer.echo(
        f"profile {profile}: fitted from {fit['runs']} runs of {category} on {terrain}"
        f" ({fit['samples']} samples, {fit['km']:.2f} km, {fit['stops']} stops;"
        f" {'sensor-recorded' if fit['sensor_recorded'] else 'clean'} traces)"
    )
    for group, model in (("locomotion", LocomotionParams), ("sensor", SensorParams)):
        values = out[group]
        for key in model.model_fields if values is not None else ():
            value = values.get(key, model.model_fields[key].default)
            mark = "fitted" if key in fit["fitted"] else fit["kept"].get(key, "")
            if group == "sensor" and key in MEASURED:
                mark = "measured"
            shown = f"{value:.4g}" if isinstance(value, float) else str(value)
            typer.echo(f"  {group}.{key:<18} {shown:<10} {mark}")


def register(root: typer.Typer) -> None:
    root.add_typer(app, name="fit")
