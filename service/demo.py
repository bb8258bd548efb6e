"""The dissertation's experiment (chapters 5–6) on a real terrain, end to end.

A fresh copy of the Altona OSM terrain with its route configurations; per configuration one
A* run (category BOT) and `seeds` IIA* runs (category IIA); every run followed into
observations (algorithm.md §6); metrics (SQL); per-category statistics and intervals; assessment
against the published human bands and, when human runs are loaded (`humans`, a manifest of
observation logs), against bands computed from them; the report of `service.report`; and
`summary.md`, which says in plain words how A* and IIA* compare.
"""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import psycopg

from service.db import connect
from service.demo_data import ATTRIBUTION, DEMO_TERRAINS
from service.planner.params import IIAParams
from service.routing import RouteRequest, plan_and_store
from service.settings import Settings
from service.stats.assess import classification_table
from service.stats.bands import VALIDATED_METRICS, published_profile, reference_profile
from service.stats.descriptive import category_statistics, default_groups, values_by_category
from service.stats.hypothesis_tests import mann_whitney
from service.terrains import terrain_id

Progress = Callable[[str, int, int], None]
METRIC_NAMES = {"cd": "CD", "ccd": "CCD", "nrd_r": "NRD R", "hrl": "HRL", "mcdd": "MCDD"}


@dataclass
class DemoOptions:
    out: Path = Path("demo-report")
    terrain: str = "demo-altona"
    seeds: int = 30
    base_seed: int = 2013
    configs: int | None = None  # the first N route configurations; None: all
    params: IIAParams = field(default_factory=IIAParams)
    humans: Path | None = None  # manifest of human observation logs (loaders.observation_files)
    workers: int = 2  # connections planning and following in parallel
    settings: Settings = field(default_factory=Settings)


@dataclass
class DemoResult:
    terrain: str
    configs: list[str]
    runs: dict[str, int]
    files: list[Path]
    summary: Path
    seconds: dict[str, float]


def _noop(_: str, __: int, ___: int) -> None:
    return None


def prepare_terrain(conn: psycopg.Connection, name: str) -> list[str]:
    """(Re)load the Altona terrain and its route configurations as `name`; their names."""
    from loaders.configs import load_configs
    from loaders.osm import load_osm

    altona = next(d for d in DEMO_TERRAINS if d.name == "altona")
    assert altona.configs is not None
    conn.commit()
    load_osm(conn, name, altona.osm, replace=True)
    load_configs(conn, name, altona.configs)
    conn.commit()
    rows = conn.execute(
        "SELECT name FROM iia.route_config WHERE terrain_id = %s ORDER BY name",
        (terrain_id(conn, name),),
    ).fetchall()
    return [str(r[0]) for r in rows]


def plan_and_follow(
    conn: psycopg.Connection, terrain: str, request: RouteRequest, follow_seed: int
) -> int:
    """Plan one route, store it, follow it into observations; the run id."""
    from service.follow import follow_run

    run = plan_and_store(conn, terrain, request)
    conn.commit()
    follow_run(conn, int(run["run_id"]), seed=follow_seed)
    return int(run["run_id"])


def plan_all(opts: DemoOptions, tasks: list[RouteRequest], progress: Progress) -> None:
    """Plan and follow every task on `opts.workers` connections in parallel. Each route
    depends only on its own request and seed, so the results do not depend on the order."""
    pending = queue.SimpleQueue[RouteRequest]()
    for task in tasks:
        pending.put(task)
    lock = threading.Lock()
    done = [0]
    failures: list[BaseException] = []

    def worker() -> None:
        with connect(opts.settings) as conn:
            while not failures:
                try:
                    task = pending.get_nowait()
                except queue.Empty:
                    return
                try:
                    plan_and_follow(conn, opts.terrain, task, task.seed or 0)
                except BaseException as exc:  # re-raised in the caller's thread
                    failures.append(exc)
                    return
                with lock:
                    done[0] += 1
                    progress("routes", done[0], len(tasks))

    threads = [threading.Thread(target=worker) for _ in range(max(1, opts.workers))]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    if failures:
        raise failures[0]


def run_demo(conn: psycopg.Connection, opts: DemoOptions, progress: Progress = _noop) -> DemoResult:
    """Run the whole experiment; deterministic for the same options."""
    from service.report import write_report

    seconds: dict[str, float] = {}
    t0 = time.perf_counter()
    configs = prepare_terrain(conn, opts.terrain)
    if opts.configs is not None:
        configs = configs[: opts.configs]
    seconds["terrain"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    total = len(configs) * (1 + opts.seeds)
    # A* first, on this connection: it also fills the terrain's component cache once.
    for k, c in enumerate(configs, start=1):
        plan_and_follow(conn, opts.terrain, RouteRequest(config=c, algorithm="astar"), 0)
        progress("routes", k, total)
    tasks = [
        RouteRequest(config=c, algorithm="iia", seed=opts.base_seed + i, params=opts.params)
        for c in configs
        for i in range(opts.seeds)
    ]
    runs = {"BOT": len(configs), "IIA": len(tasks)}
    plan_all(opts, tasks, lambda stage, done, _: progress(stage, len(configs) + done, total))
    seconds["plan_and_follow"] = time.perf_counter() - t0

    if opts.humans is not None:
        t0 = time.perf_counter()
        runs["human"] = load_humans(conn, opts.terrain, opts.humans)
        seconds["humans"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    out = Path(opts.out)
    files = write_report(conn, opts.terrain, out)
    summary = write_summary(conn, opts, configs, runs, out)
    conn.commit()
    seconds["report"] = time.perf_counter() - t0
    return DemoResult(opts.terrain, configs, runs, [*files, summary], summary, seconds)


def load_humans(conn: psycopg.Connection, terrain: str, manifest: Path) -> int:
    """Load human runs from a manifest of observation logs; how many were stored."""
    from loaders.observation_files import load_jobs, read_manifest
    from loaders.observation_files import terrain as terrain_of
    from loaders.observations import RunMeta

    result = load_jobs(conn, terrain_of(conn, terrain), read_manifest(manifest, RunMeta("H1")))
    return sum(1 for r in result.runs if r.status == "stored")


def _fmt(v: float | None, digits: int = 3) -> str:
    return "–" if v is None else f"{v:.{digits}g}"


def write_summary(
    conn: psycopg.Connection,
    opts: DemoOptions,
    configs: list[str],
    runs: dict[str, int],
    out: Path,
) -> Path:
    """`summary.md`: the comparison of A* and IIA* in plain words, with the key numbers."""
    tid = terrain_id(conn, opts.terrain)
    groups = [g for g in default_groups(conn, [tid], unions=False)]
    stats = category_statistics(conn, [tid], groups, metrics=list(VALIDATED_METRICS))
    by = {(r["category"], r["metric"]): r for r in stats}
    published = published_profile()
    counts = classification_table(conn, [tid], published)
    verdicts = {r["category"]: r for r in counts if r["metric"] == "combined"}
    values = values_by_category(conn, [tid], list(VALIDATED_METRICS))
    lines = [
        f"# IIA* against A* on {opts.terrain}",
        "",
        f"Terrain: the Altona OpenStreetMap extract ({ATTRIBUTION}); {len(configs)} route "
        f"configurations; {runs['BOT']} A* runs (category BOT) and {runs['IIA']} IIA* runs "
        f"(category IIA, {opts.seeds} seeds per configuration, seeds {opts.base_seed}–"
        f"{opts.base_seed + opts.seeds - 1}); every run followed at the terrain's walking speed "
        "with a sample every 250 ms. IIA* parameters: "
        + ", ".join(f"{k}={v}" for k, v in opts.params.model_dump().items() if v is not None)
        + " (None = the dissertation's defaults converted to metres).",
        "",
        "| metric | A* mean | A* 95 % interval | IIA* mean | IIA* 95 % interval "
        "| Mann–Whitney p (IIA* vs A*) |",
        "|---|---|---|---|---|---|",
    ]
    for m in VALIDATED_METRICS:
        a, i = by.get(("BOT", m), {}), by.get(("IIA", m), {})
        p: Any = None
        va, vi = values.get("BOT", {}).get(m, []), values.get("IIA", {}).get(m, [])
        if va and vi:
            p = mann_whitney(vi, va)["p_value"]

        def iv(r: dict[str, Any]) -> str:
            x = r.get("interval") or {}
            return f"{_fmt(x.get('lower'))} – {_fmt(x.get('upper'))}" if "lower" in x else "–"

        lines.append(
            f"| {METRIC_NAMES[m]} | {_fmt(a.get('mean'))} | {iv(a)} | {_fmt(i.get('mean'))} "
            f"| {iv(i)} | {_fmt(p, 2)} |"
        )
    lines += [
        "",
        "Intervals as the dissertation's §5.4: for CD the Wilcoxon signed-rank interval of the median (of the"
        " pseudo-median, which lies below the mean of a right-skewed sample), for the others"
        " the one-sample t interval of the mean.",
        "",
        "## In plain words",
        "",
    ]
    lines += plain_words(by, verdicts, published.bands)
    if runs.get("human"):
        ref = reference_profile(conn, [tid])
        ref_counts = classification_table(conn, [tid], ref)
        lines += ["", f"Against bands computed from the {runs['human']} loaded human runs:"]
        for r in ref_counts:
            if r["metric"] == "combined":
                lines.append(
                    f"- {r['category']}: {r['assessed_human']} assessed human, "
                    f"{r['assessed_non_human']} not human"
                )
    lines += ["", "The full tables and figures are in [report.md](report.md).", ""]
    path = out / "summary.md"
    path.write_text("\n".join(lines), encoding="utf-8")
    return path


def _inside_of(band: Any) -> Callable[[float], str]:
    def inside(v: float) -> str:
        return "inside" if band.lower <= v <= band.upper else "outside"

    return inside


def plain_words(
    by: dict[tuple[str, str], dict[str, Any]],
    verdicts: dict[str, dict[str, Any]],
    bands: dict[str, Any],
) -> list[str]:
    """Sentences comparing A* and IIA* on each validated metric and on the verdict."""
    out = []
    cd_a, cd_i = by.get(("BOT", "cd"), {}).get("mean"), by.get(("IIA", "cd"), {}).get("mean")
    if cd_a is not None and cd_i is not None:
        out.append(
            f"- A* walks {cd_a:.2f} times the straight-line distance on average; IIA* walks "
            f"{cd_i:.2f} times it, {cd_i / cd_a:.1f}× as far: IIA* re-plans from what it can see "
            "and wanders, A* knows the whole graph and takes the shortest path."
        )
    for m, what in (
        ("ccd", "turns in total (CCD, radians)"),
        ("nrd_r", "keeps one direction (NRD R; 1 = always the same heading)"),
        ("hrl", "keeps a heading for long runs (HRL)"),
    ):
        a, i = by.get(("BOT", m), {}).get("mean"), by.get(("IIA", m), {}).get("mean")
        band = bands.get(m)
        if a is None or i is None:
            continue
        where = ""
        if band is not None:
            inside = _inside_of(band)
            where = (
                f" The human band is {band.lower:g}–{band.upper:g}: A*'s mean is "
                f"{inside(a)} it, IIA*'s {inside(i)}."
            )
        out.append(f"- How much a route {what}: A* {a:.3g}, IIA* {i:.3g}.{where}")
    for cat, label in (("BOT", "A*"), ("IIA", "IIA*")):
        v = verdicts.get(cat)
        if v:
            n = v["assessed_human"] + v["assessed_non_human"] + v.get("unassessed", 0)
            out.append(
                f"- Against the dissertation's published human bands, {v['assessed_human']} of "
                f"{n} {label} runs are assessed human on all four validated metrics."
            )
    out.append(
        "- On a real street network much larger than the dissertation's game maps, the "
        "dissertation's parameters let IIA* wander far before the destination comes within "
        "TD; goal awareness (`goal_weight`) and calibration to human runs narrow that."
    )
    return out
