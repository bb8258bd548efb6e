"""The run factory: plans with pgRouting, follows and measures in memory.

Planning goes through the planner functions (`plan_iia`, `plan_astar`) on one connection per
worker; nothing is stored. Plans are cached by (start, destination, planning seed, resolved
parameters): a plan is a deterministic function of exactly these (and of the terrain), so a
cache hit returns the very route a new plan would. The polyline is then walked by a walker
and measured by a `Measurer` in memory (`service.calibration.inmemory`). `store` writes the
runs of one run spec (the final profile's) as stored runs with observations.
"""

from __future__ import annotations

import threading
import time
from collections import OrderedDict
from collections.abc import Callable, Iterator, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import astuple, dataclass
from typing import Any

import numpy as np
import psycopg

from service.calibration.inmemory import Measurer, TerrainUnits, Walker
from service.calibration.objective import comparable
from service.calibration.pairs import Pair, run_seed
from service.db import end_read
from service.measure.trace import Trace
from service.planner.iia import Plan, plan_astar, plan_iia
from service.planner.params import IIAParams, ResolvedParams, resolve
from service.planner.queries import PlannerDb
from service.runs import store_run
from service.terrains import find_terrain

#: Plans kept in the cache (polylines; the oldest are dropped first).
CACHE_PLANS = 50_000
Connect = Callable[[], psycopg.Connection]


@dataclass(frozen=True)
class RunSpec:
    """How the factory makes a run (named `label` in reports): planned by A* (`params`
    None) or by IIA* with resolved parameters, and walked by `walker`."""

    label: str
    params: ResolvedParams | None
    walker: Walker


def _path(plan: Plan) -> np.ndarray:
    return np.asarray(plan.positions, dtype=float).reshape(-1, 3)


class RunFactory:
    """Plans (cached, on `workers` connections), walks and measures runs on one terrain."""

    def __init__(
        self,
        conn: psycopg.Connection,
        terrain: str,
        *,
        connect: Connect | None = None,
        workers: int = 1,
    ) -> None:
        self.conn = conn
        self.terrain = terrain
        found = find_terrain(conn, terrain)
        self.tid = found.id
        self.db = PlannerDb(conn, self.tid)
        self.units = TerrainUnits(self.db.frame.unit_m, found.walk_speed)
        self.real_world = self.db.frame.real_world
        end_read(conn)
        self.workers = max(1, workers if connect is not None else 1)
        self._connect = connect
        self._local = threading.local()
        self._extra: list[psycopg.Connection] = []
        self._lock = threading.Lock()
        self._pool: ThreadPoolExecutor | None = None
        self._cache: OrderedDict[tuple[Any, ...], np.ndarray] = OrderedDict()
        self.seconds = {"planning": 0.0, "following": 0.0, "measuring": 0.0}
        self.plans = 0
        self.cache_hits = 0

    def resolve(self, params: IIAParams) -> ResolvedParams:
        """`params` in this terrain's units, with its defaults (patience on a real-world
        terrain)."""
        return resolve(params, self.db.frame.unit_m, real_world=self.real_world)

    def close(self) -> None:
        """Stop the worker threads and close their connections."""
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None
        for c in self._extra:
            c.close()
        self._extra.clear()

    def _start_worker(self) -> None:
        assert self._connect is not None
        conn = self._connect()
        with self._lock:
            self._extra.append(conn)
        self._local.db = PlannerDb(conn, self.tid)
        conn.commit()  # the factory's own connection: it is its boundary

    def _thread_db(self) -> PlannerDb:
        """A worker thread's own connection, else the factory's."""
        db = getattr(self._local, "db", None)
        return self.db if db is None else db

    def plan(self, pair: Pair, params: ResolvedParams | None, seed: int) -> Plan:
        """The full plan of one generated run (not cached; for storing)."""
        db = self._thread_db()
        if params is None:
            plan = plan_astar(db, pair.start, pair.dest, pair.start_xyz, pair.dest_xyz)
        else:
            s = run_seed(seed, pair.key)
            plan = plan_iia(db, pair.start, pair.dest, pair.start_xyz, pair.dest_xyz, params, s)
        db.conn.commit()  # planning may fill the component cache: commit it, free its lock
        return plan

    def polyline(self, pair: Pair, params: ResolvedParams | None, seed: int) -> np.ndarray:
        """The planned polyline of one run, from the cache when planned before."""
        key = (
            pair.start,
            pair.dest,
            None if params is None else run_seed(seed, pair.key),
            None if params is None else astuple(params),
        )
        with self._lock:
            hit = self._cache.get(key)
            if hit is not None:
                self._cache.move_to_end(key)
                self.cache_hits += 1
                return hit
        t0 = time.perf_counter()
        path = _path(self.plan(pair, params, seed))
        with self._lock:
            self.seconds["planning"] += time.perf_counter() - t0
            self.plans += 1
            self._cache[key] = path
            while len(self._cache) > CACHE_PLANS:
                self._cache.popitem(last=False)
        return path

    def polylines(
        self, pairs: Sequence[Pair], params: ResolvedParams | None, seed: int
    ) -> list[np.ndarray]:
        """The polylines of every pair, planned on the workers in parallel (each plan depends
        only on its pair, parameters and seed, so the order does not matter)."""
        if self.workers == 1 or len(pairs) < 2:
            return [self.polyline(p, params, seed) for p in pairs]
        if self._pool is None:
            self._pool = ThreadPoolExecutor(self.workers, initializer=self._start_worker)
        return list(self._pool.map(lambda p: self.polyline(p, params, seed), pairs))

    def traces(self, gen: RunSpec, pairs: Sequence[Pair], seed: int) -> list[Trace]:
        """The walked traces of every pair (in memory)."""
        paths = self.polylines(pairs, gen.params, seed)
        t0 = time.perf_counter()
        out = [
            gen.walker(path, self.units, run_seed(seed, "walk/" + p.key))
            for p, path in zip(pairs, paths, strict=True)
        ]
        self.seconds["following"] += time.perf_counter() - t0
        return out

    def measure(
        self, gen: RunSpec, pairs: Sequence[Pair], seed: int, measurer: Measurer
    ) -> list[dict[str, float]]:
        """The comparable metrics of every pair's run, followed and measured in memory."""
        traces = self.traces(gen, pairs, seed)
        t0 = time.perf_counter()
        unit = self.units.unit_m
        rows = measurer.batch(traces, [(p.start_xyz, p.dest_xyz) for p in pairs], unit)
        out = [comparable(r, unit) for r in rows]
        self.seconds["measuring"] += time.perf_counter() - t0
        return out

    def store_plan(
        self,
        gen: RunSpec,
        pair: Pair,
        plan: Plan,
        seed: int,
        *,
        category: str,
        extra: Mapping[str, Any] | None = None,
    ) -> int:
        """Store `plan`, the run of `gen` on `pair` (`self.plan`), as a run with its segments
        and no observations, in the caller's transaction; the run id."""
        params: dict[str, Any] = {"algorithm": "astar" if gen.params is None else "iia"}
        if gen.params is not None:
            params.update(gen.params.as_dict())
        params.update(extra or {})
        run_id = store_run(
            self.conn,
            terrain_id=self.tid,
            srid=self.db.frame.srid,
            category=category,
            source="astar" if gen.params is None else "iia",
            route_config_id=pair.config_id,
            params=params,
            seed=None if gen.params is None else run_seed(seed, pair.key),
            plan=plan,
        )
        return run_id

    def store(
        self,
        gen: RunSpec,
        pairs: Sequence[Pair],
        seed: int,
        *,
        category: str,
        extra: Mapping[str, Any] | None = None,
    ) -> list[int]:
        """Store the runs of `gen` on `pairs` (plan, run, the walked observations), each pair
        in its own transaction; the run ids."""
        from loaders.observations import Row, RunWriter

        ids = []
        recorded = {**(extra or {}), "follow": gen.walker.describe()}
        for p in pairs:
            plan = self.plan(p, gen.params, seed)
            trace = gen.walker(_path(plan), self.units, run_seed(seed, "walk/" + p.key))
            with self.conn.transaction():
                run_id = self.store_plan(gen, p, plan, seed, category=category, extra=recorded)
                rows = (Row(k + 1, None, None, rec) for k, rec in enumerate(_records(trace)))
                writer = RunWriter(self.conn, self.tid, self.db.frame.srid, f"run {run_id}")
                writer.write(rows, next(rows), run_id, lambda n: None)
            ids.append(run_id)
        return ids


def _records(trace: Trace) -> Iterator[tuple[int, float, float, float, float, float, float, Any]]:
    yaw = trace.yaw
    for i in range(len(trace)):
        x, y, z = trace.xyz[i]
        vx, vy, vz = trace.v[i]
        yield (
            int(trace.t_ms[i]),
            float(x),
            float(y),
            float(z),
            float(vx),
            float(vy),
            float(vz),
            None if yaw is None else float(yaw[i]),
        )


@contextmanager
def run_factory(
    conn: psycopg.Connection, terrain: str, *, connect: Connect | None = None, workers: int = 1
) -> Iterator[RunFactory]:
    """A `RunFactory` whose worker connections are closed afterwards."""
    f = RunFactory(conn, terrain, connect=connect, workers=workers)
    try:
        yield f
    finally:
        f.close()
