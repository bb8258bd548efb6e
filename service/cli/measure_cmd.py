"""`iia measure` (compute and store a measurement profile's measurements) and
`iia measurement list|show|save|delete` (the profiles themselves; docs/measurement.md)."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from service.cli.common import batch_connection, cli_connection, cli_errors, print_json
from service.errors import InvalidInput

measurement_app = typer.Typer(
    help="Measurement profiles: named preprocessing (stops, smoothing, resampling) and"
    " metric thresholds applied alike to human and generated runs."
)


def measure_cmd(
    profile: str = typer.Option(..., "--profile", help="Measurement profile (gps or saved)."),
    terrain: str = typer.Option(None, "--terrain", help="Only this terrain's runs."),
    category: str = typer.Option(None, "--category", help="Only runs of this category."),
    force: bool = typer.Option(False, "--force", help="Recompute current measurements too."),
) -> None:
    """Preprocess runs with a measurement profile and store their traces and metrics."""
    from service.measure.profiles import get_measurement
    from service.measure.store import measure_runs, missing_runs
    from service.terrains import terrain_id

    with batch_connection() as conn:
        spec = get_measurement(conn, profile)
        tids = [terrain_id(conn, terrain)] if terrain is not None else None
        digest = "" if force else spec.digest()  # no row has the empty digest: all missing
        todo, samples = missing_runs(conn, profile, digest, terrain_ids=tids, category=category)
        n = measure_runs(conn, profile, todo, spec)
        conn.commit()
    print_json({"measurement": profile, "runs": n, "samples": samples})


@measurement_app.command("list")
def measurement_list() -> None:
    """The built-in and saved measurement profiles (JSON)."""
    from service.measure.profiles import list_measurements

    with cli_connection() as conn:
        print_json(list_measurements(conn))


@measurement_app.command("show")
def measurement_show(name: str = typer.Argument(..., help="Profile name.")) -> None:
    """One measurement profile (JSON): builtin, digest, spec."""
    from service.measure.profiles import show_measurement

    with cli_connection() as conn:
        print_json(show_measurement(conn, name))


@measurement_app.command("save")
def measurement_save(
    name: str = typer.Argument(..., help="Profile name."),
    spec: str = typer.Option(None, "--spec", help="The spec as JSON text."),
    file: Path = typer.Option(None, "--file", help="A JSON file with the spec."),
) -> None:
    """Create or replace a measurement profile from a JSON spec (its old measurements go)."""
    from service.measure.profiles import save_measurement
    from service.measure.spec import MeasurementSpec

    with cli_errors():
        if (spec is None) == (file is None):
            raise InvalidInput("give exactly one of --spec and --file", field="spec")
        where = "--spec" if spec is not None else str(file)
        try:
            text = spec if spec is not None else file.read_text()
            parsed = MeasurementSpec.model_validate(json.loads(text))
        except (OSError, ValueError) as exc:  # pydantic's ValidationError is a ValueError
            raise InvalidInput(f"{where}: {_reason(exc)}", field="spec") from exc
    with cli_connection() as conn:
        out = save_measurement(conn, name, parsed)
        conn.commit()
    print_json(out)


def _reason(exc: Exception) -> str:
    from pydantic import ValidationError

    if isinstance(exc, ValidationError):
        e = exc.errors()[0]
        return f"{'.'.join(str(p) for p in e['loc']) or 'spec'}: {e['msg']}"
    return str(exc)


@measurement_app.command("delete")
def measurement_delete(name: str = typer.Argument(..., help="Profile name.")) -> None:
    """Delete a saved measurement profile and its measurements."""
    from service.measure.profiles import delete_measurement

    with cli_connection() as conn:
        delete_measurement(conn, name)
        conn.commit()
    typer.echo(f"deleted measurement profile {name}")


def register(root: typer.Typer) -> None:
    root.command("measure")(measure_cmd)
    root.add_typer(measurement_app, name="measurement")
