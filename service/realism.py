"""Can you tell them apart? Generators against the human walks of a category.

`realism_report` generates, beside every human walk (on any terrain, see
`service.calibration.walks`), `runs_per_walk` runs of each generator on the report's
terrain — A* and the dissertation's IIA*, both walked by the dissertation's constant-speed
follower, and each named parameter profile — plans them with pgRouting, walks and measures
them in memory through the same measurement as the humans, and compares them with the
humans (`service.realism_stats.compare`): per metric the KS and Anderson–Darling distances,
the per-metric classifier AUC and the shares inside the dissertation's CI bands and inside
the tolerance bands; the classifier AUC with its confidence interval over all metrics; and
the humans' own leave-one-out share as the ceiling. Nothing is stored.

`stored_realism` compares runs already stored on a terrain (the report's realism table).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import psycopg
from psycopg.rows import dict_row

from service.calibration.factory import Connect, RunFactory, RunSpec, run_factory
from service.calibration.inmemory import Measurer, RouteWalker, Walker, constant_walker
from service.calibration.objective import comparable
from service.calibration.pairs import Pair, pairs_for
from service.calibration.walks import Walk, load_walks, recording_interval, usable
from service.db import end_read
from service.errors import InvalidInput
from service.metric_catalogue import label as metric_label
from service.planner.params import IIAParams
from service.profiles import get_param_profile
from service.realism_stats import FEATURES, compare, human_ceiling, inside_shares, matrix
from service.stats.bands import Band, bands_from_values
from service.terrains import terrain_by_id

Rows = Sequence[Mapping[str, float]]
#: The dissertation's IIA*: its defaults and no patience (on every terrain).
DISSERTATION = IIAParams(patience_mode="off")


def ci_bands(category: str, human: Rows) -> dict[str, Band]:
    """The dissertation's bands (the 95 % interval of the mean or median, the dissertation's methods, docs/statistics.md)
    of the human values of the compared metrics."""
    values = {category: {m: [float(r[m]) for r in human] for m in FEATURES}}
    bands, _ = bands_from_values(values, categories=(category,), metrics=FEATURES)
    return bands


def compare_generators(
    category: str,
    human: Rows,
    generated: Sequence[tuple[str, Rows, dict[str, Any]]],
    *,
    seed: int = 0,
    repeats: int = 10,
) -> dict[str, Any]:
    """The comparison of each (label, metric rows, extra) with the human rows: bands of
    both kinds, the humans' ceiling and one entry per generator."""
    h = matrix(human)
    bands = ci_bands(category, human)
    ceiling = human_ceiling(h)
    out = []
    for label, rows, extra in generated:
        entry = compare(h, matrix(rows), ci_bands=bands, seed=seed, repeats=repeats)
        out.append({"generator": label, **extra, **entry})
    _, humans_in_ci = inside_shares(h, bands)
    return {
        "features": list(FEATURES),
        "ci_bands": {m: [b.lower, b.upper] for m, b in bands.items()},
        "humans_in_all_ci_bands": humans_in_ci,
        "tolerance": ceiling,
        "generators": out,
    }


def profile_generator(
    conn: psycopg.Connection, factory: RunFactory, name: str, walker: Walker | None = None
) -> RunSpec:
    """The generator of a stored parameter profile: its IIA* parameters on the factory's
    terrain, walked by `walker`, else by the profile's locomotion and sensor (the terrain's
    walker when it has none), as `iia follow` walks the profile's runs."""
    from service.locomotion import terrain_locomotion
    from service.profiles import merge_params, profile_walk, usable_profile

    stored = usable_profile(conn, name, factory.tid)
    params = merge_params(stored, IIAParams())
    loco, sensor = profile_walk(stored)
    end_read(conn)
    if walker is None:
        walker = RouteWalker(
            terrain_locomotion(loco, factory.real_world, factory.units.unit_m), sensor
        )
    return RunSpec(f"profile {name}", factory.resolve(params), walker)


def heldout_walks(conn: psycopg.Connection, profile: str) -> list[int]:
    """The run ids of the walks a calibrated profile held out (InvalidInput if none)."""
    fit = get_param_profile(conn, profile).get("fit") or {}
    end_read(conn)
    held = fit.get("walks_heldout") or []
    if not held:
        raise InvalidInput(f"profile {profile!r} has no held-out walks", field="heldout_of")
    return [int(i) for i in held]


def load_humans(
    conn: psycopg.Connection,
    terrains: Sequence[str],
    category: str,
    measurer: Measurer,
    *,
    configs: Sequence[str] | None = None,
    walks: Sequence[int] | None = None,
) -> list[Walk]:
    """The usable walks of `category` on `terrains` (only the run ids `walks` if given)."""
    humans = [w for t in terrains for w in load_walks(conn, t, category, measurer, configs=configs)]
    if walks is not None:
        wanted = set(walks)
        humans = [w for w in humans if w.run_id in wanted]
    return usable(humans)[0]


def beside(
    conn: psycopg.Connection,
    factory: RunFactory,
    humans: Sequence[Walk],
    gens: Sequence[RunSpec],
    runs_per_walk: int,
    seed: int,
    measurer: Measurer,
) -> tuple[list[Walk], list[tuple[str, Rows, dict[str, Any]]], list[Pair]]:
    """Each generator's runs beside the human walks, as calibration places them (the walks'
    configurations, or pairs matched by straight line), walked and measured in memory: the
    walks that found pairs, (label, metric rows, params and walker) per generator, the
    pairs."""
    pairs, unmatched = pairs_for(conn, factory.db, humans, runs_per_walk, seed)
    matched = [w for w in humans if w not in unmatched]
    if len(matched) < 2:
        raise InvalidInput("fewer than 2 human walks to compare with", field="walks")
    mine = _pairs_of(pairs, matched)
    out: list[tuple[str, Rows, dict[str, Any]]] = []
    for g in gens:
        rows = factory.measure(g, mine, seed, measurer)
        extra: dict[str, Any] = {"params": None if g.params is None else g.params.as_dict()}
        extra["walker"] = g.walker.describe()
        out.append((g.label, rows, extra))
    return matched, out, mine


def realism_report(
    conn: psycopg.Connection,
    terrain: str,
    category: str,
    profiles: Sequence[str] = (),
    *,
    human_terrains: Sequence[str] = (),
    runs_per_walk: int = 2,
    seed: int = 0,
    configs: Sequence[str] | None = None,
    measurer: Measurer | None = None,
    walker: Walker | None = None,
    walks: Sequence[int] | None = None,
    repeats: int = 10,
    connect: Connect | None = None,
    workers: int = 1,
    figure: Path | None = None,
) -> dict[str, Any]:
    """A*, the dissertation's IIA* and each profile against the category's human walks
    (only the run ids `walks` when given); nothing is stored. `figure`: also draw the
    distributions there (PNG)."""
    measurer = measurer or Measurer()
    terrains = list(human_terrains or [terrain])
    with run_factory(conn, terrain, connect=connect, workers=workers) as factory:
        found = load_humans(conn, terrains, category, measurer, configs=configs, walks=walks)
        dissertation = constant_walker(recording_interval(found))
        gens = [
            RunSpec("A*", None, dissertation),
            RunSpec("IIA* (dissertation)", factory.resolve(DISSERTATION), dissertation),
        ]
        gens += [profile_generator(conn, factory, name, walker) for name in profiles]
        humans, generated, pairs = beside(conn, factory, found, gens, runs_per_walk, seed, measurer)
        seconds = dict(factory.seconds)
    human_rows = [w.metrics for w in humans]
    out = compare_generators(category, human_rows, generated, seed=seed, repeats=repeats)
    if figure is not None:
        from service.report.realism_figures import distribution_figure

        distribution_figure(
            human_rows, [(label, rows) for label, rows, _ in generated], out, figure
        )
    return {
        "terrain": terrain,
        "human_category": category,
        "human_terrains": terrains,
        "measurement": measurer.name,
        "human_runs": len(humans),
        "unmatched": sorted({w.run_id for w in found} - {w.run_id for w in humans}),
        "pairs": "route configuration" if all(p.config_id for p in pairs) else "SL-matched",
        "runs_per_walk": runs_per_walk,
        "seed": seed,
        **out,
        "samples": {
            "humans": human_rows,
            "generated": {label: rows for label, rows, _ in generated},
        },
        "seconds": seconds,
    }


def _pairs_of(pairs: Sequence[Pair], walks: Sequence[Walk]) -> list[Pair]:
    keep = {w.run_id for w in walks}
    return [p for p in pairs if p.walk in keep]


def stored_samples(
    conn: psycopg.Connection, tid: int, humans: Sequence[str] = ("H1", "H2", "H3", "H4")
) -> tuple[list[dict[str, float]], dict[str, list[dict[str, float]]]] | None:
    """The comparable metrics of a terrain's stored human runs and of its stored generated
    runs by generator (BOT as A*; IIA by the profile it was planned with); None when there
    are fewer than 2 human runs or no generated ones."""
    unit_m = terrain_by_id(conn, tid).unit_m
    with conn.cursor(row_factory=dict_row) as cur:
        rows = cur.execute(
            "SELECT m.*, r.params->>'profile' AS profile FROM iia_api.run_metrics m"
            " JOIN iia.run r ON r.id = m.run_id WHERE m.terrain_id = %s ORDER BY m.run_id",
            (tid,),
        ).fetchall()
    human: list[dict[str, float]] = []
    groups: dict[str, list[dict[str, float]]] = {}
    for r in rows:
        values = comparable(r, unit_m)
        if r["category"] in humans:
            human.append(values)
        elif r["category"] in ("BOT", "IIA"):
            label = "A*" if r["category"] == "BOT" else f"IIA* {r['profile'] or 'default'}"
            groups.setdefault(label, []).append(values)
    if len(human) < 2 or not groups:
        return None
    return human, groups


def stored_realism(conn: psycopg.Connection, tid: int) -> dict[str, Any] | None:
    """`compare_generators` of the stored runs of a terrain (`stored_samples`), or None."""
    found = stored_samples(conn, tid)
    if found is None:
        return None
    human, groups = found
    generated: list[tuple[str, Rows, dict[str, Any]]] = [(g, groups[g], {}) for g in sorted(groups)]
    return compare_generators("human", human, generated, repeats=5)


def realism_rows(found: Mapping[str, Any]) -> list[dict[str, Any]]:
    """One flat row per generator: AUC with its interval, the giveaway metric, KS and AD
    per metric, the shares inside all bands of each kind."""
    rows = []
    for e in found["generators"]:
        auc = e["auc"] or {}
        row: dict[str, Any] = {
            "generator": e["generator"],
            "runs": e["runs"],
            "auc": auc.get("auc"),
            "auc_ci": None if not auc else f"{auc['lower']:.2f}–{auc['upper']:.2f}",
            "giveaway": e["giveaway"],
        }
        for m in FEATURES:
            row[f"ks_{m}"] = e["metrics"][m]["ks"]
        for m in FEATURES:
            row[f"ad_{m}"] = e["metrics"][m]["ad"]
        row["in_tolerance_bands"] = e["in_all_tolerance_bands"]
        row["in_ci_bands"] = e["in_all_ci_bands"]
        rows.append(row)
    return rows


def realism_note(ceiling: float | None, what: str) -> str:
    """The explanation under a realism table."""
    return (
        f"{what}: classifier AUC (cross-validated logistic regression on the standardised"
        " metrics and their squares; 0.5: indistinguishable, 1: always told apart) with its"
        " 95 % interval, the metric whose own AUC is highest (giveaway), KS and"
        " Anderson–Darling distances per metric (ccd_per_sl = CCD per metre of straight"
        " line), and the shares of runs inside all tolerance bands (the central 95 % of the"
        " human runs; the humans' own leave-one-out share, the ceiling, is "
        + ("–" if ceiling is None else f"{ceiling:.2f}")
        + ") and inside all CI bands (the dissertation's intervals; docs/calibration.md)."
    )


def realism_section(conn: psycopg.Connection, tid: int, out_dir: Path) -> tuple[Any, list[Path]]:
    """The report's realism table (a `service.report.tables.Table`) of the stored runs and
    its figure `realism.png`; (None, []) when `stored_samples` has nothing to compare."""
    from service.report.realism_figures import distribution_figure
    from service.report.tables import Table

    samples = stored_samples(conn, tid)
    if samples is None:
        return None, []
    human, groups = samples
    generated: list[tuple[str, Rows, dict[str, Any]]] = [(g, groups[g], {}) for g in sorted(groups)]
    found = compare_generators("human", human, generated, repeats=5)
    rows = realism_rows(found)
    note = realism_note(
        found["tolerance"]["leave_one_out_all"],
        "Stored generated runs against the stored human runs (H1-H4)",
    )
    table = Table("realism", "Realism of the generated runs", list(rows[0]), rows, note)
    figure = distribution_figure(
        human, [(g, groups[g]) for g in sorted(groups)], found, out_dir / "realism.png"
    )
    return table, [figure]


#: Short names of the compared metrics (tables).
FEATURE_NAMES = {m: metric_label(m) for m in FEATURES}


def realism_markdown(found: Mapping[str, Any]) -> list[str]:
    """`compare_generators`' result as a Markdown table: per generator its runs, the AUC with
    its interval, the giveaway metric, the KS distance per metric and the share inside all
    tolerance bands."""

    def pct(v: float | None) -> str:
        return "–" if v is None else f"{100 * v:.0f} %"

    lines = [
        "| generator | runs | AUC [95 % interval] | given away by | "
        + " | ".join(f"KS {n}" for n in FEATURE_NAMES.values())
        + " | inside all tolerance bands |",
        "|---" * (5 + len(FEATURE_NAMES)) + "|",
    ]
    for g in found["generators"]:
        auc = g["auc"]
        a = "–" if auc is None else f"{auc['auc']:.2f} [{auc['lower']:.2f}–{auc['upper']:.2f}]"
        ks = " | ".join(
            "–" if g["metrics"][m]["ks"] is None else f"{g['metrics'][m]['ks']:.2f}"
            for m in FEATURE_NAMES
        )
        giveaway = FEATURE_NAMES.get(g["giveaway"] or "", "–")
        lines.append(
            f"| {g['generator']} | {g['runs']} | {a} | {giveaway} | {ks}"
            f" | {pct(g['in_all_tolerance_bands'])} |"
        )
    return lines
