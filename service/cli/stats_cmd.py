"""`iia stats …` (per-category statistics, intervals, bands, classification, comparisons),
`iia assess`, `iia turing` and `iia report`."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer

from service.cli.common import (
    batch_connection,
    cli_connection,
    cli_errors,
    fail,
    new_table,
    print_json,
    print_table,
)
from service.errors import InvalidInput

stats_app = typer.Typer(
    help="Per-category statistics (N, mean, median, SE, SD, §5.4 intervals) of stored runs.",
    invoke_without_command=True,
)

_TERRAIN = typer.Option(
    None, "--terrain", "-t", help="Terrain name; repeat (or comma-separate) for a terrain set."
)
_APPROX = typer.Option(
    "auto",
    "--approximation",
    help="Wilcoxon interval: auto (exact for n < 50 without ties, as R), "
    "exact, or normal (the dissertation's / MINITAB's d formula).",
)
_CONF = typer.Option(0.95, "--confidence", min=0.5, max=0.9999, help="Confidence level.")
_JSON = typer.Option(False, "--json", help="Print JSON.")
_METRIC = typer.Option(None, "--metric", "-m", help="Metric(s); default: the realism metrics.")
_BANDS_TERRAIN = typer.Option(
    None, "--bands-terrain", help="Terrain set of the reference bands (default: the run's)."
)
_TURING_FILE = typer.Argument(..., help="Wide CSV: route id, then one T/F column per judge.")
_OUT = typer.Option(..., "--out", help="Output folder (created).")
_HUMANS = typer.Option(
    "H1,H2,H3,H4", "--categories", "-c", help="Human categories spanning the reference bands."
)
_MEASUREMENT = typer.Option(
    "raw",
    "--measurement",
    help="Measurement profile (docs/measurement.md): raw (the stored metrics), gps, or a"
    " saved one; missing measurements are computed first.",
)
_CATS = typer.Option(
    None,
    "--categories",
    "-c",
    help="Comma-separated groups: H1,H2 (each), H1+H2 (a union), H6…H11.",
)


def _names(values: list[str] | None) -> list[str]:
    return [v.strip() for x in values or [] for v in x.split(",") if v.strip()]


def _approx(value: str) -> Any:
    if value not in ("auto", "exact", "normal"):
        fail("--approximation must be auto, exact or normal", 2)
    return value


def _fmt(v: Any) -> str:
    if v is None:
        return "–"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


@stats_app.callback()
def stats_main(
    ctx: typer.Context,
    terrain: list[str] = _TERRAIN,
    metric: list[str] = _METRIC,
    categories: str = _CATS,
    unions: bool = typer.Option(False, "--unions", help="Add H6–H11 when their members exist."),
    confidence: float = _CONF,
    approximation: str = _APPROX,
    measurement: str = _MEASUREMENT,
    as_json: bool = _JSON,
) -> None:
    """Statistics per category (or union) and metric for a terrain set."""
    if ctx.invoked_subcommand is not None:
        return
    from service.measure.store import ensure_measured
    from service.stats.descriptive import category_statistics
    from service.stats.descriptive import terrain_ids as resolve
    from service.stats.groups import default_groups, parse_groups

    names = _names(terrain)
    if not names:
        fail("give --terrain NAME (or a subcommand; see --help)", 2)
    with cli_connection() as conn:
        tids = resolve(conn, names)
        groups = parse_groups(categories) or default_groups(conn, tids, unions)
        ensure_measured(conn, measurement, terrain_ids=tids)
        rows = category_statistics(
            conn,
            tids,
            groups,
            _names(metric) or None,
            confidence,
            _approx(approximation),
            measurement,
        )
    if as_json:
        print_json(
            {"terrains": names, "confidence": confidence, "measurement": measurement, "rows": rows}
        )
        return
    table = new_table(
        "category",
        "metric",
        "N",
        "mean",
        "median",
        "SE",
        "SD",
        "interval",
        "lower",
        "upper",
        "conf.",
    )
    for r in rows:
        iv = r["interval"] or {}
        table.add_row(
            r["category"],
            r["metric"],
            str(r["n"]),
            _fmt(r["mean"]),
            _fmt(r["median"]),
            _fmt(r["se_mean"]),
            _fmt(r["sd"]),
            str(iv.get("method", "–")),
            _fmt(iv.get("lower")),
            _fmt(iv.get("upper")),
            _fmt(iv.get("confidence")),
        )
    print_table(table)


@stats_app.command("interval")
def interval_cmd(
    method: str = typer.Option(..., "--method", help="t, exponential or wilcoxon."),
    n: int = typer.Option(None, "--n", help="Sample size (t, exponential by hand)."),
    mean: float = typer.Option(None, "--mean", help="Sample mean."),
    sd: float = typer.Option(None, "--sd", help="Sample SD (ddof 1; t only)."),
    values: str = typer.Option(None, "--values", help="Raw values v1,v2,… (any method)."),
    confidence: float = _CONF,
    approximation: str = _APPROX,
) -> None:
    """An interval by hand, printed as JSON with lower, upper and confidence."""
    from service.stats import intervals as iv

    with cli_errors():
        if values is not None:
            try:
                xs = [float(v) for v in values.split(",") if v.strip()]
            except ValueError as exc:
                raise InvalidInput(f"--values: not a number list ({exc})", field="values") from exc
            if method not in ("t", "exponential", "wilcoxon"):
                raise InvalidInput("--method must be t, exponential or wilcoxon", field="method")
            res = iv.interval(method, xs, confidence, _approx(approximation))  # type: ignore[arg-type]
        elif method == "t":
            if n is None or mean is None or sd is None:
                raise InvalidInput("--method t needs --n, --mean and --sd (or --values)")
            res = iv.t_interval_summary(n, mean, sd, confidence)
        elif method == "exponential":
            if n is None or mean is None:
                raise InvalidInput("--method exponential needs --n and --mean (or --values)")
            res = iv.exponential_interval_summary(n, mean, confidence)
        elif method == "wilcoxon":
            raise InvalidInput("--method wilcoxon needs --values")
        else:
            raise InvalidInput("--method must be t, exponential or wilcoxon", field="method")
    print_json(res.as_dict())


@stats_app.command("bands")
def bands_cmd(
    terrain: list[str] = _TERRAIN,
    profile: str = typer.Option("reference", "--profile", help="reference or published."),
    categories: str = _HUMANS,
    confidence: float = _CONF,
    approximation: str = _APPROX,
    measurement: str = _MEASUREMENT,
    as_json: bool = _JSON,
) -> None:
    """The human bands of a profile (reference: computed from the stored runs now)."""
    from service.measure.store import ensure_measured
    from service.stats.bands import band_profile
    from service.stats.descriptive import terrain_ids as resolve

    with cli_connection() as conn:
        names = _names(terrain)
        tids = resolve(conn, names) if profile != "published" or names else []
        if profile == "reference":
            ensure_measured(conn, measurement, terrain_ids=tids)
        prof = band_profile(
            conn,
            profile,
            tids,
            _names([categories]),
            confidence,
            _approx(approximation),
            measurement,
        )
    data = prof.as_dict()
    if as_json:
        print_json(data)
        return
    table = new_table("metric", "lower", "upper", "method", "source")
    for b in data["bands"]:
        table.add_row(b["metric"], _fmt(b["lower"]), _fmt(b["upper"]), b["method"], b["source"])
    print_table(table)
    for metric, why in data["missing"].items():
        typer.echo(f"{metric}: {why}")


@stats_app.command("classification")
def classification_cmd(
    terrain: list[str] = _TERRAIN,
    profile: str = typer.Option("published", "--profile", help="published or reference."),
    bands_terrain: list[str] = _BANDS_TERRAIN,
    measurement: str = _MEASUREMENT,
    as_json: bool = _JSON,
) -> None:
    """Counts of runs assessed human / not human per category and metric (Tables 5.25–5.33)."""
    from service.measure.store import ensure_measured
    from service.stats.assess import classification_table
    from service.stats.bands import band_profile
    from service.stats.descriptive import terrain_ids as resolve

    with cli_connection() as conn:
        tids = resolve(conn, _names(terrain))
        btids = resolve(conn, _names(bands_terrain)) if bands_terrain else tids
        ensure_measured(conn, measurement, terrain_ids=list(dict.fromkeys([*tids, *btids])))
        bands = band_profile(conn, profile, btids, measurement=measurement)
        rows = classification_table(conn, tids, bands, measurement=measurement)
    if as_json:
        print_json(rows)
        return
    table = new_table("metric", "category", "# not human", "# human", "unassessed")
    for r in rows:
        table.add_row(
            r["metric"],
            r["category"],
            str(r["assessed_non_human"]),
            str(r["assessed_human"]),
            str(r["unassessed"]),
        )
    print_table(table)


@stats_app.command("compare")
def compare_cmd(
    terrain: list[str] = _TERRAIN,
    metric: str = typer.Option(..., "--metric", "-m"),
    a: str = typer.Option(..., "--a", help="First category or union (H1+H2, H6)."),
    b: str = typer.Option(..., "--b", help="Second category or union."),
    measurement: str = _MEASUREMENT,
) -> None:
    """Mann–Whitney U, Welch t and normality tests between two groups (JSON)."""
    from service.measure.store import ensure_measured
    from service.stats.compare import compare_groups
    from service.stats.descriptive import terrain_ids as resolve

    with cli_connection() as conn:
        tids = resolve(conn, _names(terrain))
        ensure_measured(conn, measurement, terrain_ids=tids)
        print_json(compare_groups(conn, tids, metric, a, b, measurement))


def assess_cmd(
    run: int = typer.Option(..., "--run", help="Run id."),
    profile: str = typer.Option("published", "--profile", help="published or reference."),
    terrain: list[str] = _BANDS_TERRAIN,
    categories: str = _HUMANS,
    confidence: float = _CONF,
    approximation: str = _APPROX,
    measurement: str = _MEASUREMENT,
    as_json: bool = _JSON,
) -> None:
    """Assess a stored run: value, band and inside per metric, and the combined verdict."""
    from service.measure.store import ensure_for_run
    from service.stats.assess import assess_run
    from service.stats.descriptive import terrain_ids as resolve

    with cli_connection() as conn:
        tids = resolve(conn, _names(terrain)) if terrain else None
        ensure_for_run(conn, measurement, run, tids)
        res = assess_run(
            conn,
            run,
            profile,
            tids,
            _names([categories]),
            confidence,
            _approx(approximation),
            measurement=measurement,
        )
    if as_json:
        print_json(res)
        return
    table = new_table("metric", "value", "lower", "upper", "inside", "validated")
    for m in res["metrics"]:
        table.add_row(
            m["metric"],
            _fmt(m["value"]),
            _fmt(m["lower"]),
            _fmt(m["upper"]),
            _fmt(m["inside"]),
            "yes" if m["validated"] else "no",
        )
    print_table(table)
    typer.echo(
        f"verdict: {res['verdict']} ({res['validated_inside']}/{res['validated_total']}"
        " validated metrics inside their bands)"
    )


def turing_cmd(
    file: Path = _TURING_FILE,
    human_prefix: str = typer.Option(
        "UAH", "--human-prefix", help="Route ids starting with this are human routes."
    ),
    as_json: bool = _JSON,
) -> None:
    """Turing-test analysis: per judge, totals against chance, exact binomial tests."""
    from service.stats.turing import analyse, read_turing_file

    with cli_errors():
        res = analyse(read_turing_file(file), human_prefix)
    if as_json:
        print_json(res)
        return
    table = new_table("judge", "responses", "correct", "%")
    for j in res["judges"]:
        table.add_row(j["judge"], str(j["responses"]), str(j["correct"]), _fmt(j["percent"]))
    table.add_row(
        "Total", str(res["trials"]), str(res["total_correct"]), _fmt(res["percent_correct"])
    )
    print_table(table)
    typer.echo(
        f"expected by chance: {res['expected_correct']:g}; "
        f"binomial p two-sided {res['p_two_sided']:.4g}, "
        f"better than chance {res['p_better_than_chance']:.4g}"
    )


def report_cmd(
    terrain: str = typer.Option(..., "--terrain", "-t", help="Terrain name."),
    out: Path = _OUT,
) -> None:
    """Write the dissertation-style tables (Markdown, CSV) and figures (PNG) for a terrain."""
    from service.report import write_report

    with batch_connection() as conn:
        paths = write_report(conn, terrain, out)
    for p in paths:
        typer.echo(str(p))


def register(root: typer.Typer) -> None:
    root.add_typer(stats_app, name="stats")
    root.command("assess")(assess_cmd)
    root.command("turing")(turing_cmd)
    root.command("report")(report_cmd)
