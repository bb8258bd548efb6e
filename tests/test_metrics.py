"""Realism metrics (docs/metrics.md) from the SQL views: hand-built traces with exact values,
invariants (hypothesis), and agreement with the numpy reference on random traces."""

from __future__ import annotations

import math
import uuid
from typing import Any

import numpy as np
import psycopg
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.support.metrics_reference import reference_metrics
from tests.support.terrains import insert_terrain


def new_terrain(conn: psycopg.Connection, unit_m: float = 0.01905) -> int:
    return insert_terrain(conn, prefix="m", unit_m=unit_m, walk_speed=440.0)[0]


def store_trace(
    conn: psycopg.Connection,
    tid: int,
    t: Any,
    xyz: Any,
    vel: Any,
    yaw: Any = None,
    start_dest: tuple[Any, Any] | None = None,
) -> int:
    """A run with these samples, inserted directly (independent of the loaders)."""
    start_id = dest_id = None
    if start_dest is not None:
        ids = []
        for k, p in enumerate(start_dest):
            r = conn.execute(
                "INSERT INTO iia.navpoint (terrain_id, ext_id, geom) VALUES"
                " (%s, %s, ST_MakePoint(%s, %s, %s)) RETURNING id",
                (tid, f"n{uuid.uuid4().hex[:8]}{k}", *map(float, p)),
            ).fetchone()
            assert r is not None
            ids.append(r[0])
        start_id, dest_id = ids
    row = conn.execute(
        "INSERT INTO iia.run (terrain_id, category, source, start_id, dest_id)"
        " VALUES (%s, 'H1', 'human', %s, %s) RETURNING id",
        (tid, start_id, dest_id),
    ).fetchone()
    assert row is not None
    rid = int(row[0])
    with conn.cursor() as cur:
        cur.executemany(
            "INSERT INTO iia.observation (run_id, seq, t_ms, geom, vx, vy, vz, yaw)"
            " VALUES (%s, %s, %s, ST_MakePoint(%s, %s, %s), %s, %s, %s, %s)",
            [
                (
                    rid,
                    i,
                    int(t[i]),
                    *map(float, xyz[i]),
                    float(vel[i][0]),
                    float(vel[i][1]),
                    float(vel[i][2]) if len(vel[i]) > 2 else None,
                    None if yaw is None or yaw[i] is None else float(yaw[i]),
                )
                for i in range(len(t))
            ],
        )
    # the stored metrics are computed at COMMIT; the tests read in the open transaction
    conn.execute("SET CONSTRAINTS ALL IMMEDIATE")
    conn.execute("SET CONSTRAINTS ALL DEFERRED")
    return rid


def sql_metrics(conn: psycopg.Connection, rid: int, *params: float) -> dict[str, Any]:
    from psycopg.rows import dict_row

    with conn.cursor(row_factory=dict_row) as cur:
        if params:
            cur.execute("SELECT * FROM iia_api.run_metrics_for(%s, %s, %s, %s)", (rid, *params))
        else:
            cur.execute("SELECT * FROM iia_api.run_metrics WHERE run_id = %s", (rid,))
        row = cur.fetchone()
    assert row is not None
    return dict(row)


def walk(points: list[tuple[float, float]], dt: int = 250) -> tuple[Any, Any, Any]:
    """Samples at the given x-y points, z = 0, velocity towards the next point (per second)."""
    p = np.array([[x, y, 0.0] for x, y in points])
    d = np.diff(p, axis=0)
    vel = np.vstack([d, d[-1:]]) * (1000.0 / dt)
    t = np.arange(len(p)) * dt
    return t, p, vel


def test_straight_line(conn: psycopg.Connection) -> None:
    tid = new_terrain(conn)
    t, p, v = walk([(3 * i, 4 * i) for i in range(20)])
    m = sql_metrics(conn, store_trace(conn, tid, t, p, v))
    assert m["cd"] == pytest.approx(1.0, abs=1e-12)
    assert m["ccd"] == 0 and m["mcdd"] == 0
    assert m["nrd_r"] == pytest.approx(1.0) and m["nrd_mean"] == pytest.approx(0.0, abs=1e-9)
    assert m["path_length"] == pytest.approx(95.0) and m["h_sl_deg"] == pytest.approx(53.130102)
    assert m["hrl"] == pytest.approx(100.0) and m["fcd"] == 19 * 250
    assert m["n_observations"] == 20 and m["elapsed_ms"] == 19 * 250 and m["idle_ms"] == 0


def test_efficiency_is_sl_over_path_and_null_without_a_path(conn: psycopg.Connection) -> None:
    """Table 5.1's straight-line efficiency: 1 on a straight walk, 1/3 on three sides of a
    square between its corners, NULL when the samples never move (path length 0)."""
    tid = new_terrain(conn)
    t, p, v = walk([(3 * i, 4 * i) for i in range(20)])
    assert sql_metrics(conn, store_trace(conn, tid, t, p, v))["efficiency"] == pytest.approx(1.0)
    pts = (
        [(float(i), 0.0) for i in range(11)]
        + [(10.0, float(i)) for i in range(1, 11)]
        + [(10.0 - i, 10.0) for i in range(1, 11)]
    )
    t, p, v = walk(pts)
    m = sql_metrics(conn, store_trace(conn, tid, t, p, v, start_dest=((0, 0, 0), (0, 10, 0))))
    assert m["efficiency"] == pytest.approx(10.0 / 30.0) and m["cd"] == pytest.approx(3.0)
    t, p, v = walk([(5.0, 5.0)] * 7)  # every sample at one point: path length 0
    m = sql_metrics(conn, store_trace(conn, tid, t, p, v, start_dest=((0, 0, 0), (0, 10, 0))))
    assert m["path_length"] == 0 and m["efficiency"] is None
    assert m["straight_line_distance"] == pytest.approx(10.0)


def test_square_with_navpoints(conn: psycopg.Connection) -> None:
    """Three sides of a 10 x 10 square from (0,0) to (0,10): two right-angle turns."""
    tid = new_terrain(conn)
    pts = (
        [(float(i), 0.0) for i in range(11)]
        + [(10.0, float(i)) for i in range(1, 11)]
        + [(10.0 - i, 10.0) for i in range(1, 11)]
    )
    t, p, v = walk(pts)
    rid = store_trace(conn, tid, t, p, v, start_dest=((0, 0, 0), (0, 10, 0)))
    m = sql_metrics(conn, rid)
    assert m["straight_line_distance"] == pytest.approx(10.0)
    assert m["cd"] == pytest.approx(3.0)
    assert m["ccd"] == pytest.approx(math.pi)  # two corners of 90 degrees
    # each corner pair: ChD = pi/2, |B| = 1, SL = 10 -> 5 pi; mean over 29 pairs
    assert m["mcdd"] == pytest.approx(2 * (math.pi / 2) * 10 / 29)
    assert m["h_sl_deg"] == pytest.approx(90.0)
    # headings 0 (10 samples), 90 (10), 180 (11 incl. last) minus H_SL 90
    c = 10 * math.cos(-math.pi / 2) + 10 + 11 * math.cos(math.pi / 2)
    s = 10 * math.sin(-math.pi / 2) + 0 + 11 * math.sin(math.pi / 2)
    assert m["nrd_r"] == pytest.approx(math.hypot(c, s) / 31)
    assert m["sl_from"] == "run"


def test_zigzag(conn: psycopg.Connection) -> None:
    tid = new_terrain(conn)
    pts = [(float(i), float(i % 2)) for i in range(11)]  # 45-degree zig-zag
    t, p, v = walk(pts)
    m = sql_metrics(conn, store_trace(conn, tid, t, p, v))
    assert m["ccd"] == pytest.approx(9 * math.pi / 2)  # 9 turns of 90 degrees
    assert m["cd"] == pytest.approx(10 * math.sqrt(2) / math.hypot(10, 0))
    # headings alternate +45, -45 (the last repeats the previous): 5 x +45, 6 x -45
    assert m["nrd_mean"] == pytest.approx(-math.degrees(math.atan(1 / 11)))
    assert m["nrd_r"] == pytest.approx(
        math.hypot(11 * math.cos(math.pi / 4), 1 * math.sin(math.pi / 4)) / 11
    )
    # every sample changes heading by 90 degrees: 10 runs of S = sqrt 2
    assert m["hrl"] == pytest.approx(100 * math.sqrt(2) / (10 * math.sqrt(2)))


def test_circle(conn: psycopg.Connection) -> None:
    tid = new_terrain(conn)
    n = 72
    ang = np.linspace(0, 2 * np.pi * (n - 1) / n, n)
    pts = [(100 * math.cos(a), 100 * math.sin(a)) for a in ang]
    t, p, v = walk(pts)
    m = sql_metrics(conn, store_trace(conn, tid, t, p, v))
    assert m["ccd"] == pytest.approx((n - 2) * 2 * math.pi / n)
    assert m["nrd_r"] < 0.05  # headings all around the circle
    chord = 2 * 100 * math.sin(math.pi / n)
    assert m["path_length"] == pytest.approx((n - 1) * chord)


def test_pauses(conn: psycopg.Connection) -> None:
    """A walk that stands still twice: repeated positions are dropped, the time is idle."""
    tid = new_terrain(conn)
    xs = [0, 1, 2, 3, 3, 3, 3, 4, 5, 5, 5, 6]
    t = np.arange(len(xs)) * 250
    p = np.array([[x, 0.0, 0.0] for x in xs])
    v = np.array(
        [[0.0 if i + 1 < len(xs) and xs[i + 1] == xs[i] else 4.0, 0.0, 0.0] for i in range(len(xs))]
    )
    m = sql_metrics(conn, store_trace(conn, tid, t, p, v))
    assert m["idle_ms"] == 5 * 250 and m["moving_ms"] == 6 * 250
    assert m["elapsed_ms"] == 11 * 250 and m["cd"] == pytest.approx(1.0)
    assert m["ccd"] == 0 and m["n_observations"] == 12


def test_v_min_is_in_metres_per_second(conn: psycopg.Connection) -> None:
    """The same samples at 0.5 units/s: moving on a metre terrain (0.5 m/s >= 0.01905 m/s),
    standing on a UT2004 terrain (0.5 uu/s < 1 uu/s); an explicit v_min in m/s is converted
    by each terrain's unit_m."""
    ut, metre = new_terrain(conn), new_terrain(conn, 1.0)
    t, p, v = walk([(0.125 * i, 0.0) for i in range(9)])  # 0.5 units/s
    on_ut = sql_metrics(conn, store_trace(conn, ut, t, p, v))
    rid = store_trace(conn, metre, t, p, v)
    on_m = sql_metrics(conn, rid)
    assert on_ut["n_moving"] == 0 and on_ut["moving_ms"] == 0 and on_ut["hrl"] is None
    assert on_m["n_moving"] == 9 and on_m["moving_ms"] == 8 * 250
    assert on_m["hrl"] == pytest.approx(100.0)
    # 0.4 m/s: 0.5 units/s on the metre terrain is still moving, 0.6 m/s is not
    assert sql_metrics(conn, rid, 0.4, 0.0, 0.005)["n_moving"] == 9
    assert sql_metrics(conn, rid, 0.6, 0.0, 0.005)["n_moving"] == 0


def _random_trace(rng: np.random.Generator, n: int) -> tuple[Any, Any, Any, Any]:
    t = np.cumsum(rng.integers(200, 300, n))
    heading = np.cumsum(rng.normal(0, 0.3, n))
    heading[rng.random(n) < 0.2] = 0.0  # repeated and near-repeated headings
    heading[rng.random(n) < 0.1] += 1e-5
    speed = rng.uniform(0, 500, n)
    speed[rng.random(n) < 0.1] = 0.0
    vel = np.column_stack([speed * np.cos(heading), speed * np.sin(heading), rng.normal(0, 5, n)])
    step = vel[:, :2] * 0.25
    step[rng.random(n) < 0.1] = 0.0  # standing still: repeated positions
    xy = np.cumsum(step, axis=0)
    z = np.cumsum(np.where(np.all(step == 0, axis=1), 0.0, rng.normal(0, 1, n)))
    yaw = rng.uniform(0, 65536, n) if rng.random() < 0.5 else None
    return t, np.column_stack([xy, z]), vel, yaw


# v_min in m/s (the terrain of new_terrain has unit_m 0.01905: 0.01905 m/s = 1 uu/s)
@pytest.mark.parametrize(
    "params", [(0.01905, 0.0, 0.005), (50 * 0.01905, 1.0, 5.0), (0.0, 0.0, 0.0)]
)
def test_sql_equals_numpy_reference(conn: psycopg.Connection, params: tuple[float, ...]) -> None:
    rng = np.random.default_rng(7)
    tid = new_terrain(conn)
    for k in range(6):
        t, xyz, vel, yaw = _random_trace(rng, int(rng.integers(5, 300)))
        sd = (xyz[0] + 3, xyz[-1] - 2) if k % 2 else None
        rid = store_trace(conn, tid, t, xyz, vel, yaw, start_dest=sd)
        got = sql_metrics(conn, rid, *params)
        want = reference_metrics(
            t,
            xyz,
            vel,
            yaw,
            sl_points=sd,
            v_min=params[0] / 0.01905,
            ccd_jitter_deg=params[1],
            hrl_jitter_deg=params[2],
        )
        for key, value in want.items():
            if value is None:
                assert got[key] is None, key
            else:
                assert got[key] == pytest.approx(value, rel=1e-9, abs=1e-9), key
        if got["hrl"] is not None:  # docs/metrics.md: HRL <= 100 / the number of runs
            assert got["heading_runs"] > 0
            assert got["hrl"] * got["heading_runs"] <= 100 * (1 + 1e-12)


def test_hrl_is_100_over_the_runs_when_they_are_straight(conn: psycopg.Connection) -> None:
    """Straight runs of different lengths (3, 1, 5, 2 steps): HRL = 100 / 4 exactly, the
    chords covering the path; a bend inside a run (below the jitter) keeps the run but makes
    its chord shorter than its path, so HRL falls below 100 / k."""
    tid = new_terrain(conn)
    pts, x, y = [(0.0, 0.0)], 0.0, 0.0
    for steps, (dx, dy) in zip(
        (3, 1, 5, 2), ((100, 0), (0, 100), (100, 0), (0, -100)), strict=True
    ):
        for _ in range(steps):
            x, y = x + dx, y + dy
            pts.append((x, y))
    t, p, v = walk(pts)
    m = sql_metrics(conn, store_trace(conn, tid, t, p, v))
    assert m["heading_runs"] == 4
    assert m["hrl"] == pytest.approx(100 / 4)
    # one run of two steps at headings 0 and 0.004 degrees: one run, chord < path
    a = math.radians(0.004)
    t, p, v = walk([(0.0, 0.0), (1e5, 0.0), (1e5 + 1e5 * math.cos(a), 1e5 * math.sin(a))])
    m = sql_metrics(conn, store_trace(conn, tid, t, p, v))
    assert m["heading_runs"] == 1
    assert m["hrl"] < 100 and m["hrl"] == pytest.approx(100 * math.hypot(p[2][0], p[2][1]) / 2e5)


finite = st.floats(-1e4, 1e4, allow_nan=False)


@settings(
    max_examples=15, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    dx=finite,
    dy=finite,
    theta=st.floats(0, 2 * math.pi),
    scale=st.floats(0.1, 100),
    seed=st.integers(0, 1000),
)
def test_invariants(
    conn: psycopg.Connection, dx: float, dy: float, theta: float, scale: float, seed: int
) -> None:
    """Translation, rotation and scaling change no metric but lengths; reversal keeps CD, CCD."""
    rng = np.random.default_rng(seed)
    n = 40
    heading = np.cumsum(rng.normal(0, 0.5, n))
    vel = np.column_stack([400 * np.cos(heading), 400 * np.sin(heading), np.zeros(n)])
    xyz = np.column_stack([np.cumsum(vel[:, :2] * 0.25, axis=0), rng.normal(0, 3, n)])
    t = np.arange(n) * 250
    tid = new_terrain(conn)
    base = sql_metrics(conn, store_trace(conn, tid, t, xyz, vel))
    c, s = math.cos(theta), math.sin(theta)
    rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    moved = xyz @ rot.T * scale + np.array([dx, dy, 7.0])
    m = sql_metrics(conn, store_trace(conn, tid, t, moved, vel @ rot.T * scale))
    invariant = ("cd", "efficiency", "ccd", "mcdd", "nrd_r", "nrd_mean", "nrd_skew", "nrd_kurtosis")
    for key in (*invariant, "hrl", "fcd"):
        assert m[key] == pytest.approx(base[key], rel=1e-6, abs=1e-6), key
    assert m["path_length"] == pytest.approx(base["path_length"] * scale, rel=1e-9)
    rev = sql_metrics(conn, store_trace(conn, tid, t, xyz[::-1].copy(), -vel[::-1]))
    assert rev["cd"] == pytest.approx(base["cd"], rel=1e-9)
    assert rev["ccd"] == pytest.approx(base["ccd"], rel=1e-9, abs=1e-9)
