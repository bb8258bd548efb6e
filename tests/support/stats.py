"""Synthetic terrains and runs for the statistics tests, written with plain SQL.

A run is a zig-zag walk from a route configuration's start to its destination; the
`wander` factor sets how far the walker strays (0: the straight line, like A*). Observations
are sampled every 250 ms at 440 uu/s with velocity and yaw, as a UT2004 log would have them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import psycopg

from tests.support.terrains import insert_terrain

SPEED = 440.0
DT_MS = 250


@dataclass
class Terrain:
    id: int
    name: str
    configs: list[int]


def create_terrain(
    conn: psycopg.Connection, *, srid: int = 0, source: str = "synthetic"
) -> Terrain:
    """A terrain with two route configurations (committed)."""
    tid, name = insert_terrain(conn, prefix="stats", srid=srid, source=source)
    points = [(0.0, 0.0), (6000.0, 0.0), (0.0, 3000.0), (5000.0, 5000.0)]
    ids = []
    for k, (x, y) in enumerate(points):
        r = conn.execute(
            "INSERT INTO iia.navpoint (terrain_id, ext_id, kind, geom)"
            " VALUES (%s, %s, 'pathnode', ST_MakePoint(%s, %s, 0)) RETURNING id",
            (tid, f"P{k}", x, y),
        ).fetchone()
        assert r is not None
        ids.append(int(r[0]))
    configs = []
    for k, (a, b) in enumerate([(0, 1), (2, 3)]):
        r = conn.execute(
            "INSERT INTO iia.route_config (terrain_id, name, start_id, dest_id)"
            " VALUES (%s, %s, %s, %s) RETURNING id",
            (tid, f"route{k + 1}", ids[a], ids[b]),
        ).fetchone()
        assert r is not None
        configs.append(int(r[0]))
    conn.commit()
    return Terrain(tid, name, configs)


def _trace(
    start: np.ndarray, dest: np.ndarray, wander: float, rng: np.random.Generator
) -> np.ndarray:
    """Sample positions along a random zig-zag polyline from start to dest."""
    legs = 2 + int(rng.integers(0, 4)) + int(round(4 * wander))
    axis = dest - start
    normal = np.array([-axis[1], axis[0]]) / np.linalg.norm(axis)
    pts = [start]
    for k in range(1, legs):
        off = wander * np.linalg.norm(axis) * rng.uniform(-0.6, 0.6)
        pts.append(start + axis * k / legs + normal * off)
    pts.append(dest)
    samples = [pts[0]]
    step = SPEED * DT_MS / 1000.0
    carry = 0.0
    for a, b in zip(pts[:-1], pts[1:], strict=True):
        seg = float(np.linalg.norm(b - a))
        pos = step - carry
        while pos <= seg:
            p = a + (b - a) * pos / seg
            # a wandering walker also jitters a little around the line
            p = p + rng.normal(0, 3.0 * wander + 0.01, size=2)
            samples.append(p)
            pos += step
        carry = seg - (pos - step)
    samples.append(dest)
    return np.array(samples)


def add_run(
    conn: psycopg.Connection,
    terrain: Terrain,
    category: str,
    wander: float,
    seed: int,
    config: int = 0,
) -> int:
    """Insert one run with its observations (committed); returns the run id."""
    cfg = terrain.configs[config]
    row = conn.execute(
        "SELECT ST_X(s.geom), ST_Y(s.geom), ST_X(d.geom), ST_Y(d.geom) FROM iia.route_config c"
        " JOIN iia.navpoint s ON s.id = c.start_id JOIN iia.navpoint d ON d.id = c.dest_id"
        " WHERE c.id = %s",
        (cfg,),
    ).fetchone()
    assert row is not None
    start, dest = np.array(row[:2], dtype=float), np.array(row[2:], dtype=float)
    source = {"BOT": "astar", "IIA": "iia"}.get(category, "human")
    r = conn.execute(
        "INSERT INTO iia.run (terrain_id, route_config_id, category, subject, source)"
        " VALUES (%s, %s, %s, %s, %s) RETURNING id",
        (terrain.id, cfg, category, f"{category}-{seed}", source),
    ).fetchone()
    assert r is not None
    run_id = int(r[0])
    pos = _trace(start, dest, wander, np.random.default_rng(seed))
    with (
        conn.cursor() as cur,
        cur.copy(
            "COPY iia.observation (run_id, seq, t_ms, geom, vx, vy, vz, yaw) FROM STDIN"
        ) as copy,
    ):
        for i, p in enumerate(pos):
            d = pos[min(i + 1, len(pos) - 1)] - pos[max(i - 1, 0)] if len(pos) > 1 else [1, 0]
            heading = math.atan2(d[1], d[0])
            vx, vy = SPEED * math.cos(heading), SPEED * math.sin(heading)
            yaw = math.degrees(heading) * 8192 / 45
            copy.write_row(
                (run_id, i, 1_000_000 + i * DT_MS, f"POINT Z ({p[0]} {p[1]} 0)", vx, vy, 0.0, yaw)
            )
    conn.commit()
    return run_id


#: How far each category strays, like the dissertation's H1 (no information) … BOT (A*).
WANDER = {"H1": 0.9, "H2": 0.6, "H3": 0.45, "H4": 0.3, "BOT": 0.0}


def populate(
    conn: psycopg.Connection, terrain: Terrain, per_category: int = 6, seed: int = 0
) -> dict[str, list[int]]:
    """`per_category` runs of H1–H4 and BOT on both route configurations."""
    runs: dict[str, list[int]] = {}
    for c, (cat, wander) in enumerate(WANDER.items()):
        for k in range(per_category):
            runs.setdefault(cat, []).append(
                add_run(conn, terrain, cat, wander, seed + 1000 * c + k, config=k % 2)
            )
    return runs


def drop_terrain(conn: psycopg.Connection, terrain: Terrain) -> None:
    conn.rollback()
    conn.execute("DELETE FROM iia.terrain WHERE id = %s", (terrain.id,))
    conn.commit()
