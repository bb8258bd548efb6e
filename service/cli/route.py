"""`iia route`: plan an IIA* or A* route and store it as a run (same function as the API)."""

from __future__ import annotations

import json
import sys
from contextlib import ExitStack
from pathlib import Path
from typing import Any

import typer

from service.cli.common import cli_connection, fail, print_json


def _request(**fields: Any) -> Any:
    from pydantic import ValidationError

    from service.routing import RouteRequest

    try:
        return RouteRequest.model_validate(fields)
    except ValidationError as exc:
        e = exc.errors()[0]
        where = ".".join(str(p) for p in e["loc"]) or "request"
        fail(f"{where}: {e['msg']}", 2)


def route(
    terrain: str = typer.Option(..., "--terrain", help="The terrain's name."),
    from_id: str | None = typer.Option(None, "--from", help="Start navpoint (ext id)."),
    to_id: str | None = typer.Option(None, "--to", help="Destination navpoint (ext id)."),
    config: str | None = typer.Option(None, "--config", help="A route configuration's name."),
    algorithm: str = typer.Option("iia", "--algorithm", help="iia (IIA*) or astar (A*)."),
    seed: int | None = typer.Option(None, "--seed", help="IIA* seed; drawn when absent."),
    profile: str | None = typer.Option(
        None, "--profile", help="A parameter profile; options given alongside override it."
    ),
    td: float | None = typer.Option(None, "--td", help="Destination-visible distance."),
    td_check: str | None = typer.Option(
        None, "--td-check", help="sight (a clear sight line too) or distance (the listing's)."
    ),
    fov_deg: float | None = typer.Option(None, "--fov-deg", help="Largest turn (degrees)."),
    min_turn_deg: float | None = typer.Option(None, "--min-turn-deg", help="Smallest turn."),
    rl: float | None = typer.Option(None, "--rl", help="Minimum distance to a target."),
    inc: float | None = typer.Option(None, "--inc", help="Reach growth per segment."),
    goal_weight: float | None = typer.Option(None, "--goal-weight", help="Pull to the goal."),
    max_segments: int | None = typer.Option(None, "--max-segments", help="Segment cap."),
    no_candidate: str | None = typer.Option(
        None, "--no-candidate", help="widen (the listing's) or final: a segment without one."
    ),
    max_widenings: int | None = typer.Option(
        None, "--max-widenings", help="Cap on widened segments (widen)."
    ),
    patience: float | None = typer.Option(
        None, "--patience", help="Head for the destination after patience × SL walked."
    ),
    patience_mode: str | None = typer.Option(
        None, "--patience-mode", help="off (the dissertation's IIA*), astar or goal."
    ),
    route_noise: float | None = typer.Option(
        None, "--route-noise", help="Human route choice: sigma of the perceived edge costs."
    ),
    route_noise_length: float | None = typer.Option(
        None, "--route-noise-length", help="Correlation length of the perceived costs."
    ),
    as_json: bool = typer.Option(False, "--json", help="Print the stored route as JSON."),
    batch: Path | None = typer.Option(
        None,
        "--batch",
        help="A JSON file of route requests ({routes: [...], seed_base?} as POST"
        " /terrains/{name}/routes/batch takes, or a list); prints one JSON line a route.",
    ),
) -> None:
    """Plan a route between two navpoints (or a route configuration) and store it as a run."""
    from service.routing import plan_and_store

    if batch is not None:
        _batch(terrain, batch)
        return

    params = {
        k: v
        for k, v in {
            "td": td,
            "td_check": td_check,
            "fov_deg": fov_deg,
            "min_turn_deg": min_turn_deg,
            "rl": rl,
            "inc": inc,
            "goal_weight": goal_weight,
            "max_segments": max_segments,
            "no_candidate": no_candidate,
            "max_widenings": max_widenings,
            "patience": patience,
            "patience_mode": patience_mode,
            "route_noise": route_noise,
            "route_noise_length": route_noise_length,
        }.items()
        if v is not None
    }
    fields: dict[str, Any] = {"algorithm": algorithm, "params": params, "seed": seed}
    if profile is not None:
        fields["profile"] = profile
    if config is not None:
        fields["config"] = config
    if from_id is not None:
        fields["start"] = from_id
    if to_id is not None:
        fields["destination"] = to_id
    req = _request(**fields)
    with cli_connection() as conn:
        result = plan_and_store(conn, terrain, req)
        conn.commit()
    if as_json:
        print_json(result)
        return
    typer.echo(
        f"run {result['run_id']} ({result['category']}, seed {result['seed']}): "
        f"{len(result['navpoints'])} navpoints, length {result['length']:.1f}, "
        f"straight line {result['straight_line_distance']:.1f}, "
        f"{len(result['segments'])} segments, {result['timings']['total_ms']:.0f} ms"
    )


def _batch(terrain: str, path: Path) -> None:
    """`iia route --batch FILE`: the batch endpoint's NDJSON on stdout; exit 1 if a route failed."""
    from pydantic import ValidationError

    from service.batch import BatchRequest, check_size, ndjson_line, plan_batch
    from service.settings import Settings

    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        fail(f"{path}: {exc}", 2)
    try:
        req = BatchRequest.model_validate({"routes": data} if isinstance(data, list) else data)
    except ValidationError as exc:
        e = exc.errors()[0]
        where = ".".join(str(p) for p in e["loc"]) or "request"
        fail(f"{path}: {where}: {e['msg']}", 2)
    from service.batch_lockstep import MIN_SPLIT
    from service.db import connect

    failed = 0
    settings = Settings()
    with cli_connection() as conn, ExitStack() as spare:
        check_size(req, settings.batch_max_routes)
        # the lockstep's second half-group reads on a connection of its own
        halves = settings.batch_overlap and len(req.routes) >= MIN_SPLIT
        second = spare.enter_context(connect(settings)) if halves else None
        for out in plan_batch(conn, terrain, req, settings.route_deadline_s, second):
            failed += "error" in out
            sys.stdout.write(ndjson_line(out).decode())
    if failed:
        fail(f"{failed} of {len(req.routes)} routes failed (their lines hold the errors)")


def register(root: typer.Typer) -> None:
    root.command("route")(route)
