"""Measurement profiles stored and used: `iia measure` stores each run's preprocessed trace
and its metrics, equal to the in-memory pipeline; a change of the run invalidates them;
statistics and assessments with a measurement read them (computing missing ones on
demand), equal to the stored raw metrics for `raw` and for a profile that changes nothing;
profile CRUD over the CLI and HTTP."""

from __future__ import annotations

import json
import math
import uuid
from typing import Any

import numpy as np
import psycopg
import pytest
from fastapi.testclient import TestClient
from psycopg.rows import dict_row
from typer.testing import CliRunner

from service.cli.main import app as cli
from service.measure.metrics import METRIC_KEYS, trace_metrics
from service.measure.preprocess import apply_profile
from service.measure.profiles import BUILTIN, save_measurement
from service.measure.spec import MeasurementSpec
from service.measure.store import load_measured, run_contexts
from service.measure.trace import load_traces
from service.stats.descriptive import category_statistics
from service.stats.groups import Group
from tests.test_metrics import new_terrain, store_trace
from tests.test_preprocess import noisy, polyline, with_stops

runner = CliRunner()


def gps_terrain(db: psycopg.Connection, runs: int = 3) -> tuple[str, list[int]]:
    """A metre terrain with noisy 1 s walks with stops (H1) and clean ones (BOT), committed."""
    tid = new_terrain(db, 1.0)
    name = db.execute("SELECT name FROM iia.terrain WHERE id = %s", (tid,)).fetchone()[0]  # type: ignore[index]
    rids = []
    for k in range(runs):
        tr, _ = with_stops(noisy(polyline(), 3.0, 0.9, k), [80], 30, seed=k)
        rids.append(store_trace(db, tid, tr.t_ms, tr.xyz, tr.v))
    for k in range(runs):
        clean = polyline()
        xyz = clean.xyz @ np.diag([1.0 + 0.05 * k, 1.0, 1.0])  # a little wider each
        rid = store_trace(db, tid, clean.t_ms, xyz, clean.v)
        db.execute("UPDATE iia.run SET category = 'BOT' WHERE id = %s", (rid,))
        rids.append(rid)
    db.commit()
    return str(name), rids


def measured_row(db: psycopg.Connection, rid: int, name: str) -> dict[str, Any] | None:
    with db.cursor(row_factory=dict_row) as cur:
        cur.execute(
            "SELECT * FROM iia.measured_run WHERE run_id = %s AND measurement = %s", (rid, name)
        )
        row = cur.fetchone()
    db.rollback()
    return row


def test_measure_stores_the_pipeline_and_its_metrics(db: psycopg.Connection) -> None:
    terrain, rids = gps_terrain(db)
    out = runner.invoke(cli, ["measure", "--profile", "gps", "--terrain", terrain])
    assert out.exit_code == 0, out.output
    assert json.loads(out.output)["runs"] == len(rids)
    spec = BUILTIN["gps"]
    raw, ctx = load_traces(db, rids), run_contexts(db, rids)
    stored = load_measured(db, "gps", rids)
    for rid in rids:
        want = apply_profile(spec, raw[rid], 1.0)
        got = stored[rid]
        assert np.array_equal(got.t_ms, want.t_ms) and np.array_equal(got.xyz, want.xyz)
        assert np.array_equal(got.v, want.v)
        m = trace_metrics(
            want,
            sl_from=ctx[rid].sl_points,
            v_min=spec.metrics.v_min_mps,
            ccd_jitter_deg=spec.metrics.ccd_jitter_deg,
            hrl_jitter_deg=spec.metrics.hrl_jitter_deg,
        )
        row = measured_row(db, rid, "gps")
        assert row is not None and row["spec_digest"] == spec.digest()
        assert {k: row[k] for k in METRIC_KEYS} == m
        assert row["sl_from"] == "observations"
    # nothing missing: a second run measures nothing
    again = runner.invoke(cli, ["measure", "--profile", "gps", "--terrain", terrain])
    assert json.loads(again.output)["runs"] == 0
    forced = runner.invoke(cli, ["measure", "--profile", "gps", "--terrain", terrain, "--force"])
    assert json.loads(forced.output)["runs"] == len(rids)


def test_changing_a_run_invalidates_its_measurements(db: psycopg.Connection) -> None:
    terrain, rids = gps_terrain(db, runs=2)
    assert runner.invoke(cli, ["measure", "--profile", "gps", "--terrain", terrain]).exit_code == 0
    a, b, c, d = rids
    # its samples change: gone in the same transaction, before COMMIT
    db.execute("UPDATE iia.observation SET vx = vx + 1 WHERE run_id = %s AND seq = 5", (a,))
    assert db.execute(
        "SELECT count(*) FROM iia.measured_run WHERE run_id = %s", (a,)
    ).fetchone() == (0,)
    db.commit()
    db.execute("UPDATE iia.run SET category = 'H2' WHERE id = %s", (b,))
    db.commit()
    assert measured_row(db, a, "gps") is None and measured_row(db, b, "gps") is None
    assert measured_row(db, c, "gps") is not None
    # a terrain's unit: every run of it, and the stored raw metrics follow the new unit
    tid = db.execute("SELECT terrain_id FROM iia.run WHERE id = %s", (c,)).fetchone()[0]  # type: ignore[index]
    before = db.execute(
        "SELECT n_moving FROM iia.run_metric_store WHERE run_id = %s", (c,)
    ).fetchone()
    db.execute("UPDATE iia.terrain SET unit_m = 100 WHERE id = %s", (tid,))  # v_min 0.0002 u/s
    db.commit()
    assert measured_row(db, c, "gps") is None and measured_row(db, d, "gps") is None
    after = db.execute(
        "SELECT n_moving FROM iia.run_metric_store WHERE run_id = %s", (c,)
    ).fetchone()
    assert before is not None and after is not None and after[0] >= before[0]
    db.execute("UPDATE iia.terrain SET unit_m = 1 WHERE id = %s", (tid,))
    db.commit()
    # deleting the run deletes its rows
    assert runner.invoke(cli, ["measure", "--profile", "gps", "--terrain", terrain]).exit_code == 0
    db.execute("DELETE FROM iia.run WHERE id = %s", (d,))
    db.commit()
    assert measured_row(db, d, "gps") is None


def _stats(db: psycopg.Connection, tid: int, measurement: str) -> list[dict[str, Any]]:
    groups = [Group("H1", ("H1",)), Group("BOT", ("BOT",))]
    return category_statistics(db, [tid], groups, ["cd", "ccd", "nrd_r", "hrl"], measurement=measurement)  # fmt: skip


def test_stats_with_a_measurement(db: psycopg.Connection) -> None:
    """gps: the noisy walks' CCD falls (to within 30 % of the clean walks', as the smoothing
    tolerance says), the clean walks' barely moves; raw and a profile that changes nothing
    equal the stored metrics."""
    terrain, rids = gps_terrain(db)
    tid = db.execute("SELECT id FROM iia.terrain WHERE name = %s", (terrain,)).fetchone()[0]  # type: ignore[index]
    out = runner.invoke(cli, ["stats", "--terrain", terrain, "--json", "-m", "ccd"])
    base = json.loads(out.output)
    raw = runner.invoke(
        cli, ["stats", "--terrain", terrain, "--json", "-m", "ccd", "--measurement", "raw"]
    )
    assert json.loads(raw.output)["rows"] == base["rows"]
    gps = runner.invoke(
        cli, ["stats", "--terrain", terrain, "--json", "-m", "ccd", "--measurement", "gps"]
    )
    assert gps.exit_code == 0, gps.output  # computed on demand
    rows = {r["category"]: r for r in json.loads(gps.output)["rows"]}
    before = {r["category"]: r for r in base["rows"]}
    assert rows["H1"]["n"] == before["H1"]["n"] == 3
    assert rows["H1"]["mean"] < before["H1"]["mean"] / 10
    assert rows["H1"]["mean"] == pytest.approx(rows["BOT"]["mean"], rel=0.3)
    assert rows["BOT"]["mean"] == pytest.approx(before["BOT"]["mean"], rel=0.1)
    # a saved profile without steps, at the default thresholds: the raw statistics (numpy)
    name = f"same-{uuid.uuid4().hex[:6]}"
    save_measurement(db, name, MeasurementSpec())
    db.commit()
    assert runner.invoke(cli, ["measure", "--profile", name]).exit_code == 0
    for a, b in zip(_stats(db, tid, name), _stats(db, tid, "raw"), strict=True):
        for k in ("n", "mean", "median", "sd"):
            assert a[k] == pytest.approx(b[k], rel=1e-9, abs=1e-12), (a["metric"], k)


def test_http_stats_assessment_and_profiles(client: TestClient, db: psycopg.Connection) -> None:
    terrain, rids = gps_terrain(db, runs=2)
    r = client.get("/stats", params={"terrain": terrain, "metric": "ccd", "measurement": "gps"})
    assert r.status_code == 200, r.text
    assert r.json()["measurement"] == "gps" and measured_row(db, rids[0], "gps") is not None
    raw = client.get("/stats", params={"terrain": terrain, "metric": "ccd"}).json()
    assert raw["measurement"] == "raw" and raw["rows"] != r.json()["rows"]
    a = client.get(
        f"/runs/{rids[0]}/assessment", params={"profile": "reference", "measurement": "gps"}
    )
    assert a.status_code == 200, a.text
    value = {m["metric"]: m["value"] for m in a.json()["metrics"]}["ccd"]
    assert value == pytest.approx(measured_row(db, rids[0], "gps")["ccd"])  # type: ignore[index]
    assert (
        client.get("/stats", params={"terrain": terrain, "measurement": "nope"}).status_code == 404
    )
    # CRUD
    name = f"http-{uuid.uuid4().hex[:6]}"
    spec = {"resample": {"by": "time", "step": 2}, "metrics": {"hrl_jitter_deg": 5}}
    put = client.put(f"/measurements/{name}", json=spec)
    assert put.status_code == 200, put.text
    assert put.json()["spec"]["resample"] == {"by": "time", "step": 2.0}
    assert client.get(f"/measurements/{name}").json()["digest"] == put.json()["digest"]
    names = [p["name"] for p in client.get("/measurements").json()]
    assert names[:2] == ["raw", "gps"] and name in names
    assert client.put("/measurements/gps", json=spec).status_code == 409
    bad = client.put(f"/measurements/{name}", json={"resample": {"by": "space", "step": 1}})
    assert bad.status_code == 422
    assert client.put(f"/measurements/{name}", json={"smooth": {"window": 3}}).status_code == 422
    # measuring with it, then replacing it, deletes its measurements
    assert client.get("/stats", params={"terrain": terrain, "measurement": name}).status_code == 200
    assert measured_row(db, rids[0], name) is not None
    client.put(f"/measurements/{name}", json={"resample": {"by": "time", "step": 3}})
    assert measured_row(db, rids[0], name) is None
    assert client.delete(f"/measurements/{name}").status_code == 204
    assert client.get(f"/measurements/{name}").status_code == 404
    assert client.delete("/measurements/raw").status_code == 409


def test_cli_profiles_and_bad_specs(tmp_path: Any) -> None:
    name = f"cli-{uuid.uuid4().hex[:6]}"
    spec = tmp_path / "m.json"
    spec.write_text(json.dumps({"stops": {"dist_threshold_m": 5}, "description": "mine"}))
    out = runner.invoke(cli, ["measurement", "save", name, "--file", str(spec)])
    assert out.exit_code == 0, out.output
    shown = json.loads(runner.invoke(cli, ["measurement", "show", name]).output)
    assert shown["spec"]["stops"]["dist_threshold_m"] == 5 and not shown["builtin"]
    listed = json.loads(runner.invoke(cli, ["measurement", "list"]).output)
    assert [p["name"] for p in listed][:2] == ["raw", "gps"]
    bad = runner.invoke(cli, ["measurement", "save", name, "--spec", '{"stops": {"x": 1}}'])
    assert bad.exit_code == 2 and "stops.x" in bad.output
    assert runner.invoke(cli, ["measurement", "save", "gps", "--spec", "{}"]).exit_code == 2
    assert runner.invoke(cli, ["measurement", "delete", name]).exit_code == 0
    assert runner.invoke(cli, ["measurement", "show", name]).exit_code == 2
    assert math.isfinite(float(BUILTIN["gps"].smooth.accel_noise_mps2))  # type: ignore[union-attr]
