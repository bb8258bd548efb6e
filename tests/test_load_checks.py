"""The warnings of an observation load: samples that cover only part of the route
configuration (with the distances), and samples stored already as another category."""

from __future__ import annotations

import json
from pathlib import Path

import psycopg
import pytest
from fastapi.testclient import TestClient
from typer.testing import CliRunner

from service.cli.main import app
from tests.support.graphs import Grid, ensure_grid

runner = CliRunner()


@pytest.fixture(scope="module")
def line(database_url: str) -> Grid:
    """A metric 10 × 2 grid, 100 m apart, with the route configuration g0_0 → g9_0 (900 m)."""
    g = ensure_grid(database_url, "chk-line", 10, 2, spacing=100.0, unit_m=1.0)
    with psycopg.connect(database_url) as conn:
        conn.execute(
            "INSERT INTO iia.route_config (terrain_id, name, start_id, dest_id)"
            " SELECT %s, 'east', a.id, b.id FROM iia.navpoint a, iia.navpoint b"
            " WHERE a.terrain_id = %s AND b.terrain_id = %s AND a.ext_id = 'g0_0'"
            "   AND b.ext_id = 'g9_0' ON CONFLICT DO NOTHING",
            (g.id, g.id, g.id),
        )
    return g


def trace(tmp_path: Path, name: str, x0: float, x1: float, y: float = 0.0) -> Path:
    """Samples walking along y from x0 to x1 at 1.4 m/s, every 250 ms."""
    path = tmp_path / name
    lines = ["timestamp_ms,x,y,z,vx,vy"]
    x, t = x0, 0
    while x <= x1:
        lines.append(f"{t},{x:.3f},{y},0,1.4,0")
        x, t = x + 0.35, t + 250
    path.write_text("\n".join(lines) + "\n")
    return path


def load(path: Path, terrain: str, category: str, *extra: str) -> tuple[int, str, str]:
    r = runner.invoke(app, ["load", "observations", "--terrain", terrain, "--category", category,
                            "--config", "east", str(path), *extra])  # fmt: skip
    return r.exit_code, r.stdout, r.stderr


def test_a_partial_trace_is_loaded_with_a_warning_naming_the_gaps(line: Grid,
                                                                  tmp_path: Path) -> None:  # fmt: skip
    """The samples end 700 m before the destination (a fifth of the route): loaded, and the
    text and JSON reports say so with the distances; a whole walk gets no warning."""
    part = trace(tmp_path, "part.csv", 0.0, 200.0)
    code, out, err = load(part, line.name, "H1")
    assert code == 0, err
    last = 0.35 * int(200.0 / 0.35)  # the last sample's x
    gap = 900.0 - last
    assert "1 run(s) loaded" in out and "(H1, " in out
    text = " ".join(err.split())
    assert f"the last sample is {gap:,.1f} units ({gap:,.0f} m) from the destination g9_0" \
        " of route configuration 'east', whose ends are 900.0 units apart: the run covers" \
        " only part of the route" in text  # fmt: skip
    assert "first sample" not in text
    whole = trace(tmp_path, "whole.csv", 5.0, 895.0, y=3.0)
    code, out, err = load(whole, line.name, "H1", "--json")
    assert code == 0, err
    run = json.loads(out)["runs"][0]
    assert run["status"] == "loaded" and "warnings" not in run
    late = trace(tmp_path, "late.csv", 450.0, 899.0, y=1.0)
    code, out, err = load(late, line.name, "H1", "--json")
    [warning] = json.loads(out)["runs"][0]["warnings"]
    assert warning.startswith("the first sample is 450.0 units (450 m) from the start g0_0")


def test_samples_stored_as_another_category_say_so(line: Grid, tmp_path: Path) -> None:
    path = trace(tmp_path, "twice.csv", 0.0, 900.0, y=2.0)
    code, out, err = load(path, line.name, "H1", "--json")
    assert code == 0, err
    first = json.loads(out)["runs"][0]["run_id"]
    code, out, err = load(path, line.name, "H1")
    assert f"= run {first}" in out and "category" not in err  # same category: no note
    code, out, err = load(path, line.name, "H4")
    assert code == 0 and f"already stored: {path} twice = run {first}" in out
    assert f"run {first} is of category 'H1', not 'H4': these samples are stored once, as run" \
        f" {first}" in " ".join(err.split())  # fmt: skip
    code, out, _ = load(path, line.name, "H4", "--json")
    [run] = json.loads(out)["runs"]
    assert run["status"] == "duplicate" and run["category"] == "H4"
    assert run["warnings"][0].startswith(f"run {first} is of category 'H1', not 'H4'")


def test_the_http_upload_warns_too(client: TestClient, line: Grid, tmp_path: Path) -> None:
    def new_run(category: str) -> int:
        r = client.post(f"/terrains/{line.name}/runs", json={"category": category,
                                                             "config": "east"})  # fmt: skip
        assert r.status_code == 201, r.text
        return int(r.json()["run_id"])

    body = trace(tmp_path, "up.csv", 600.0, 900.0, y=4.0).read_bytes()
    rid = new_run("H2")
    r = client.post(f"/runs/{rid}/observations", content=body,
                    headers={"Content-Type": "text/csv"})  # fmt: skip
    assert r.status_code == 201, r.text
    [warning] = r.json()["warnings"]
    assert warning.startswith("the first sample is 600.0 units (600 m) from the start g0_0")
    other = new_run("H3")
    r = client.post(f"/runs/{other}/observations", content=body,
                    headers={"Content-Type": "text/csv"})  # fmt: skip
    assert r.status_code == 409
    assert r.json()["error"]["message"] == (
        f"run {rid} stores these observations already; run {rid} is of category 'H2', not"
        f" 'H3': these samples are stored once, as run {rid}"
    )
