"""The human side of a calibration or a realism report: walks and their held-out share.

A *walk* is one stored run of the human category, on any terrain: the calibration terrain
itself, another terrain, or a trace-only terrain (GPS walks of a city without a navigation
graph). Each walk is measured in memory through the same measurement as the generated
runs (`service.calibration.inmemory.Measurer`), so both sides see the same preprocessing.
A category with one run per route configuration (each real walk its own start and
destination) is as good as one with many.

Held out are whole walks: groups of walks by `holdout_by` — `run` (every walk its own
group), `subject` (all legs cut from one recording together), or `config` (all walks of a
route configuration together) — shuffled with the seed.
"""

from __future__ import annotations

import math
import random
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
import psycopg

from service.calibration.inmemory import Measurer
from service.calibration.objective import comparable
from service.db import end_read
from service.errors import InvalidInput
from service.measure.trace import load_traces
from service.terrains import terrain_id

XYZ = tuple[float, float, float]
HoldoutBy = Literal["run", "subject", "config"]
HOLDOUT_BY: tuple[str, ...] = ("run", "subject", "config")

#: The most human runs one calibration or report reads (each is measured in memory).
MAX_WALKS = 5000


@dataclass(frozen=True)
class Walk:
    """One human run: where it lies, its straight line and its comparable metrics."""

    run_id: int
    terrain_id: int
    unit_m: float
    config_id: int | None
    config: str | None
    subject: str | None
    #: the straight line in metres (route configuration, else the run's start/destination
    #: navpoints, else the first and last sample of the measured trace)
    sl_m: float
    metrics: dict[str, float] = field(default_factory=dict)
    samples: int = 0
    #: the median interval between its samples, ms (how it was recorded)
    interval_ms: float = 0.0

    def group(self, by: HoldoutBy) -> str:
        """The holdout group key of this walk."""
        if by == "subject" and self.subject:
            return f"subject:{self.subject}"
        if by == "config" and self.config:
            return f"config:{self.config}"
        return f"run:{self.run_id}"

    @property
    def key(self) -> str:
        """A stable key of this walk (for seeds)."""
        return f"run{self.run_id}"


_SELECT = """
SELECT r.id, r.route_config_id, rc.name, r.subject,
       ST_X(ns.geom), ST_Y(ns.geom), ST_Z(ns.geom), ST_X(nd.geom), ST_Y(nd.geom), ST_Z(nd.geom),
       t.id, t.unit_m
FROM iia.run r
JOIN iia.terrain t ON t.id = r.terrain_id
LEFT JOIN iia.route_config rc ON rc.id = r.route_config_id
LEFT JOIN iia.navpoint ns ON ns.id = coalesce(rc.start_id, r.start_id)
LEFT JOIN iia.navpoint nd ON nd.id = coalesce(rc.dest_id, r.dest_id)
"""
_HAS_OBSERVATIONS = " AND EXISTS (SELECT 1 FROM iia.observation o WHERE o.run_id = r.id)"
_BY_CATEGORY = (
    _SELECT
    + "WHERE r.terrain_id = %s AND r.category = %s"
    + " AND (%s::text[] IS NULL OR rc.name = ANY(%s::text[]))"
    + _HAS_OBSERVATIONS
    + " ORDER BY r.id LIMIT %s"
)
_BY_ID = _SELECT + "WHERE r.id = ANY(%s)" + _HAS_OBSERVATIONS + " ORDER BY r.id"


def load_walks(
    conn: psycopg.Connection,
    terrain: str,
    category: str,
    measurer: Measurer,
    *,
    configs: Sequence[str] | None = None,
) -> list[Walk]:
    """The category's runs with observations on `terrain` (only those of `configs` when
    given), measured in memory; InvalidInput when there are none."""
    tid = terrain_id(conn, terrain)
    names = None if configs is None else list(configs)
    rows = conn.execute(_BY_CATEGORY, (tid, category, names, names, MAX_WALKS + 1)).fetchall()
    if len(rows) > MAX_WALKS:
        raise InvalidInput(
            f"category {category!r} on terrain {terrain!r} has more than {MAX_WALKS} runs;"
            " choose route configurations (--configs)",
            field="human_category",
        )
    if not rows:
        raise InvalidInput(
            f"terrain {terrain!r} has no runs of category {category!r} with observations"
            + (" on these route configurations" if configs else ""),
            field="human_category",
        )
    return _measured(conn, rows, measurer)


def runs_as_walks(
    conn: psycopg.Connection, run_ids: Sequence[int], measurer: Measurer
) -> list[Walk]:
    """Stored runs of any kind (runs without observations left out), measured in memory
    like walks: how a stored generated run is measured through a measurement profile."""
    if len(run_ids) > MAX_WALKS:
        raise InvalidInput(f"more than {MAX_WALKS} runs to measure", field="runs")
    return _measured(conn, conn.execute(_BY_ID, (list(run_ids),)).fetchall(), measurer)


def _measured(
    conn: psycopg.Connection, rows: Sequence[Sequence[Any]], measurer: Measurer
) -> list[Walk]:
    """Walks of the rows of `_SELECT`, each measured by `measurer` (a run without route
    configuration or start/destination navpoints: its straight line is from the first to
    the last sample of the measured trace, as `iia measure` takes it)."""
    traces = load_traces(conn, [int(r[0]) for r in rows])
    end_read(conn)
    walks = []
    for r in rows:
        trace = traces[int(r[0])]
        ends: tuple[XYZ, XYZ] | None = None
        if r[4] is not None and r[7] is not None:
            ends = ((r[4], r[5], r[6]), (r[7], r[8], r[9]))
        unit_m = float(r[11])
        row = measurer(trace, ends, unit_m)
        walks.append(
            Walk(
                run_id=int(r[0]),
                terrain_id=int(r[10]),
                unit_m=unit_m,
                config_id=None if r[1] is None else int(r[1]),
                config=None if r[2] is None else str(r[2]),
                subject=None if r[3] is None else str(r[3]),
                sl_m=float(row["straight_line_distance"] or 0.0) * unit_m,
                metrics=comparable(row, unit_m),
                samples=len(trace),
                interval_ms=float(np.median(np.diff(trace.t_ms))) if len(trace) > 1 else 0.0,
            )
        )
    return walks


def recording_interval(walks: Sequence[Walk], default: int = 250) -> int:
    """The median of the walks' sampling intervals (ms), how the humans were recorded:
    the interval a bot compared with them is sampled at; `default` without walks."""
    found = [w.interval_ms for w in walks if w.interval_ms > 0]
    return max(1, round(float(np.median(found)))) if found else default


def usable(walks: Sequence[Walk]) -> tuple[list[Walk], list[Walk]]:
    """Walks with every comparable metric finite and a straight line, and the others."""
    good: list[Walk] = []
    bad: list[Walk] = []
    for w in walks:
        ok = w.sl_m > 0 and all(math.isfinite(v) for v in w.metrics.values())
        (good if ok else bad).append(w)
    return good, bad


def split_walks(
    walks: Sequence[Walk], seed: int, holdout: float, by: HoldoutBy = "run"
) -> tuple[list[Walk], list[Walk]]:
    """Train and held-out walks: whole groups (see `Walk.group`) held out, round(holdout ·
    groups) of them after a seeded shuffle, at least one when there are two or more groups
    and holdout > 0; sorted by run id."""
    if by not in HOLDOUT_BY:
        raise InvalidInput(f"holdout_by must be one of {', '.join(HOLDOUT_BY)}", field="holdout_by")
    groups = sorted({w.group(by) for w in walks})
    random.Random(seed).shuffle(groups)
    n = len(groups)
    n_hold = 0 if n < 2 or holdout <= 0 else min(n - 1, max(1, round(holdout * n)))
    held_groups = set(groups[:n_hold])
    train = [w for w in walks if w.group(by) not in held_groups]
    held = [w for w in walks if w.group(by) in held_groups]
    return train, held
