"""Where the generated runs of a calibration or a realism report go: one start/destination
pair per (human walk, run).

- A walk on the calibration terrain with a route configuration: that configuration, for
  every run (the dissertation's design: humans and generator on the same pairs).
- Any other walk (another terrain, a trace-only terrain, a run without configuration): a
  pair of navpoints of the calibration terrain's largest component whose straight-line
  distance matches the walk's (in metres, within `tolerance`, widened up to 4× when the
  terrain offers nothing closer), a different pair per run, seeded by (seed, walk, run).
  The compared metrics are dimensionless, but CD and the heading metrics still depend on
  the length of a route relative to the network's blocks, so the generated routes are as
  long (in straight line) as the human walk they stand beside. A walk longer than any pair
  of the terrain is left out and reported (`unmatched`).

Sampled pairs lie in one component of the navigation graph, so a route exists.
"""

from __future__ import annotations

import math
import random
import zlib
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import psycopg

from service.calibration.walks import Walk
from service.db import end_read
from service.errors import InvalidInput
from service.planner.queries import XYZ, PlannerDb

#: The most navpoints a terrain's pair sampling reads (a hashed sample beyond it).
MAX_NAVPOINTS = 200_000
#: Start navpoints tried per pair before the tolerance is widened.
TRIES = 40


@dataclass(frozen=True)
class Pair:
    """The ends of one generated run, and the human walk it stands beside (`walk`, its
    run id; None for runs of a route configuration without a walk)."""

    walk: int | None
    tag: str  # run<walk> or config:<name>: with r, the run's key (its seeds)
    r: int
    start: int
    dest: int
    start_xyz: XYZ
    dest_xyz: XYZ
    config_id: int | None = None
    config: str | None = None

    @property
    def key(self) -> str:
        return f"{self.tag}/{self.r}"


def run_seed(seed: int, key: str) -> int:
    """The planning and walking seed of a generated run: fixed per (seed, key), so every
    evaluation of a calibration uses the same random numbers (common random numbers)."""
    return zlib.crc32(f"{seed}/{key}".encode())


def _navpoints(conn: psycopg.Connection, db: PlannerDb) -> tuple[np.ndarray, np.ndarray]:
    """(ids, xyz) of the navpoints of the terrain's largest component (a sample if huge)."""
    tid = db.frame.id
    two = conn.execute(
        "SELECT id FROM iia.navpoint WHERE terrain_id = %s ORDER BY id LIMIT 2", (tid,)
    ).fetchall()
    if len(two) < 2:
        raise InvalidInput("the calibration terrain has fewer than two navpoints", field="terrain")
    db.connected(int(two[0][0]), int(two[1][0]))  # fills the component cache
    total = conn.execute(
        "SELECT count(*) FROM iia.navpoint_component WHERE terrain_id = %s", (tid,)
    ).fetchone()
    stride = max(1, math.ceil(int(total[0] if total else 0) / MAX_NAVPOINTS))
    rows = conn.execute(
        "WITH big AS (SELECT component FROM iia.navpoint_component WHERE terrain_id = %(t)s"
        "  GROUP BY component ORDER BY count(*) DESC, component LIMIT 1)"
        " SELECT n.id, ST_X(n.geom), ST_Y(n.geom), ST_Z(n.geom)"
        " FROM iia.navpoint_component c JOIN big USING (component)"
        " JOIN iia.navpoint n ON n.id = c.navpoint_id"
        " WHERE c.terrain_id = %(t)s AND (%(s)s = 1 OR n.id %% %(s)s = 0) ORDER BY n.id",
        {"t": tid, "s": stride},
    ).fetchall()
    end_read(conn)
    ids = np.array([int(r[0]) for r in rows], dtype=np.int64)
    xyz = np.array([[float(r[1]), float(r[2]), float(r[3])] for r in rows]).reshape(-1, 3)
    return ids, xyz


def _sample(
    rng: random.Random, ids: np.ndarray, xyz: np.ndarray, target: float, tolerance: float
) -> tuple[int, int] | None:
    """Indices (start, dest) of a pair about `target` units apart, or None."""
    tol = tolerance
    for attempt in range(3 * TRIES):
        if attempt and attempt % TRIES == 0:
            tol *= 2  # 1x, 2x, 4x the tolerance
        i = rng.randrange(len(ids))
        d = np.linalg.norm(xyz - xyz[i], axis=1)
        near = np.flatnonzero(np.abs(d - target) <= tol * target)
        near = near[near != i]
        if len(near):
            return i, int(near[rng.randrange(len(near))])
    return None


def pairs_for(
    conn: psycopg.Connection,
    db: PlannerDb,
    walks: Sequence[Walk],
    runs_per_walk: int,
    seed: int,
    *,
    tolerance: float = 0.1,
) -> tuple[list[Pair], list[Walk]]:
    """The pairs of every walk (runs_per_walk each, in walk order) and the walks left
    unmatched (longer in straight line than the terrain allows)."""
    own = {}
    tid = db.frame.id
    config_ids = sorted({w.config_id for w in walks if w.terrain_id == tid and w.config_id})
    if config_ids:
        for cid, s, d in conn.execute(
            "SELECT id, start_id, dest_id FROM iia.route_config WHERE id = ANY(%s)", (config_ids,)
        ).fetchall():
            own[int(cid)] = (int(s), int(d))
    ids = xyz = None
    pairs: list[Pair] = []
    unmatched: list[Walk] = []
    for w in walks:
        made: list[Pair] = []
        if w.terrain_id == tid and w.config_id in own:
            s, d = own[w.config_id]
            a, b = db.position(s), db.position(d)
            made = [
                Pair(w.run_id, w.key, r, s, d, a, b, w.config_id, w.config)
                for r in range(runs_per_walk)
            ]
        else:
            if ids is None:
                ids, xyz = _navpoints(conn, db)
            assert xyz is not None
            target = w.sl_m / db.frame.unit_m
            for r in range(runs_per_walk):
                rng = random.Random(run_seed(seed, f"pair/run{w.run_id}/{r}"))
                found = _sample(rng, ids, xyz, target, tolerance)
                if found is None:
                    break
                i, j = found
                made.append(
                    Pair(w.run_id, w.key, r, int(ids[i]), int(ids[j]), _t(xyz[i]), _t(xyz[j]))
                )
            if len(made) < runs_per_walk:
                unmatched.append(w)
                continue
        pairs.extend(made)
    end_read(conn)
    return pairs, unmatched


def _t(p: np.ndarray) -> XYZ:
    return (float(p[0]), float(p[1]), float(p[2]))


def config_pairs(
    conn: psycopg.Connection, db: PlannerDb, runs: int, names: Sequence[str] | None = None
) -> list[Pair]:
    """`runs` pairs per route configuration of the terrain (all when `names` is None), by
    name; InvalidInput for an unknown name."""
    rows = conn.execute(
        "SELECT id, name, start_id, dest_id FROM iia.route_config WHERE terrain_id = %s"
        " AND (%s::text[] IS NULL OR name = ANY(%s::text[])) ORDER BY name",
        (
            db.frame.id,
            None if names is None else list(names),
            None if names is None else list(names),
        ),
    ).fetchall()
    missing = sorted(set(names or []) - {str(r[1]) for r in rows})
    if missing:
        raise InvalidInput(
            f"no route configuration {missing[0]!r} on this terrain", field="configs"
        )
    out = []
    for cid, name, s, d in rows:
        a, b = db.position(int(s)), db.position(int(d))
        out += [
            Pair(None, f"config:{name}", r, int(s), int(d), a, b, int(cid), str(name))
            for r in range(runs)
        ]
    end_read(conn)
    return out
