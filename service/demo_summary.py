"""`summary.md` of `iia demo`: A*, the dissertation's IIA* and the realistic profile side by
side — their metrics, and whether they can be told apart from real GPS walks."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import psycopg

from service.attribution import OSM_ATTRIBUTION
from service.calibration.inmemory import Measurer, constant_walker
from service.calibration.walks import Walk
from service.demo_data import LEG_CATEGORY, LEG_M
from service.measure.profiles import BUILTIN
from service.metric_catalogue import label
from service.realism import FEATURE_NAMES, compare_generators, realism_markdown
from service.stats.assess import classification_table
from service.stats.bands import VALIDATED_METRICS, published_profile
from service.stats.descriptive import category_statistics
from service.stats.groups import Group
from service.terrains import terrain_id

if TYPE_CHECKING:
    from service.demo import DemoOptions, Measured

#: (category, label) of the demo's generators, in the order of the tables.
GENERATORS = (("BOT", "A*"), ("IIA", "IIA* (dissertation)"), ("REALISTIC", "realistic profile"))


def _fmt(v: float | None, digits: int = 3) -> str:
    return "–" if v is None else f"{v:.{digits}g}"


def demo_measurer() -> Measurer:
    """How the demo measures human walks and generated runs alike: `gps`, the profile for
    1 s GPS walks (stops removed, smoothed, resampled every 5 m; docs/measurement.md)."""
    return Measurer("gps", BUILTIN["gps"])


def _interval(r: dict[str, Any]) -> str:
    x = r.get("interval") or {}
    return f"{_fmt(x.get('lower'))} – {_fmt(x.get('upper'))}" if "lower" in x else "–"


def metric_table(conn: psycopg.Connection, tid: int) -> list[str]:
    """Mean and 95 % interval of each validated metric per generator."""
    cats = [c for c, _ in GENERATORS]
    groups = [Group(c, (c,)) for c in cats]
    stats = category_statistics(conn, [tid], groups, metrics=list(VALIDATED_METRICS))
    by = {(r["category"], r["metric"]): r for r in stats}
    head = "| metric | " + " | ".join(f"{label} mean [95 % interval]" for _, label in GENERATORS)
    lines = [head + " |", "|---" * (1 + len(GENERATORS)) + "|"]
    for m in VALIDATED_METRICS:
        cells = []
        for c in cats:
            r = by.get((c, m), {})
            cells.append(f"{_fmt(r.get('mean'))} [{_interval(r)}]" if r else "–")
        lines.append(f"| {label(m)} | " + " | ".join(cells) + " |")
    return lines


Rows = list[dict[str, float]]


#: Runs of A* and of the profile beside every leg in the comparison with the walks.
RUNS_PER_LEG = 2


def realism_against_walks(
    conn: psycopg.Connection, opts: DemoOptions, walks: Sequence[str], measured: Measured
) -> tuple[list[Walk], list[tuple[str, Rows]], dict[str, Any]] | None:
    """The shipped walks' legs against the generators, all measured alike: A* and the
    realistic profile by RUNS_PER_LEG runs beside every leg on pairs of the demo terrain
    matched by straight line (as calibration places them; planned, walked and measured in
    memory), the dissertation's IIA* by its demo runs (measured as they were generated:
    its wandering routes cost seconds each to plan, so it gets no runs of its own here).
    The legs, the metric rows by generator and `compare_generators`' result; None without
    walks."""
    from service.calibration.factory import RunSpec, run_factory
    from service.realism import beside, load_humans, profile_generator

    if not walks:
        return None
    gps = measured.measurer
    legs = load_humans(conn, walks, LEG_CATEGORY, gps)
    url = opts.settings.resolved_database_url()
    with run_factory(
        conn, opts.terrain, connect=lambda: psycopg.connect(url), workers=opts.workers
    ) as factory:
        gens = [
            RunSpec("A*", None, constant_walker(opts.bot_dt_ms)),
            profile_generator(conn, factory, opts.profile),
        ]
        humans, rows, _ = beside(conn, factory, legs, gens, RUNS_PER_LEG, opts.base_seed, gps)
    by = {label: r for label, r, _ in rows}
    generated: list[tuple[str, Rows]] = [("A*", [dict(r) for r in by["A*"]])]
    if measured.rows.get("IIA"):
        generated.append(("IIA* (dissertation)", measured.rows["IIA"]))
    generated.append(("realistic profile", [dict(r) for r in by[f"profile {opts.profile}"]]))
    found = compare_generators(
        "walks", [w.metrics for w in humans], [(g, r, {}) for g, r in generated]
    )
    return humans, generated, found


def realism_lines(humans: Sequence[Walk], found: dict[str, Any], measurer: Measurer) -> list[str]:
    """The realism table of the summary and what it says."""
    ceiling = found["tolerance"]["leave_one_out_all"]
    km = sum(w.sl_m for w in humans) / 1000
    lines = [
        "## Can they be told apart from real walks?",
        "",
        f"Against {len(humans)} legs (about {LEG_M:.0f} m walked each, {km:.1f} km of straight"
        " line in all) of the three shipped GPS walks (Hamburg, Lübeck, Stockholm; data/gpx,"
        f" MIT), generated and human runs both measured with the `{measurer.name}`"
        f" measurement. A* and the realistic profile: {RUNS_PER_LEG} runs beside every leg,"
        " on pairs of the demo terrain whose straight line matches the leg's (as calibration"
        " places them); the dissertation's IIA*: its runs above (on the demo's route"
        " configurations; its wandering routes cost seconds each to plan). AUC: a classifier's cross-validated ability to tell a run's origin from"
        " its four metrics (0.5: it cannot, 1: always), with its 95 % interval; *given away"
        " by*: the metric that tells them apart best on its own; KS: the largest gap between"
        " the human and the generated distribution of a metric (0: the same); *inside*: the"
        " share of runs inside the central 95 % of the human legs on all four metrics. The"
        " humans' own share, each leg against the others, is the ceiling: "
        + ("–" if ceiling is None else f"{100 * ceiling:.0f} %")
        + ".",
        "",
        *realism_markdown(found),
        "",
        "![human and generated distributions](realism_walks.png)",
        "",
    ]
    return lines


def plain_words(
    found: dict[str, Any] | None, by: dict[tuple[str, str], dict[str, Any]]
) -> list[str]:
    """Sentences on what the tables show."""
    out = []
    cd = {c: by.get((c, "cd"), {}).get("mean") for c, _ in GENERATORS}
    if cd["BOT"] is not None and cd["IIA"] is not None:
        out.append(
            f"- A* walks {cd['BOT']:.2f} times the straight-line distance on average; the"
            f" dissertation's IIA* {cd['IIA']:.2f} times it: it re-plans from what it can see"
            " and, on a city network much larger than the dissertation's game maps, wanders"
            " far before the destination comes within its TD."
        )
    if cd["REALISTIC"] is not None:
        out.append(
            f"- The realistic profile walks {cd['REALISTIC']:.2f} times the straight line: it"
            " leans towards the destination and loses patience with wandering, as people do."
        )
    if found is not None:
        gens = {g["generator"]: g for g in found["generators"]}
        ranked = sorted(
            (g for g in gens.values() if g["auc"] is not None), key=lambda g: g["auc"]["auc"]
        )
        if ranked:
            best = ranked[0]
            out.append(
                f"- Against real walks, the hardest to tell apart is {best['generator']}"
                f" (AUC {best['auc']['auc']:.2f}); "
                + ", ".join(
                    f"{g['generator']} {g['auc']['auc']:.2f} (given away by"
                    f" {FEATURE_NAMES.get(g['giveaway'] or '', '–')})"
                    for g in ranked[1:]
                )
                + "."
            )
    return out


def write_summary(
    conn: psycopg.Connection,
    opts: DemoOptions,
    configs: list[str],
    runs: dict[str, int],
    walks: Sequence[str],
    measured: Measured | None,
    out: Path,
) -> tuple[Path, list[Path]]:
    """`summary.md` (and its realism figure); the summary's path and the other files."""
    from service.report.realism_figures import distribution_figure

    tid = terrain_id(conn, opts.terrain)
    cats = [c for c, _ in GENERATORS]
    stats = category_statistics(
        conn, [tid], [Group(c, (c,)) for c in cats], metrics=list(VALIDATED_METRICS)
    )
    by = {(r["category"], r["metric"]): r for r in stats}
    found = None if measured is None else realism_against_walks(conn, opts, walks, measured)
    lines = [
        f"# A*, the dissertation's IIA* and the realistic walker on {opts.terrain}",
        "",
        f"Terrain: the Altona OpenStreetMap extract ({OSM_ATTRIBUTION}); {len(configs)} route"
        f" configurations; per configuration one A* run (category BOT),"
        f" {opts.dissertation_seeds} runs of the dissertation's IIA* (category IIA, its default"
        " parameters converted to metres, patience off, walked at constant speed as the"
        " dissertation's bot, with a sample a second like the GPS walks) and"
        f" {opts.seeds} runs of the shipped profile"
        f" `{opts.profile}` (category REALISTIC, walked and recorded as its locomotion and"
        f" sensor say); seeds {opts.base_seed}– ({sum(runs.values())} runs).",
        "",
        *metric_table(conn, tid),
        "",
        "Intervals as the dissertation's: for CD the Wilcoxon signed-rank interval of the"
        " median, for the others the one-sample t interval of the mean.",
        "",
    ]
    extra: list[Path] = []
    result = None
    if found is not None:
        humans, generated, result = found
        assert measured is not None
        lines += realism_lines(humans, result, measured.measurer)
        extra.append(
            distribution_figure(
                [w.metrics for w in humans],
                generated,
                result,
                out / "realism_walks.png",
                title="Real GPS walks (legs) and generated runs, metric by metric",
            )
        )
    lines += ["## In plain words", "", *plain_words(result, by)]
    published = published_profile()
    counts = classification_table(conn, [tid], published)
    for r in counts:
        if r["metric"] == "combined" and r["category"] in cats:
            label = dict(GENERATORS)[r["category"]]
            n = r["assessed_human"] + r["assessed_non_human"] + r.get("unassessed", 0)
            lines.append(
                f"- Against the dissertation's published bands (UT2004 players), {r['assessed_human']}"
                f" of {n} {label} runs are assessed human on all four validated metrics."
            )
    lines += ["", "The full tables and figures are in [report.md](report.md).", ""]
    path = out / "summary.md"
    path.write_text("\n".join(lines), encoding="utf-8")
    return path, extra
