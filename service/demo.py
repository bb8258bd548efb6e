"""The dissertation's experiment (chapters 5–6) on a real terrain, end to end, beside the
realistic walker and real GPS walks.

A fresh copy of the Altona OSM terrain with its route configurations; per configuration one
A* run (category BOT), `dissertation_seeds` runs of the dissertation's IIA* (category IIA,
walked by its constant-speed follower) and `seeds` runs of the shipped realistic profile
(category REALISTIC, walked and recorded as its locomotion and sensor say); the shipped
GPS walks on their trace-only terrains, cut into legs (`service.demo_data`); metrics
(SQL); per-category statistics; assessment against the published bands; the report of
`service.report`; and `summary.md` (`service.demo_summary`), which compares the three
generators with each other and, through the same measurement, with the real walks.

Where the time goes (measured, docs/guide.md §10): nearly all of it in planning the
dissertation's IIA*, which wanders for dozens of segments on a city network (about two
seconds a route); hence fewer of those runs than of the realistic ones, whose patience
ends the wandering.
"""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import psycopg

from service.calibration.inmemory import (
    CONSTANT,
    Measurer,
    TerrainUnits,
    Walker,
    constant_walker,
)
from service.calibration.objective import comparable
from service.db import connect, end_read
from service.demo_data import (
    DEMO_TERRAINS,
    REALISTIC_PROFILE,
    ensure_demo_walks,
    ensure_shipped_profiles,
)
from service.planner.params import IIAParams
from service.routing import RouteRequest, plan_and_store
from service.settings import Settings
from service.terrains import terrain_id

Progress = Callable[[str, int, int], None]
#: Category of the realistic profile's runs.
REALISTIC = "REALISTIC"
#: The bots' (A*, the dissertation's IIA*) sampling interval in the demo: once a second, as
#: the GPS walks they are compared with and the realistic walker's sensor record. The
#: dissertation sampled every 250 ms; on a city network its IIA* wanders for hours, and
#: four times the samples cost four times to store, measure and draw while changing CD not
#: at all and the heading metrics little (docs/guide.md §10).
BOT_DT_MS = 1000


@dataclass
class DemoOptions:
    out: Path = Path("demo-report")
    terrain: str = "demo-altona"
    seeds: int = 10  # realistic runs per configuration
    dissertation_seeds: int = 3  # dissertation IIA* runs per configuration
    base_seed: int = 2013
    configs: int | None = None  # the first N route configurations; None: all
    # the dissertation's IIA*: its defaults, patience off (on by default on real terrains)
    params: IIAParams = field(default_factory=lambda: IIAParams(patience_mode="off"))
    profile: str = REALISTIC_PROFILE
    walks: bool = True  # compare with the shipped GPS walks
    humans: Path | None = None  # manifest of human observation logs (loaders.observation_files)
    bot_dt_ms: int = BOT_DT_MS  # how often A* and the dissertation's IIA* are sampled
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
    #: the comparable metrics of the runs by category, as compared with the walks
    measured: dict[str, list[dict[str, float]]] = field(default_factory=dict)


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


@dataclass(frozen=True)
class Task:
    """One demo run: what to plan, its category and how to follow it (`dissertation`: with
    the constant-speed bot; else as the profile it was planned with says)."""

    request: RouteRequest
    category: str
    follow_seed: int
    dissertation: bool = False
    dt_ms: int = BOT_DT_MS  # the bot's sampling interval


@dataclass
class Measured:
    """The comparable metrics of the demo's runs by category, measured in memory as they
    are generated (`service.demo_summary` compares them with the real walks)."""

    measurer: Measurer
    walkers: dict[str, Walker]
    found: dict[str, dict[tuple[str, int], dict[str, float]]] = field(default_factory=dict)
    lock: threading.Lock = field(default_factory=threading.Lock)

    @property
    def rows(self) -> dict[str, list[dict[str, float]]]:
        """The metrics by category, in the order of (configuration, seed): the same order
        whichever worker finished first, so the comparison is deterministic."""
        return {c: [found[k] for k in sorted(found)] for c, found in self.found.items()}

    def add(self, conn: psycopg.Connection, run_id: int, task: Task) -> None:
        """Walk the run's stored route again in memory, exactly as it was followed (the same
        walker, sensor and seed: the stored trace, without reading it back), and measure it."""
        row = conn.execute(
            "SELECT t.unit_m, t.walk_speed, (SELECT array_agg(ARRAY[ST_X(d.geom), ST_Y(d.geom),"
            " coalesce(ST_Z(d.geom), 0)] ORDER BY d.path) FROM ST_DumpPoints(r.geom) d),"
            " ST_X(s.geom), ST_Y(s.geom), ST_Z(s.geom), ST_X(e.geom), ST_Y(e.geom), ST_Z(e.geom)"
            " FROM iia.run r JOIN iia.terrain t ON t.id = r.terrain_id"
            " JOIN iia.route_config c ON c.id = r.route_config_id"
            " JOIN iia.navpoint s ON s.id = c.start_id JOIN iia.navpoint e ON e.id = c.dest_id"
            " WHERE r.id = %s",
            (run_id,),
        ).fetchone()
        end_read(conn)
        assert row is not None
        units = TerrainUnits(float(row[0]), float(row[1]))
        assert task.category in self.walkers
        trace = self.walkers[task.category](np.asarray(row[2], float), units, task.follow_seed)
        ends = ((row[3], row[4], row[5]), (row[6], row[7], row[8]))
        values = comparable(self.measurer(trace, ends, units.unit_m), units.unit_m)
        key = (task.request.config or "", task.request.seed or 0)
        with self.lock:
            self.found.setdefault(task.category, {})[key] = values


def plan_and_follow(
    conn: psycopg.Connection, terrain: str, task: Task, measured: Measured | None = None
) -> int:
    """Plan one route, store it, follow it into observations (and measure it into
    `measured`); the run id. The dissertation's runs (A*, IIA* without a profile) are
    walked by the constant-speed bot; a profile's runs as their profile says."""
    from service.follow import follow_run

    run = plan_and_store(conn, terrain, task.request)
    run_id = int(run["run_id"])
    if task.category != run["category"]:
        conn.execute("UPDATE iia.run SET category = %s WHERE id = %s", (task.category, run_id))
    conn.commit()  # the demo's connection (its boundary): the run and the component cache
    if task.dissertation:
        follow_run(conn, run_id, seed=task.follow_seed, locomotion=CONSTANT, dt_ms=task.dt_ms)
    else:
        follow_run(conn, run_id, seed=task.follow_seed)
    if measured is not None and task.category in measured.walkers:
        measured.add(conn, run_id, task)
    return run_id


def plan_all(
    opts: DemoOptions,
    tasks: list[Task],
    progress: Progress,
    offset: int = 0,
    measured: Measured | None = None,
) -> None:
    """Plan and follow every task on `opts.workers` connections in parallel. Each route
    depends only on its own request and seed, so the results do not depend on the order."""
    pending = queue.SimpleQueue[Task]()
    for task in tasks:
        pending.put(task)
    lock = threading.Lock()
    done = [0]
    failures: list[BaseException] = []
    total = offset + len(tasks)

    def worker() -> None:
        with connect(opts.settings) as conn:
            while not failures:
                try:
                    task = pending.get_nowait()
                except queue.Empty:
                    return
                try:
                    plan_and_follow(conn, opts.terrain, task, measured)
                except BaseException as exc:  # re-raised in the caller's thread
                    failures.append(exc)
                    return
                with lock:
                    done[0] += 1
                    progress("routes", offset + done[0], total)

    threads = [threading.Thread(target=worker) for _ in range(max(1, opts.workers))]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    if failures:
        raise failures[0]


def demo_walkers(dt_ms: int = BOT_DT_MS) -> dict[str, Walker]:
    """The categories measured as they are generated, and how they are walked: the
    dissertation's IIA* by the bot once a second, as followed (A* and the realistic
    profile get runs of their own beside the walks, `service.demo_summary`)."""
    return {"IIA": constant_walker(dt_ms=dt_ms)}


def demo_tasks(opts: DemoOptions, configs: list[str]) -> list[Task]:
    """The IIA* runs of the demo: the realistic profile's and the dissertation's, by seed."""
    tasks = []
    for c in configs:
        for i in range(opts.seeds):
            seed = opts.base_seed + i
            req = RouteRequest(config=c, algorithm="iia", seed=seed, profile=opts.profile)
            tasks.append(Task(req, REALISTIC, seed))
        for i in range(opts.dissertation_seeds):
            seed = opts.base_seed + i
            req = RouteRequest(config=c, algorithm="iia", seed=seed, params=opts.params)
            tasks.append(Task(req, "IIA", seed, dissertation=True, dt_ms=opts.bot_dt_ms))
    return tasks


def run_demo(conn: psycopg.Connection, opts: DemoOptions, progress: Progress = _noop) -> DemoResult:
    """Run the whole experiment; deterministic for the same options."""
    from service.demo_summary import write_summary
    from service.report import write_report

    seconds: dict[str, float] = {}
    t0 = time.perf_counter()
    configs = prepare_terrain(conn, opts.terrain)
    if opts.configs is not None:
        configs = configs[: opts.configs]
    ensure_shipped_profiles(conn)
    seconds["terrain"] = time.perf_counter() - t0

    walks: list[str] = []
    if opts.walks:
        t0 = time.perf_counter()
        walks = ensure_demo_walks(conn)
        seconds["walks"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    tasks = demo_tasks(opts, configs)
    total = len(configs) + len(tasks)
    from service.demo_summary import demo_measurer

    measured = Measured(demo_measurer(), demo_walkers(opts.bot_dt_ms)) if walks else None
    # A* first, on this connection: it also fills the terrain's component cache once.
    for k, c in enumerate(configs, start=1):
        astar = Task(
            RouteRequest(config=c, algorithm="astar"), "BOT", 0, True, dt_ms=opts.bot_dt_ms
        )
        plan_and_follow(conn, opts.terrain, astar, measured)
        progress("routes", k, total)
    plan_all(opts, tasks, progress, len(configs), measured)
    runs = {"BOT": len(configs)}
    for t in tasks:
        runs[t.category] = runs.get(t.category, 0) + 1
    seconds["plan_and_follow"] = time.perf_counter() - t0

    if opts.humans is not None:
        t0 = time.perf_counter()
        runs["human"] = load_humans(conn, opts.terrain, opts.humans)
        seconds["humans"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    out = Path(opts.out)
    files = write_report(conn, opts.terrain, out)
    seconds["report"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    summary, extra = write_summary(conn, opts, configs, runs, walks, measured, out)
    conn.commit()
    seconds["summary"] = time.perf_counter() - t0
    rows = {} if measured is None else measured.rows
    return DemoResult(
        opts.terrain, configs, runs, [*files, *extra, summary], summary, seconds, rows
    )


def load_humans(conn: psycopg.Connection, terrain: str, manifest: Path) -> int:
    """Load human runs from a manifest of observation logs; how many were stored."""
    from loaders.observation_files import load_jobs, read_manifest
    from loaders.observation_files import terrain as terrain_of
    from loaders.observations import RunMeta

    result = load_jobs(conn, terrain_of(conn, terrain), read_manifest(manifest, RunMeta("H1")))
    return sum(1 for r in result.runs if r.status == "stored")
