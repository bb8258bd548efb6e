"""Following with a walker: the terrain's default (human on real-world terrains, the
`ut2004` bot on a UT2004 map), inline locomotion and sensor models, and those of parameter
profiles, over the service function, HTTP and the CLI; the run records what it was followed
with."""

from __future__ import annotations

import json
from collections.abc import Iterator
from typing import Any

import numpy as np
import psycopg
import pytest
from fastapi.testclient import TestClient
from typer.testing import CliRunner

from service.cli.main import app as cli
from service.errors import InvalidInput
from service.follow import follow_run
from service.locomotion import LocomotionParams
from service.measure.trace import load_traces
from service.profiles import ProfileBody, save_profile
from service.routing import RouteRequest, plan_and_store
from service.sensor import SensorParams
from tests.support.graphs import Grid, ensure_grid, ensure_utm_grid

#: A 20 m grid in UTM 32N (a real-world terrain) and the same in a game's frame (srid 0).
REAL, GAME = "walk-utm", "walk-game"
A, B = Grid.ext(1, 1), Grid.ext(14, 9)


@pytest.fixture(scope="module")
def grids(database_url: str) -> tuple[Grid, Grid]:
    real = ensure_utm_grid(database_url, REAL, 16, 12)
    game = ensure_grid(database_url, GAME, 16, 12, spacing=1000.0)
    return real, game


@pytest.fixture
def conn(database_url: str) -> Iterator[psycopg.Connection]:
    with psycopg.connect(database_url) as c:
        yield c


def planned(conn: psycopg.Connection, terrain: str, **req: Any) -> int:
    body = {"start": A, "destination": B, "algorithm": "iia", "seed": 1, **req}
    run = plan_and_store(conn, terrain, RouteRequest.model_validate(body))
    conn.commit()
    return int(run["run_id"])


def followed_with(conn: psycopg.Connection, run_id: int) -> dict[str, Any]:
    row = conn.execute("SELECT params->'follow' FROM iia.run WHERE id = %s", (run_id,)).fetchone()
    assert row is not None
    out: dict[str, Any] = row[0]
    return out


def test_real_world_terrains_walk_human_and_game_terrains_the_bot(
    grids: tuple[Grid, Grid], conn: psycopg.Connection
) -> None:
    human = follow_run(conn, planned(conn, REAL), seed=2)
    assert human.model == "human" and not human.sensor and human.profile is None
    tr = load_traces(conn, [human.run_id])[human.run_id]
    speed = np.linalg.norm(tr.v, axis=1)
    assert speed[0] == 0.0 and speed[-1] == 0.0  # starts and stops at rest
    assert 1.0 < np.median(speed) < 1.8 and np.std(speed[speed > 0.5]) > 0.01
    rec = followed_with(conn, human.run_id)
    assert rec["locomotion"]["model"] == "human" and rec["sensor"] is None
    assert rec["speed"] == pytest.approx(1.4)  # the terrain's walking speed (m/s = units/s)
    bot = follow_run(conn, planned(conn, GAME), seed=2)
    assert bot.model == "ut2004" and bot.speed == pytest.approx(1.4 / 0.01905)
    assert followed_with(conn, bot.run_id)["locomotion"]["model"] == "ut2004"
    speed = np.linalg.norm(load_traces(conn, [bot.run_id])[bot.run_id].v, axis=1)
    # the pawn starts at rest and runs at GroundSpeed, the terrain's walking speed
    assert speed[0] == 0.0 and speed.max() == pytest.approx(1.4 / 0.01905, abs=0.01)
    named = follow_run(conn, bot.run_id, locomotion=LocomotionParams(model="constant"))
    assert named.model == "constant"  # a named walker wins over the terrain's
    speed = np.linalg.norm(load_traces(conn, [bot.run_id])[bot.run_id].v, axis=1)
    assert np.allclose(speed, 1.4 / 0.01905)


def test_locomotion_without_a_model_is_the_terrains_model(
    grids: tuple[Grid, Grid], conn: psycopg.Connection, client: TestClient
) -> None:
    """A locomotion that names no model (`{}`, or parameters only) walks with the terrain's
    model, as a follow without locomotion does: ut2004 on the UT2004 map, human on the
    real-world terrain; the parameters given are kept."""
    game = planned(conn, GAME)
    empty = follow_run(conn, game, locomotion=LocomotionParams.model_validate({}), seed=2)
    assert empty.model == "ut2004" and empty.speed == pytest.approx(1.4 / 0.01905)
    fast = LocomotionParams.model_validate({"tick_hz": 40})
    assert follow_run(conn, game, locomotion=fast, seed=2).model == "ut2004"
    rec = followed_with(conn, game)["locomotion"]
    assert rec["model"] == "ut2004" and rec["tick_hz"] == 40
    r = client.post(f"/runs/{game}/follow", json={"locomotion": {}, "seed": 2})
    assert r.status_code == 200, r.text
    assert r.json()["model"] == "ut2004"
    real = planned(conn, REAL)
    slow = LocomotionParams.model_validate({"speed_m_s": 1.1, "pause_per_km": 0})
    human = follow_run(conn, real, locomotion=slow, seed=2)
    assert human.model == "human"
    assert followed_with(conn, real)["locomotion"]["speed_m_s"] == 1.1
    r = client.post(f"/runs/{real}/follow", json={"locomotion": {}, "seed": 2})
    assert r.status_code == 200 and r.json()["model"] == "human"
    # a named model stays what it is named on either terrain
    named = LocomotionParams.model_validate({"model": "human"})
    assert follow_run(conn, game, locomotion=named, seed=2).model == "human"


def test_inline_locomotion_and_sensor(grids: tuple[Grid, Grid], conn: psycopg.Connection) -> None:
    rid = planned(conn, REAL)
    loco = LocomotionParams(speed_m_s=1.1, speed_sd_m_s=0.0, pause_per_km=0.0)
    stats = follow_run(conn, rid, locomotion=loco, sensor=SensorParams(noise_sd_m=2.0), seed=3)
    tr = load_traces(conn, [rid])[rid]
    assert stats.sensor and tr.yaw is None
    assert set(np.diff(tr.t_ms)) == {1000}
    rec = followed_with(conn, rid)
    assert rec["locomotion"]["speed_m_s"] == 1.1 and rec["sensor"]["noise_sd_m"] == 2.0
    # the same seed, the same trace
    follow_run(conn, rid, locomotion=loco, sensor=SensorParams(noise_sd_m=2.0), seed=3)
    again = load_traces(conn, [rid])[rid]
    assert np.array_equal(again.xyz, tr.xyz) and np.array_equal(again.t_ms, tr.t_ms)
    # the bot, asked for on a real-world terrain, is the earlier follower
    bot = follow_run(conn, rid, locomotion=LocomotionParams(model="constant"), dt_ms=500)
    assert bot.model == "constant" and bot.speed == pytest.approx(1.4)
    with pytest.raises(InvalidInput, match="smooth_radius applies"):
        follow_run(conn, rid, smooth_radius=5.0)


def test_the_ut2004_bot_as_inline_locomotion(
    grids: tuple[Grid, Grid], conn: psycopg.Connection
) -> None:
    rid = planned(conn, GAME)
    loco = LocomotionParams(model="ut2004", speed_m_s=440 * 0.01905)
    stats = follow_run(conn, rid, locomotion=loco, seed=4)
    tr = load_traces(conn, [rid])[rid]
    assert stats.model == "ut2004" and stats.observations == len(tr)
    speed = np.hypot(tr.v[:, 0], tr.v[:, 1])
    assert speed[0] == 0.0 and speed.max() <= 440.05 and np.median(speed) > 430
    dest = conn.execute(
        "SELECT ST_X(n.geom), ST_Y(n.geom) FROM iia.navpoint n JOIN iia.terrain t"
        " ON t.id = n.terrain_id WHERE t.name = %s AND n.ext_id = %s",
        (GAME, B),
    ).fetchone()
    assert dest is not None and np.allclose(tr.xyz[-1, :2], dest, atol=0.01)
    rec = followed_with(conn, rid)
    assert rec["locomotion"]["model"] == "ut2004" and rec["locomotion"]["tick_hz"] == 20
    # corner arcs are the constant bot's: on a UT2004 map it has to be named for them
    with pytest.raises(InvalidInput, match='walker is \'ut2004\'.*"model": "constant"'):
        follow_run(conn, rid, smooth_radius=50.0)
    sharp = follow_run(conn, rid, locomotion={"model": "constant"})
    arcs = follow_run(conn, rid, smooth_radius=50.0, locomotion={"model": "constant"})
    assert arcs.model == "constant" and arcs.path_length < sharp.path_length


def test_a_profiles_walk_is_used_by_runs_planned_with_it_and_by_follows_naming_it(
    grids: tuple[Grid, Grid], conn: psycopg.Connection
) -> None:
    slow = LocomotionParams(speed_m_s=0.8, speed_sd_m_s=0.0, pause_per_km=0.0)
    gps = SensorParams(interval_ms=2000, noise_sd_m=1.0)
    save_profile(
        conn,
        "walk-slow",
        ProfileBody(params={"fov_deg": 80}, locomotion=slow, sensor=gps),  # type: ignore[arg-type]
    )
    save_profile(conn, "walk-plain", ProfileBody(params={"fov_deg": 80}))  # type: ignore[arg-type]
    conn.commit()
    rid = planned(conn, REAL, profile="walk-slow")
    stats = follow_run(conn, rid, seed=1)
    assert stats.profile == "walk-slow" and stats.sensor and stats.speed == pytest.approx(0.8)
    tr = load_traces(conn, [rid])[rid]
    assert np.median(np.diff(tr.t_ms)) == 2000
    # inline locomotion wins over the run's profile (whose sensor then is not used either)
    inline = follow_run(conn, rid, locomotion=LocomotionParams(speed_m_s=1.5), seed=1)
    assert inline.profile is None and not inline.sensor and inline.speed == pytest.approx(1.5)
    # naming a profile: its walk, on a run planned without it
    other = planned(conn, REAL)
    named = follow_run(conn, other, profile="walk-slow")
    assert named.profile == "walk-slow" and followed_with(conn, other)["profile"] == "walk-slow"
    # a profile without a walk: the terrain's walker
    plain = follow_run(conn, planned(conn, REAL, profile="walk-plain"))
    assert plain.profile is None and plain.model == "human" and plain.speed == pytest.approx(1.4)
    # a walk edited by hand into nonsense is a 422, nothing stored
    conn.execute(
        "UPDATE iia.param_profile SET locomotion = '{\"turn_rate_deg_s\": -1}' WHERE name = 'walk-slow'"
    )
    conn.commit()
    before = load_traces(conn, [rid])[rid]
    with pytest.raises(InvalidInput, match="invalid locomotion"):
        follow_run(conn, rid)
    assert np.array_equal(load_traces(conn, [rid])[rid].xyz, before.xyz)


def test_follow_over_http_and_the_cli(
    grids: tuple[Grid, Grid], client: TestClient, conn: psycopg.Connection
) -> None:
    rid = planned(conn, REAL)
    body = {
        "locomotion": {"model": "human", "pause_per_km": 0},
        "sensor": {"noise_sd_m": 1},
        "seed": 4,
    }
    r = client.post(f"/runs/{rid}/follow", json=body)
    assert r.status_code == 200, r.text
    assert r.json()["model"] == "human" and r.json()["sensor"] is True
    bad = client.post(f"/runs/{rid}/follow", json={"locomotion": {"turn_rate_deg_s": 0}})
    assert bad.status_code == 422
    assert client.post(f"/runs/{rid}/follow", json={"locomotoin": {}}).status_code == 422
    put = client.put(
        "/profiles/walk-http", json={"params": {}, "locomotion": {"speed_m_s": 1.2}, "sensor": None}
    )
    assert put.status_code == 200 and put.json()["locomotion"] == {"speed_m_s": 1.2}
    runner = CliRunner()
    out = runner.invoke(cli, ["follow", "--run", str(rid), "--locomotion", '{"model": "constant"}'])
    assert out.exit_code == 0, out.output
    assert json.loads(out.output)["model"] == "constant"
    out = runner.invoke(cli, ["follow", "--run", str(rid), "--profile", "walk-http", "--seed", "2"])
    assert out.exit_code == 0 and json.loads(out.output)["speed"] == pytest.approx(1.2)
    out = runner.invoke(cli, ["follow", "--run", str(rid), "--sensor", "{nope"])
    assert out.exit_code == 2 and "--sensor is not JSON" in out.output
    out = runner.invoke(cli, ["follow", "--run", str(rid), "--locomotion", '{"speed_m_s": -1}'])
    assert out.exit_code == 2 and "speed_m_s" in out.output
    saved = runner.invoke(
        cli,
        ["profile", "save", "walk-cli", "--params", "{}", "--locomotion", '{"pause_per_km": 3}'],
    )
    assert saved.exit_code == 0, saved.output
    shown = json.loads(runner.invoke(cli, ["profile", "show", "walk-cli"]).output)
    assert shown["locomotion"] == {"pause_per_km": 3} and shown["sensor"] is None
