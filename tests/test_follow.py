"""Route following (algorithm.md §6): a planned route becomes observations with the right
metrics. The exact values are the constant-speed bot's, so those tests name it; the
terrain's default walker (the `ut2004` bot on a UT2004 map, the constant bot on another game
frame) has its own test."""

from __future__ import annotations

import math

import psycopg
import pytest

from service.follow import follow_run
from service.metrics import metrics_of_run
from service.units import UT2004_UNIT_M
from tests.support.terrains import insert_terrain

#: An L-shaped route over a 100-unit grid: 4 legs east, 3 north; planned 700, SL 500.
ROUTE = [(100.0 * i, 0.0, 0.0) for i in range(5)] + [(400.0, 100.0 * j, 0.0) for j in (1, 2, 3)]
#: The constant-speed bot, named: the walker whose exact samples these tests check.
CONSTANT = {"model": "constant"}


def planned_run(
    db: psycopg.Connection,
    route: list[tuple[float, float, float]] = ROUTE,
    unit_m: float = UT2004_UNIT_M,
) -> int:
    """A small grid terrain (UT2004 units unless `unit_m`) and an A* run whose navpoints and
    geom are the route."""
    tid, _ = insert_terrain(db, prefix="follow", unit_m=unit_m)
    ids = []
    for gx in range(5):
        for gy in range(4):
            row = db.execute(
                "INSERT INTO iia.navpoint (terrain_id, ext_id, geom) VALUES"
                " (%s, %s, ST_MakePoint(%s, %s, 0)) RETURNING id",
                (tid, f"g{gx}_{gy}", 100.0 * gx, 100.0 * gy),
            ).fetchone()
            assert row is not None
            ids.append(row[0])
    by_xy = {(100.0 * gx, 100.0 * gy): ids[gx * 4 + gy] for gx in range(5) for gy in range(4)}
    nav = [by_xy[(x, y)] for x, y, _ in route]
    wkt = "LINESTRING Z (" + ", ".join(f"{x} {y} {z}" for x, y, z in route) + ")"
    rid = db.execute(
        "INSERT INTO iia.run (terrain_id, category, source, start_id, dest_id, navpoints, geom,"
        " length) VALUES (%s, 'BOT', 'astar', %s, %s, %s, ST_GeomFromText(%s), 700)"
        " RETURNING id",
        (tid, nav[0], nav[-1], nav, wkt),
    ).fetchone()[0]  # type: ignore[index]
    db.commit()
    return int(rid)


def test_followed_astar_route_has_cd_of_planned_length(db: psycopg.Connection) -> None:
    rid = planned_run(db)
    stats = follow_run(
        db, rid, speed=100.0, locomotion=CONSTANT
    )  # 25 units per sample: corners on samples
    assert stats.observations == 29 and stats.duration_ms == 7000
    m = metrics_of_run(db, rid)
    assert m["sl_from"] == "run" and m["straight_line_distance"] == pytest.approx(500.0)
    assert m["cd"] == pytest.approx(700.0 / 500.0)
    assert m["ccd"] == pytest.approx(math.pi / 2)
    assert m["nrd_r"] == pytest.approx(
        math.hypot(
            16 * math.cos(-math.atan2(3, 4)) + 13 * math.cos(math.pi / 2 - math.atan2(3, 4)),
            16 * math.sin(-math.atan2(3, 4)) + 13 * math.sin(math.pi / 2 - math.atan2(3, 4)),
        )
        / 29
    )


def test_terrain_speed_cuts_corners_within_sampling_error(db: psycopg.Connection) -> None:
    rid = planned_run(db)
    stats = follow_run(db, rid, locomotion=CONSTANT)
    assert stats.speed == 440.0
    m = metrics_of_run(db, rid)
    step = 440.0 * 0.25
    assert 700.0 / 500.0 - step * (2 - math.sqrt(2)) / 500.0 <= m["cd"] <= 700.0 / 500.0 + 1e-9
    yaws = db.execute(
        "SELECT yaw, vx, vy FROM iia.observation WHERE run_id = %s ORDER BY seq", (rid,)
    ).fetchall()
    assert yaws[0] == (0.0, 440.0, 0.0)
    assert yaws[-1][0] == 16384.0 and yaws[-1][2] == pytest.approx(440.0)


def test_the_default_walker_is_the_terrains(db: psycopg.Connection) -> None:
    """A UT2004 map walks with the `ut2004` bot when no walker is named; another game frame
    (here metres) with the constant-speed bot."""
    import numpy as np

    from service.measure.trace import load_traces
    from service.ut2004_walker import pawn_yaw_rate_deg_s

    rid = planned_run(db)
    stats = follow_run(db, rid)
    assert stats.model == "ut2004" and stats.speed == 440.0
    (model,) = db.execute(
        "SELECT params->'follow'->'locomotion'->>'model' FROM iia.run WHERE id = %s", (rid,)
    ).fetchone() or (None,)
    assert model == "ut2004"
    tr = load_traces(db, [rid])[rid]
    speed = np.linalg.norm(tr.v, axis=1)
    assert speed[0] == 0.0 and speed.max() == pytest.approx(440.0, abs=0.01)  # GroundSpeed
    assert np.allclose(tr.xyz[-1], ROUTE[-1])
    assert stats.path_length < 700.0  # Pogamut switches 80 uu early: corners are cut
    assert tr.yaw is not None
    yaw = np.unwrap(np.radians(tr.yaw * 360.0 / 65536.0))
    rate = np.degrees(np.abs(np.diff(yaw)) / (np.diff(tr.t_ms) / 1000.0))
    assert rate.max() <= pawn_yaw_rate_deg_s() + 1e-6  # the pawn's RotationRate.Yaw

    metric = planned_run(db, unit_m=1.0)
    bot = follow_run(db, metric)
    assert bot.model == "constant" and bot.speed == pytest.approx(1.4)
    assert bot.path_length == pytest.approx(700.0)


def test_refollow_replaces_and_jitter_is_seeded(db: psycopg.Connection) -> None:
    rid = planned_run(db)
    follow_run(db, rid, dt_ms=100)
    a = follow_run(db, rid, jitter_ms=30, seed=5)
    times_a = db.execute(
        "SELECT t_ms FROM iia.observation WHERE run_id = %s ORDER BY seq", (rid,)
    ).fetchall()
    assert len(times_a) == a.observations
    follow_run(db, rid, jitter_ms=30, seed=5)
    times_b = db.execute(
        "SELECT t_ms FROM iia.observation WHERE run_id = %s ORDER BY seq", (rid,)
    ).fetchall()
    assert times_a == times_b
    gaps = {b[0] - a_[0] for a_, b in zip(times_a, times_a[1:], strict=False)}
    assert len(gaps) > 3  # jittered intervals


def test_smoothing_turns_corners_into_arcs(db: psycopg.Connection) -> None:
    rid = planned_run(db)
    r = 50.0
    stats = follow_run(db, rid, speed=20.0, smooth_radius=r, locomotion=CONSTANT)
    assert stats.path_length == pytest.approx(700.0 - r * (2 - math.pi / 2), rel=1e-3)
    m = metrics_of_run(db, rid)
    assert m["ccd"] == pytest.approx(math.pi / 2, rel=0.02)  # the same total turn, spread
    assert m["hrl"] < 100.0 * 400 / 700  # the arc breaks the long east heading run


def test_following_that_would_record_too_many_samples_is_refused() -> None:
    import numpy as np
    import pytest

    from service.errors import InvalidInput
    from service.follow import MAX_SAMPLES, sample_route

    line = np.array([[0.0, 0.0, 0.0], [1e9, 0.0, 0.0]])
    with pytest.raises(InvalidInput, match="more than") as err:
        sample_route(line, 1.0, 1, 0.0, 0)
    assert err.value.field == "dt_ms"
    # just under the cap is accepted in principle: 1,000 m at 1 m/s every 250 ms
    assert len(sample_route(line / 1e6, 1.0, 250, 0.0, 0)) == 4001 < MAX_SAMPLES
