"""Calibration recovers the route noise of known "humans" (docs/calibration.md, "Route noise
is recovered"): on the Altona street network, noisy-A* walks with a known sigma, walked by
the human walker, stand in for people; calibration on two thirds of the route
configurations finds sigma within the stated tolerance, and on the held-out third the
calibrated profile is harder to tell from the humans than A* walked by the same walker."""

from __future__ import annotations

import math
import random

import psycopg
import pytest

from service.calibrate import CalibrationOptions, calibrate
from service.calibration.inmemory import RouteWalker
from service.locomotion import default_locomotion
from service.planner.params import IIAParams
from service.planner.queries import PlannerDb
from tests.conftest import DATA
from tests.support.calibration import generate_population
from tests.support.graphs import ensure_altona

TERRAIN = "altona-noise"
TRUE_SIGMA = 0.5
#: A* within the final A*: td beyond every configuration's straight line (at most 700 m).
ASTAR_LIKE = {"td": 2000.0, "patience_mode": "astar"}
CONFIGS, HELD, HUMAN_RUNS = 24, 8, 3
WALKER = RouteWalker(default_locomotion(True, 1.0), None, dt_ms=1000)
#: |sigma found − TRUE_SIGMA| allowed: KS distances of 48 walks are coarse.
TOLERANCE = 0.15


def _humans(database_url: str) -> list[int]:
    """The Altona terrain TERRAIN with CONFIGS route configurations rn01… (straight lines
    300–700 m, seeded) and HUMAN_RUNS noisy-A* walks on each (category RN, seed 5); created
    once. The run ids of the held-out configurations (the last HELD)."""
    ensure_altona(database_url, str(DATA / "osm" / "altona-walkable.overpass.json"), TERRAIN)
    with psycopg.connect(database_url) as conn:
        conn.execute("SELECT pg_advisory_xact_lock(hashtext(%s))", (TERRAIN + "/humans",))
        row = conn.execute("SELECT id FROM iia.terrain WHERE name = %s", (TERRAIN,)).fetchone()
        assert row is not None
        tid = int(row[0])
        have = conn.execute(
            "SELECT count(*) FROM iia.route_config WHERE terrain_id = %s", (tid,)
        ).fetchone()
        if have is not None and have[0] == 0:
            nps = conn.execute(
                "SELECT id, ST_X(geom), ST_Y(geom) FROM iia.navpoint n WHERE terrain_id = %s"
                " AND EXISTS (SELECT 1 FROM iia.reachspec r WHERE r.source = n.id)"
                " ORDER BY ext_id",
                (tid,),
            ).fetchall()
            db = PlannerDb(conn, tid)
            rng = random.Random(3)
            made = 0
            while made < CONFIGS:
                a, b = rng.sample(nps, 2)
                if 300.0 <= math.dist(a[1:], b[1:]) <= 700.0 and db.connected(a[0], b[0]):
                    made += 1
                    conn.execute(
                        "INSERT INTO iia.route_config (terrain_id, name, start_id, dest_id)"
                        " VALUES (%s, %s, %s, %s)",
                        (tid, f"rn{made:02d}", a[0], b[0]),
                    )
            conn.commit()
            truth = IIAParams(**ASTAR_LIKE, route_noise=TRUE_SIGMA)  # type: ignore[arg-type]
            generate_population(
                conn, TERRAIN, truth, HUMAN_RUNS, category="RN", seed=5, walker=WALKER
            )
        held = conn.execute(
            "SELECT r.id FROM iia.run r JOIN iia.route_config c ON c.id = r.route_config_id"
            " WHERE r.terrain_id = %s AND r.category = 'RN' AND c.name > %s ORDER BY r.id",
            (tid, f"rn{CONFIGS - HELD:02d}"),
        ).fetchall()
        conn.commit()
    return [int(r[0]) for r in held]


@pytest.mark.slow
def test_calibration_recovers_route_noise_and_beats_astar_on_held_out_configurations(
    database_url: str,
) -> None:
    held = _humans(database_url)
    assert len(held) == HELD * HUMAN_RUNS
    opts = CalibrationOptions(
        "RN",
        budget=30,
        seed=2,
        runs_per_walk=2,
        heldout_runs=held,
        start=IIAParams(**ASTAR_LIKE),  # type: ignore[arg-type]
        search=("route_noise",),
        walker=WALKER,
    )
    with psycopg.connect(database_url) as conn:
        result = calibrate(conn, TERRAIN, opts)
    found = result.params["route_noise"]
    assert abs(found - TRUE_SIGMA) <= TOLERANCE, found
    realism = result.fit["heldout_realism"]
    fitted, astar = realism["calibrated"], realism["start"]  # start: sigma 0, i.e. A*
    print(
        f"sigma {found:.3f}; held out: AUC {fitted['auc']['auc']:.3f} vs A* {astar['auc']['auc']:.3f},"
        f" KS CD {fitted['ks']['cd']:.3f} vs {astar['ks']['cd']:.3f}"
    )
    assert fitted["auc"]["auc"] < astar["auc"]["auc"]
    assert fitted["ks"]["cd"] < astar["ks"]["cd"]
