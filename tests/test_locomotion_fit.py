"""Fitting the walker: synthetic walkers with known parameters (walk(), and walk() + sense()
for GPS-like recordings) are recovered within stated tolerances; what the traces cannot show
is reported as kept; `iia fit locomotion` stores the fit in a profile, keeping its IIA*
parameters."""

from __future__ import annotations

import json
import math

import numpy as np
import psycopg
import pytest
from typer.testing import CliRunner

from service.cli.main import app as cli
from service.follow import follow_run
from service.locomotion import LocomotionParams, walk
from service.locomotion_fit import LocomotionFit, fit_locomotion
from service.measure.trace import Trace
from service.profiles import ProfileBody, get_param_profile, save_profile
from service.routing import RouteRequest, plan_and_store
from service.sensor import SensorParams, sense
from tests.support.graphs import Grid, ensure_utm_grid

TRUTH = LocomotionParams(
    speed_m_s=1.3,
    speed_sd_m_s=0.15,
    speed_var_m_s=0.1,
    speed_tau_s=8.0,
    pause_per_km=3.0,
    pause_median_s=6.0,
    pause_sigma=0.6,
    turn_rate_deg_s=70.0,
    wander_sd_m=0.3,
    wander_tau_s=5.0,
    wander_max_m=0.9,
)
#: A phone's GPS: 1 s fixes, 2 m of noise correlated over 5 s, 5 % of fixes lost in outages.
GPS = SensorParams(noise_sd_m=2.0, noise_tau_s=5.0, dropout_rate=0.05, dropout_mean_s=3.0)
RUNS = 32


def city_route(rng: np.random.Generator, legs: int = 14) -> np.ndarray:
    """Streets of 30-150 m meeting at right angles, 45° and shallow bends (m)."""
    p = [np.zeros(3)]
    heading = rng.uniform(0, 2 * math.pi)
    for _ in range(legs):
        heading += rng.choice([-math.pi / 2, math.pi / 2, -math.pi / 4, math.pi / 4, 0.3, -0.3])
        p.append(p[-1] + rng.uniform(30, 150) * np.array([math.cos(heading), math.sin(heading), 0]))
    return np.asarray(p)


def synthetic(truth: LocomotionParams, sensor: SensorParams | None) -> list[Trace]:
    rng = np.random.default_rng(0)
    out = []
    for i in range(RUNS):
        tr = walk(city_route(rng), truth, unit_m=1.0, dt_ms=250, seed=100 + i)
        out.append(sense(tr, sensor, unit_m=1.0, seed=200 + i) if sensor is not None else tr)
    return out


def rel(fit: LocomotionFit, name: str) -> float:
    """The fitted value's relative error."""
    return abs(float(getattr(fit.locomotion, name)) / float(getattr(TRUTH, name)) - 1)


def test_a_clean_walker_is_recovered() -> None:
    fit = fit_locomotion(synthetic(TRUTH, None), 1.0, seed=1)
    assert fit.sensor is None and not fit.report["sensor_recorded"]
    assert fit.report["runs"] == RUNS and fit.report["kept"] == {}
    # between runs: RUNS per-run speeds, so the mean within ~2 standard errors
    assert abs(fit.locomotion.speed_m_s - 1.3) < 2.5 * 0.15 / math.sqrt(RUNS)  # type: ignore[operator]
    tolerances = {
        "speed_sd_m_s": 0.3,
        "speed_var_m_s": 0.15,
        "speed_tau_s": 0.2,
        "pause_per_km": 0.2,
        "pause_median_s": 0.15,
        "pause_sigma": 0.25,
        "turn_rate_deg_s": 0.1,
        "wander_sd_m": 0.15,
        "wander_tau_s": 0.3,
        "wander_max_m": 0.15,
    }
    errors = {k: round(rel(fit, k), 3) for k in tolerances}
    assert all(errors[k] <= tol for k, tol in tolerances.items()), errors
    assert fit.locomotion.rest_at_ends is True


def test_a_gps_recorded_walker_and_its_sensor_are_recovered() -> None:
    truth = TRUTH.model_copy(update={"pause_median_s": 20.0})  # stops long enough to see
    fit = fit_locomotion(synthetic(truth, GPS), 1.0, seed=1)
    assert fit.report["sensor_recorded"] and fit.sensor is not None
    s = fit.sensor
    assert s.interval_ms == 1000 and s.velocity == "fixes"
    assert s.dropout_rate == pytest.approx(0.05, abs=0.01)
    assert s.dropout_mean_s == pytest.approx(3.0, rel=0.15)
    assert s.noise_sd_m == pytest.approx(2.0, rel=0.15)
    assert s.noise_tau_s == pytest.approx(5.0, rel=0.3)
    assert s.noise_z_sd_m == 0.0
    loco = fit.locomotion
    assert loco.speed_m_s == pytest.approx(1.3, rel=0.06)
    assert loco.speed_sd_m_s == pytest.approx(0.15, rel=0.35)
    assert loco.pause_per_km == pytest.approx(3.0, rel=0.25)
    assert loco.pause_median_s == pytest.approx(20.0, rel=0.25)
    assert loco.pause_sigma == pytest.approx(0.6, rel=0.35)
    # what 1 s fixes with 2 m of noise cannot show keeps its default, and the report says why
    kept = fit.report["kept"]
    for name in ("turn_rate_deg_s", "wander_sd_m", "wander_tau_s"):
        assert name in kept and getattr(loco, name) == getattr(LocomotionParams(), name)
    assert "not identifiable" in kept["turn_rate_deg_s"]
    assert "hidden by the sensor noise" in kept["wander_sd_m"]


def test_the_fit_is_seeded() -> None:
    traces = synthetic(TRUTH, None)[:6]
    a = fit_locomotion(traces, 1.0, seed=3)
    b = fit_locomotion(traces, 1.0, seed=3)
    assert a.locomotion == b.locomotion and a.report == b.report


@pytest.fixture(scope="module")
def humans(database_url: str) -> Grid:
    """A georeferenced 20 m grid with 6 runs of category WALKERS walked by TRUTH."""
    grid = ensure_utm_grid(database_url, "fit-utm", 40, 30)
    with psycopg.connect(database_url) as conn:
        for k in range(6):
            body = {"start": grid.ext(1, 1 + k), "destination": grid.ext(38, 28 - k), "seed": k}
            run = plan_and_store(conn, grid.name, RouteRequest.model_validate(body))
            conn.commit()
            follow_run(conn, int(run["run_id"]), locomotion=TRUTH, seed=k)
            conn.execute("UPDATE iia.run SET category = 'WALKERS' WHERE id = %s", (run["run_id"],))
            conn.commit()
    return grid


def test_iia_fit_locomotion_stores_the_walk_in_the_profile(humans: Grid, database_url: str) -> None:
    with psycopg.connect(database_url) as conn:
        save_profile(conn, "fitted", ProfileBody(params={"fov_deg": 70}, description="mine"))  # type: ignore[arg-type]
        conn.commit()
    args = ["fit", "locomotion", "--terrain", humans.name, "--human-category", "WALKERS"]
    out = CliRunner().invoke(cli, [*args, "--profile", "fitted"])
    assert out.exit_code == 0, out.output
    assert "fitted from 6 runs of WALKERS" in out.output and "samples" in out.output
    with psycopg.connect(database_url) as conn:
        stored = get_param_profile(conn, "fitted")
    assert stored["params"] == {"fov_deg": 70} and stored["description"] == "mine"
    loco = LocomotionParams.model_validate(stored["locomotion"])
    assert loco.speed_m_s == pytest.approx(1.3, abs=0.2) and stored["sensor"] is None
    assert stored["fit"]["locomotion"]["runs"] == 6
    # a new profile is created for the terrain; the JSON report says what was fitted
    js = CliRunner().invoke(cli, [*args, "--profile", "fitted-new", "--json"])
    assert js.exit_code == 0, js.output
    report = json.loads(js.output)
    assert report["fit"]["runs"] == 6 and "speed_m_s" in report["fit"]["fitted"]
    with psycopg.connect(database_url) as conn:
        assert get_param_profile(conn, "fitted-new")["terrain"] == humans.name
    missing = CliRunner().invoke(cli, [*args[:5], "NOBODY", "--profile", "x"])
    assert missing.exit_code == 2 and "no runs of category 'NOBODY'" in missing.output
