"""A grid terrain with route configurations and stand-in "human" populations of IIA* runs
with known parameters, for the calibration and realism tests: H1 (8 runs on each of 4
configurations), S1 (one run on each of 12 configurations, as real walks are), and S1
copied into a trace-only terrain in metres (no navigation graph)."""

from __future__ import annotations

import random
from collections.abc import Sequence

import psycopg

from service.calibration.factory import RunSpec, run_factory
from service.calibration.inmemory import Walker, constant_walker
from service.calibration.pairs import config_pairs
from service.planner.params import IIAParams
from service.terrains import UT2004_UNIT_M
from tests.support.graphs import ensure_grid, navpoint_ids

#: The "humans": goal-aware IIA* (distances in the grid's units; its defaults are td 1125,
#: rl 375, inc 100 because a grid unit is 4 UT2004 units).
TRUE_PARAMS = IIAParams(td=1500.0, fov_deg=60.0, rl=500.0, inc=150.0, goal_weight=0.7)
CONFIGS = {
    "c1": ((2, 2), (27, 27)),
    "c2": ((27, 2), (2, 27)),
    "c3": ((2, 15), (27, 15)),
    "c4": ((15, 2), (15, 27)),
}
HUMAN_RUNS = 8
SINGLE_CONFIGS = 12
WALKER = constant_walker(dt_ms=250)
GRID_UNIT_M = 4 * UT2004_UNIT_M
TRACE_ONLY = "calib-trace-only"


def generate_population(
    conn: psycopg.Connection,
    terrain: str,
    params: IIAParams,
    runs_per_config: int,
    *,
    category: str = "H1",
    seed: int = 0,
    configs: Sequence[str] | None = None,
    walker: Walker | None = None,
) -> int:
    """Store walked IIA* runs with known parameters as category `category` (a stand-in
    population when there are no real human runs); the number of runs stored."""
    with run_factory(conn, terrain) as factory:
        pairs = config_pairs(conn, factory.db, runs_per_config, configs)
        gen = RunSpec("stand-in", factory.resolve(params), walker or constant_walker())
        ids = factory.store(gen, pairs, seed, category=category, extra={"stand_in": True})
    return len(ids)


def _insert_configs(
    conn: psycopg.Connection, tid: int, ext: dict[str, int], configs: dict[str, tuple[str, str]]
) -> None:
    for cname, (s, d) in configs.items():
        conn.execute(
            "INSERT INTO iia.route_config (terrain_id, name, start_id, dest_id)"
            " VALUES (%s, %s, %s, %s)",
            (tid, cname, ext[s], ext[d]),
        )


def calibration_grid(database_url: str, name: str = "calib-grid") -> int:
    """The 30 × 30 grid `name` with configurations c1-c4 and HUMAN_RUNS runs per configuration
    of category H1 generated with TRUE_PARAMS (seed 7), and configurations s1-s12 with one
    run each of category S1 (seed 8); created once. Its terrain id."""
    grid = ensure_grid(database_url, name, 30, 30, spacing=200.0, unit_m=GRID_UNIT_M)
    with psycopg.connect(database_url) as conn:
        conn.execute("SELECT pg_advisory_xact_lock(hashtext(%s))", (name + "/humans",))
        have = conn.execute(
            "SELECT count(*) FROM iia.route_config WHERE terrain_id = %s", (grid.id,)
        ).fetchone()
        if have is not None and have[0] == 0:
            # 200 units/s: 50 units (a quarter cell) between samples at 250 ms
            conn.execute("UPDATE iia.terrain SET walk_speed = 200 WHERE id = %s", (grid.id,))
            ids = navpoint_ids(conn, grid.id)
            ext = {grid.ext(i, j): ids[grid.ext(i, j)] for i in range(30) for j in range(30)}
            _insert_configs(
                conn,
                grid.id,
                ext,
                {c: (grid.ext(*s), grid.ext(*d)) for c, (s, d) in CONFIGS.items()},
            )
            rng = random.Random(12)
            single = {}
            for k in range(1, SINGLE_CONFIGS + 1):
                while True:
                    a = (rng.randrange(30), rng.randrange(30))
                    b = (rng.randrange(30), rng.randrange(30))
                    if 10 <= abs(a[0] - b[0]) + abs(a[1] - b[1]):
                        break
                single[f"s{k}"] = (grid.ext(*a), grid.ext(*b))
            _insert_configs(conn, grid.id, ext, single)
            conn.commit()
            generate_population(
                conn,
                name,
                TRUE_PARAMS,
                HUMAN_RUNS,
                category="H1",
                seed=7,
                walker=WALKER,
                configs=list(CONFIGS),
            )
            generate_population(
                conn,
                name,
                TRUE_PARAMS,
                1,
                category="S1",
                seed=8,
                walker=WALKER,
                configs=list(single),
            )
        conn.commit()
    return grid.id


def trace_only_humans(database_url: str, grid_name: str = "calib-grid") -> int:
    """The S1 runs of the grid copied into the trace-only terrain TRACE_ONLY (EPSG:32632,
    metres: positions and velocities × the grid's unit_m, no route configuration, no
    navpoints), category S1, created once; its terrain id."""
    from service.trace_terrains import create_trace_terrain

    with psycopg.connect(database_url) as conn:
        conn.execute("SELECT pg_advisory_xact_lock(hashtext(%s))", (TRACE_ONLY,))
        row = conn.execute("SELECT id FROM iia.terrain WHERE name = %s", (TRACE_ONLY,)).fetchone()
        if row is not None:
            conn.commit()
            return int(row[0])
        tid = int(create_trace_terrain(conn, TRACE_ONLY, 32632)["id"])
        runs = conn.execute(
            "SELECT r.id FROM iia.run r JOIN iia.terrain t ON t.id = r.terrain_id"
            " WHERE t.name = %s AND r.category = 'S1' ORDER BY r.id",
            (grid_name,),
        ).fetchall()
        for (src,) in runs:
            new = conn.execute(
                "INSERT INTO iia.run (terrain_id, category, source, subject)"
                " VALUES (%s, 'S1', 'human', %s) RETURNING id",
                (tid, f"walk{src}"),
            ).fetchone()
            assert new is not None
            conn.execute(
                "INSERT INTO iia.observation (run_id, seq, t_ms, geom, vx, vy, vz, yaw)"
                " SELECT %(new)s, seq, t_ms,"
                "  ST_SetSRID(ST_MakePoint(ST_X(geom) * %(u)s, ST_Y(geom) * %(u)s,"
                "                          ST_Z(geom) * %(u)s), 32632),"
                "  vx * %(u)s, vy * %(u)s, vz * %(u)s, yaw"
                " FROM iia.observation WHERE run_id = %(src)s",
                {"new": new[0], "u": GRID_UNIT_M, "src": src},
            )
        conn.commit()
    return tid
