"""Many walkers planned in lockstep: one round trip per planning step for all of them.

Each route of a group is planned by the unchanged planner (`plan_request`, `plan_iia`) in
its own greenlet, a coroutine with its own stack: its database reads do not run there but are
handed to the driver (the greenlet that owns the connections), which runs every walker of a
group until it waits or is done, then has all their requests answered at once
(`service.batch_answers`: every walker's segment A* in **one** statement, every walker's
sight lines in one more). A hand-over is a switch in one thread (no thread wakes, no lock).

With a second connection the walkers form two half-groups that take turns: while one
half-group's statements run in the database (on its own connection, from a worker thread
that waits on the socket without the interpreter lock), the other half-group's walkers run
their Python. Each walker sees exactly the answers it would have seen alone, whichever group
it is in, so the routes equal the single requests' for the same seeds.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from contextlib import ExitStack
from typing import Any

import greenlet
import psycopg

from service.batch_answers import ASTAR_MANY, Counts, Request, Rows, StepAnswers
from service.batch_db import CachedPlannerDb
from service.planner.noise import RouteNoise
from service.planner.queries import XYZ, Box, PathRows

__all__ = ["ASTAR_MANY", "Lockstep", "ProxyConn", "WalkerDb"]

#: A group is split in two half-groups (with a second connection) from this many walkers on.
MIN_SPLIT = 8

_Step = list[tuple[Request, greenlet.greenlet]]  # a group's requests, each with its walker


def _now(fn: Callable[[list[Request]], None], batch: list[Request]) -> Future[None]:
    """`fn(batch)` run at once, as a finished future (one group: no worker thread)."""
    done: Future[None] = Future()
    try:
        fn(batch)
        done.set_result(None)
    except BaseException as exc:  # handed to the walkers, as a worker thread's would be
        done.set_exception(exc)
    return done


class Lockstep:
    """The driver: runs jobs (each given its walker's planner db and connection proxy) in
    lockstep and returns each one's result or exception, in order; with `second`, in two
    half-groups whose statements and Python overlap."""

    def __init__(
        self,
        conn: psycopg.Connection,
        cache: CachedPlannerDb,
        second: psycopg.Connection | None = None,
    ) -> None:
        self.conn, self.cache = conn, cache
        self._answers = [StepAnswers(c, cache) for c in (conn, second) if c is not None]
        self._pending: _Step = []
        self._driver: greenlet.greenlet | None = None

    @property
    def per_connection(self) -> list[Counts]:
        """The statements made on each connection and what they answered."""
        return [a.counts for a in self._answers]

    @property
    def counts(self) -> Counts:
        """The statements made for the walkers and what they answered, over both groups."""
        total = Counts()
        for a in self._answers:
            for k, v in vars(a.counts).items():
                setattr(total, k, getattr(total, k) + v)
        return total

    def submit(self, req: Request) -> Any:
        """From a walker: hand `req` to the driver and wait until it answers."""
        assert self._driver is not None, "submit outside Lockstep.run"
        self._pending.append((req, greenlet.getcurrent()))
        self._driver.switch()
        if req.error is not None:
            raise req.error
        return req.result

    def run(self, jobs: Sequence[Callable[[WalkerDb, ProxyConn], Any]]) -> list[Any]:
        results: list[Any] = [None] * len(jobs)
        proxy = ProxyConn(self)

        def walk(i: int) -> None:
            try:
                results[i] = jobs[i](WalkerDb(self.cache, self, proxy), proxy)
            except BaseException as exc:  # handed to the caller, in its place
                results[i] = exc

        groups = len(self._answers) if len(jobs) >= MIN_SPLIT else 1
        size = -(-len(jobs) // groups)
        # each walker a greenlet: it runs until it submits a read (switching back here) or
        # ends (returning here, its parent)
        ready = [
            [greenlet.greenlet(lambda i=i: walk(i)) for i in range(j * size, (j + 1) * size)
             if i < len(jobs)]
            for j in range(groups)
        ]  # fmt: skip
        waiting: list[tuple[Future[None], _Step] | None] = [None] * groups
        self._driver = greenlet.getcurrent()
        with ExitStack() as stack:
            submit: Callable[..., Future[None]] = _now
            if groups > 1:
                pool = stack.enter_context(
                    ThreadPoolExecutor(groups, thread_name_prefix="iia-lockstep")
                )
                submit = pool.submit
            try:
                while any(ready) or any(w is not None for w in waiting):
                    for j in range(groups):
                        if (w := waiting[j]) is not None:
                            ready[j], waiting[j] = self._settle(*w), None
                        step = self._step(ready[j])
                        ready[j] = []
                        if step:
                            batch = [r for r, _ in step]
                            waiting[j] = (submit(self._answers[j].answer, batch), step)
            finally:
                self._driver = None
        return results

    def _step(self, ready: list[greenlet.greenlet]) -> _Step:
        """Run the `ready` walkers until each waits for a read or is done; their reads."""
        for g in ready:
            g.switch()
        step, self._pending = self._pending, []
        return step

    @staticmethod
    def _settle(future: Future[None], step: _Step) -> list[greenlet.greenlet]:
        """Wait for a step's answers; its walkers, ready to go on."""
        try:
            future.result()
        except BaseException as exc:  # not the database's: every walker of the step fails
            for req, _ in step:
                req.error = req.error or exc
        return [g for _, g in step]


class ProxyConn:
    """What a walker's code holds as its connection: `execute` and `cursor().execute` go
    through the driver."""

    def __init__(self, driver: Lockstep, **cursor: Any) -> None:
        self.driver = driver
        self.kwargs = cursor

    def cursor(self, **kwargs: Any) -> ProxyConn:
        return ProxyConn(self.driver, **kwargs)

    def __enter__(self) -> ProxyConn:
        return self

    def __exit__(self, *exc: object) -> None:
        return None

    def execute(self, query: Any, params: Any = None) -> Rows:
        kwargs = self.kwargs
        request = Request(call=lambda c: Rows(c.cursor(**kwargs).execute(query, params)))
        return self.driver.submit(request)  # type: ignore[no-any-return]


class WalkerDb(CachedPlannerDb):
    """One walker's view of the terrain cache: its own per-route state, the shared arrays;
    the segment A* and every other read through the driver."""

    def __init__(self, shared: CachedPlannerDb, driver: Lockstep, proxy: ProxyConn) -> None:
        self.__dict__.update(shared.__dict__)
        self.shared = shared
        self.driver = driver
        self.conn = proxy  # type: ignore[assignment]
        self.writer = proxy  # type: ignore[assignment]
        self.query_ms, self.queries = 0.0, 0
        self.skipped = 0

    def edges_sql(self, box: Box | None, noise: RouteNoise | None = None) -> str:
        return self.shared.edges_sql(box, noise)

    def db_astar(
        self, source: int, target: int, box: Box | None, noise: RouteNoise | None = None
    ) -> PathRows | None:
        with self._timed():
            return self.driver.submit(Request(astar=(source, target, box, noise)))  # type: ignore[no-any-return]

    def visible(self, xyz: XYZ, points: Sequence[tuple[int, XYZ]]) -> set[int]:
        if not self.frame.has_obstacles:
            return {p[0] for p in points}
        if not points:
            return set()
        with self._timed():
            return self.driver.submit(Request(visible=(xyz, list(points))))  # type: ignore[no-any-return]
