"""Patience and the walkers on the shipped Altona terrain (docs/locomotion.md).

1. Every route configuration of Altona is planned with the default IIA* at seeds 0…N-1,
   with patience off (the dissertation's IIA*: the baseline, measured in the same run) and
   with the default patience: the distribution of CD (length / straight line) and the
   planning time of each.
2. The routes planned with patience are walked by the constant bot, by the human walker, and
   by the human walker recorded by the default sensor: seconds per km walked, samples per
   second, and the ratio to the bot.

Runs on a throwaway database; writes its section of BENCHMARKS.md.

Usage: .venv/bin/python bench/bench_walkers.py [--seeds 30]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import psycopg

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench.benchlib import machine, write_section
from service.demo_data import ensure_demo_terrains
from service.locomotion import LocomotionParams, walk
from service.planner.geometry import distance
from service.planner.iia import plan_iia
from service.planner.params import IIAParams, resolve
from service.planner.queries import PlannerDb
from service.sensor import SensorParams, sense
from tests.support.database import fresh_database

MARK = "walkers"


def plan_all(
    conn: psycopg.Connection, db: PlannerDb, params: IIAParams, seeds: int
) -> tuple[list[float], float, list[np.ndarray]]:
    """CDs, planning seconds and the routes' polylines of every configuration × seed."""
    p = resolve(params, db.frame.unit_m, real_world=db.frame.real_world)
    cfgs = conn.execute(
        "SELECT start_id, dest_id FROM iia.route_config WHERE terrain_id = %s ORDER BY name",
        (db.frame.id,),
    ).fetchall()
    cds, routes = [], []
    t0 = time.perf_counter()
    for s, d in cfgs:
        a, b = db.position(s), db.position(d)
        for seed in range(seeds):
            plan = plan_iia(db, s, d, a, b, p, seed)
            cds.append(plan.length / distance(a, b))
            routes.append(np.asarray(plan.positions, dtype=float))
        conn.rollback()
    return cds, time.perf_counter() - t0, routes


def quantiles(cds: list[float]) -> str:
    q = np.quantile(cds, [0.5, 0.9, 0.99, 1.0])
    return " / ".join(f"{v:.2f}" for v in q)


def walk_all(
    routes: list[np.ndarray], loco: LocomotionParams, sensor: SensorParams | None
) -> tuple[float, int]:
    """Seconds and samples to walk (and sense) every route."""
    t0 = time.perf_counter()
    samples = 0
    for i, r in enumerate(routes):
        tr = walk(r, loco, unit_m=1.0, seed=i, walk_speed=1.4)
        if sensor is not None:
            tr = sense(tr, sensor, unit_m=1.0, seed=i)
        samples += len(tr)
    return time.perf_counter() - t0, samples


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=30)
    args = ap.parse_args()
    load = os.getloadavg()
    with fresh_database("iia_bench") as url, psycopg.connect(url) as conn:
        ensure_demo_terrains(conn, ("altona",))
        tid = conn.execute("SELECT id FROM iia.terrain WHERE name = 'altona'").fetchone()
        assert tid is not None
        db = PlannerDb(conn, int(tid[0]))
        off, off_s, _ = plan_all(conn, db, IIAParams(patience_mode="off"), args.seeds)
        on, on_s, routes = plan_all(conn, db, IIAParams(), args.seeds)
    km = sum(float(np.linalg.norm(np.diff(r, axis=0), axis=1).sum()) for r in routes) / 1000
    rows = []
    base = None
    for name, loco, sensor in (
        ("constant bot", LocomotionParams(model="constant"), None),
        ("human walker", LocomotionParams(), None),
        ("human walker + GPS sensor", LocomotionParams(), SensorParams()),
    ):
        secs, n = walk_all(routes, loco, sensor)
        base = base or secs
        rows.append(f"| {name} | {secs / km * 1000:.1f} | {n / secs:,.0f} | {secs / base:.1f}× |")
    n = len(on)
    lines = [
        "## Patience and walkers on Altona (bench/bench_walkers.py)",
        "",
        f"{machine()}; throwaway database. The 8 route configurations of Altona × seeds"
        f" 0–{args.seeds - 1} ({n} routes), default IIA* parameters; baseline: patience off (the"
        " dissertation's IIA*), measured in the same run.",
        "",
        "| IIA* | CD median / p90 / p99 / max | planning s | mean CD |",
        "|---|---|---|---|",
        f"| patience off | {quantiles(off)} | {off_s:.1f} | {statistics.mean(off):.2f} |",
        f"| patience 2 (`astar`, the default) | {quantiles(on)} | {on_s:.1f} | {statistics.mean(on):.2f} |",
        "",
        f"Planning time off / default: **{off_s / on_s:.1f}×**; the longest route"
        f" {max(off) / max(on):.0f}× shorter.",
        "",
        f"Walking the {n} routes planned with patience ({km:.1f} km, every 250 ms):",
        "",
        "| walker | ms per km | samples per s | time / bot's |",
        "|---|---|---|---|",
        *rows,
        "",
        f"Load average at the start (1, 5, 15 min): {', '.join(f'{v:.2f}' for v in load)}.",
        "",
    ]
    write_section(MARK, lines)
    print("\n".join(lines))


if __name__ == "__main__":
    main()
