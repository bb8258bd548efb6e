"""The sensor model: fixes every interval, correlated position noise of the set SD and
correlation time, outages at the set rate and length, velocities from fixes or Doppler-like."""

from __future__ import annotations

import math

import numpy as np
import pytest

from service.locomotion import LocomotionParams, walk
from service.measure.trace import Trace
from service.sensor import SensorParams, sense

LINE = np.array([[0.0, 0.0, 0.0], [20_000.0, 0.0, 0.0]])


def true_walk(unit_m: float = 1.0) -> Trace:
    """A bot walking 20 km at 1.25 m/s (4.4 hours), sampled every 250 ms."""
    return walk(
        LINE / unit_m, LocomotionParams(model="constant", speed_m_s=1.25), unit_m=unit_m, seed=0
    )


def truth_at(tr: Trace, t_ms: np.ndarray) -> np.ndarray:
    return np.column_stack([np.interp(t_ms, tr.t_ms, tr.xyz[:, k]) for k in range(3)])


def test_sensing_is_seeded_and_records_fixes_without_yaw() -> None:
    tr = true_walk()
    p = SensorParams(dropout_rate=0.1, interval_jitter_ms=50)
    a, b, c = (
        sense(tr, p, unit_m=1.0, seed=1),
        sense(tr, p, unit_m=1.0, seed=1),
        sense(tr, p, unit_m=1.0, seed=2),
    )
    assert np.array_equal(a.t_ms, b.t_ms) and np.array_equal(a.xyz, b.xyz)
    assert not np.array_equal(a.xyz[:100], c.xyz[:100])
    assert a.yaw is None
    # the first and the last slot are kept (each a fix within its jitter of the slot)
    assert tr.t_ms[0] <= a.t_ms[0] < tr.t_ms[0] + 4 * 50
    assert tr.t_ms[-1] - 1000 - 4 * 50 < a.t_ms[-1] <= tr.t_ms[-1]
    assert np.all(np.diff(a.t_ms) > 0)
    clean = sense(tr, SensorParams(noise_sd_m=0.0), unit_m=1.0, seed=0)
    assert np.all(np.diff(clean.t_ms) == 1000)
    assert np.allclose(clean.xyz, truth_at(tr, clean.t_ms.astype(float)))


@pytest.mark.parametrize(("sd", "tau", "unit_m"), [(3.0, 5.0, 1.0), (1.5, 20.0, 0.01905)])
def test_position_noise_has_the_set_sd_and_correlation_time(
    sd: float, tau: float, unit_m: float
) -> None:
    tr = true_walk(unit_m)
    fixes = sense(tr, SensorParams(noise_sd_m=sd, noise_tau_s=tau), unit_m=unit_m, seed=3)
    err = (fixes.xyz - truth_at(tr, fixes.t_ms.astype(float))) * unit_m
    n = len(err)
    # the SD of a correlated series' sample SD grows with tau: n_eff ~ n / (2 tau)
    assert np.std(err[:, 0]) == pytest.approx(sd, rel=4 * math.sqrt(2 * tau / n) + 0.02)
    assert np.std(err[:, 1]) == pytest.approx(sd, rel=4 * math.sqrt(2 * tau / n) + 0.02)
    assert np.all(err[:, 2] == 0.0)
    for lag in (1, 3, 10):
        for k in (0, 1):
            r = float(np.corrcoef(err[:-lag, k], err[lag:, k])[0, 1])
            assert r == pytest.approx(math.exp(-lag / tau), abs=0.06)


def test_outages_drop_the_set_share_in_runs_of_the_set_length() -> None:
    tr = true_walk()
    p = SensorParams(noise_sd_m=0.0, dropout_rate=0.15, dropout_mean_s=6.0)
    fixes = sense(tr, p, unit_m=1.0, seed=4)
    slots = (tr.t_ms[-1] - tr.t_ms[0]) // 1000 + 1
    gaps = np.diff(fixes.t_ms) // 1000 - 1  # missing fixes between consecutive ones
    outages = gaps[gaps > 0]
    assert 1 - len(fixes) / slots == pytest.approx(0.15, abs=0.02)
    assert outages.mean() == pytest.approx(6.0, rel=0.12)


def test_velocities_from_fixes_are_central_differences() -> None:
    tr = true_walk()
    fixes = sense(tr, SensorParams(dropout_rate=0.2), unit_m=1.0, seed=5)
    t, x = fixes.t_ms.astype(float) / 1000.0, fixes.xyz
    k = 17
    assert fixes.v[k] == pytest.approx((x[k + 1] - x[k - 1]) / (t[k + 1] - t[k - 1]))
    assert fixes.v[0] == pytest.approx((x[1] - x[0]) / (t[1] - t[0]))
    assert fixes.v[-1] == pytest.approx((x[-1] - x[-2]) / (t[-1] - t[-2]))


def test_doppler_velocities_are_the_true_velocity_plus_noise() -> None:
    tr = true_walk()
    fixes = sense(tr, SensorParams(velocity="doppler", doppler_sd_m_s=0.2), unit_m=1.0, seed=6)
    err = fixes.v - np.array([1.25, 0.0, 0.0])
    assert np.std(err[:, 0]) == pytest.approx(0.2, rel=0.05)
    assert abs(np.mean(err[:, 1])) < 0.01 and np.all(err[:, 2] == 0)
