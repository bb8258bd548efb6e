"""Reading a run's observations back: GET /runs/{id}/observations and `iia export`, CSV and
NDJSON, exact values in time order, and the round trip through the loaders."""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Iterator
from pathlib import Path

import psycopg
import pytest
from fastapi.testclient import TestClient
from typer.testing import CliRunner

from loaders.observation_files import Job, load_jobs, terrain
from loaders.observations import RunMeta
from service.app import create_app
from service.cli.main import app as cli
from service.export import BATCH
from service.settings import Settings
from tests.conftest import DISSERTATION
from tests.test_metric_table import new_terrain

SAMPLE = DISSERTATION / "sample_trace.csv"
METRICS = ("n_observations", "path_length", "cd", "ccd", "mcdd", "nrd_r", "hrl", "fcd")
STORED = """SELECT t_ms, ST_X(geom), ST_Y(geom), ST_Z(geom), vx, vy, vz, yaw
FROM iia.observation WHERE run_id = %s ORDER BY seq"""


@pytest.fixture
def client(settings: Settings) -> Iterator[TestClient]:
    with TestClient(create_app(settings)) as c:
        yield c


def load(conn: psycopg.Connection, name: str, path: Path) -> tuple[str, int]:
    result = load_jobs(conn, terrain(conn, name), [Job(path, RunMeta("H1"))])
    run = result.runs[0]
    assert run.run_id is not None, result.as_dict()
    return run.status, run.run_id


def metrics(conn: psycopg.Connection, run_id: int) -> dict[str, float]:
    cur = conn.execute("SELECT * FROM iia_api.run_metrics WHERE run_id = %s", (run_id,))
    names = [d.name for d in cur.description or []]
    row = cur.fetchone()
    assert row is not None
    return {k: v for k, v in zip(names, row, strict=True) if k in METRICS}


def parsed_csv(text: str) -> list[tuple[float | None, ...]]:
    rows = list(csv.reader(io.StringIO(text)))
    assert rows[0] == ["timestamp_ms", "x", "y", "z", "vx", "vy", "vz", "yaw"]
    return [tuple(float(v) if v else None for v in r) for r in rows[1:]]


def test_csv_is_the_stored_samples_and_loads_as_the_same_run(
    client: TestClient, conn: psycopg.Connection, tmp_path: Path
) -> None:
    name = new_terrain(conn)
    _, rid = load(conn, name, SAMPLE)
    res = client.get(f"/runs/{rid}/observations")
    assert res.status_code == 200, res.text
    assert res.headers["content-type"].startswith("text/csv")
    assert res.headers["x-observations"] == "8"
    stored = conn.execute(STORED, (rid,)).fetchall()
    assert parsed_csv(res.text) == [tuple(r) for r in stored]
    # the sample's first line, as in the file (no vz, no yaw)
    first = next(csv.DictReader(SAMPLE.open()))
    assert parsed_csv(res.text)[0][:6] == tuple(float(first[k]) for k in
                                                ("timestamp_ms", "x", "y", "z", "vx", "vy"))  # fmt: skip
    exported = tmp_path / "export.csv"
    exported.write_text(res.text)
    # the same values: the same content hash, so the same terrain finds the run stored
    assert load(conn, name, exported) == ("duplicate", rid)
    status, other = load(conn, new_terrain(conn), exported)
    assert status == "loaded" and other != rid
    assert metrics(conn, other) == metrics(conn, rid)


def test_ndjson_round_trips_through_the_upload(
    client: TestClient, conn: psycopg.Connection
) -> None:
    _, rid = load(conn, new_terrain(conn), SAMPLE)
    res = client.get(f"/runs/{rid}/observations", params={"format": "ndjson"})
    assert res.status_code == 200 and res.headers["content-type"] == "application/x-ndjson"
    objs = [json.loads(line) for line in res.text.splitlines()]
    assert len(objs) == 8 and set(objs[0]) == {"timestamp_ms", "x", "y", "z", "vx", "vy",
                                                "vz", "yaw"}  # fmt: skip
    assert objs[0]["vz"] is None and isinstance(objs[0]["timestamp_ms"], int)
    other = new_terrain(conn)
    new = client.post(f"/terrains/{other}/runs", json={"category": "H1"}).json()["run_id"]
    up = client.post(
        f"/runs/{new}/observations",
        content=res.content,
        headers={"Content-Type": "application/x-ndjson"},
    )
    assert up.status_code == 201, up.text
    # the log's run got numpy's metrics at load (loaders/observation_metrics.py), the upload
    # the SQL's: equal to rounding (the order of a float sum)
    assert metrics(conn, new) == pytest.approx(metrics(conn, rid), rel=1e-12)


def test_a_long_run_comes_out_whole_and_in_order(
    client: TestClient, conn: psycopg.Connection, tmp_path: Path
) -> None:
    """More samples than one cursor batch: every one, once, in time order, exact."""
    n = 2 * BATCH + 123
    path = tmp_path / "long.csv"
    with path.open("w") as f:
        f.write("timestamp_ms,x,y,z,vx,vy,vz,yaw\n")
        f.writelines(
            f"{250 * i},{i * 0.1},{(i % 7) / 3},{-i / 9},{440.0},{0.5 - i % 2},{i % 3},{i * 7}\n"
            for i in range(n)
        )
    _, rid = load(conn, new_terrain(conn), path)
    got = parsed_csv(client.get(f"/runs/{rid}/observations").text)
    assert len(got) == n
    assert got == [tuple(float(v) for v in line.split(",")) for line in
                   path.read_text().splitlines()[1:]]  # fmt: skip


def test_cli_export_writes_what_the_api_serves(
    client: TestClient, conn: psycopg.Connection, tmp_path: Path
) -> None:
    _, rid = load(conn, new_terrain(conn), SAMPLE)
    out = tmp_path / "cli.ndjson"
    res = CliRunner().invoke(cli, ["export", "--run", str(rid), "--format", "ndjson",
                                   "--out", str(out)])  # fmt: skip
    assert res.exit_code == 0, res.output
    api = client.get(f"/runs/{rid}/observations", params={"format": "ndjson"}).text
    assert out.read_text() == api
    res = CliRunner().invoke(cli, ["export", "--run", str(rid)])
    assert res.exit_code == 0 and res.stdout == client.get(f"/runs/{rid}/observations").text


def test_unknown_run_and_bad_format(client: TestClient) -> None:
    res = client.get("/runs/999999999/observations")
    assert res.status_code == 404
    assert res.json()["error"]["message"] == "no run with id 999999999"
    bad = client.get("/runs/1/observations", params={"format": "xml"})
    assert bad.status_code == 422
    res = CliRunner().invoke(cli, ["export", "--run", "999999999"])
    assert res.exit_code != 0 and "no run with id 999999999" in res.output


def test_cli_export_of_a_run_without_observations_says_how_to_get_some(
    conn: psycopg.Connection, tmp_path: Path
) -> None:
    """Nothing written (not even the header), exit 1, and the command that gives it samples."""
    tid = terrain(conn, new_terrain(conn)).id
    planned, human = (conn.execute(
        "INSERT INTO iia.run (terrain_id, category, source) VALUES (%s, %s, %s) RETURNING id",
        (tid, category, source)).fetchone()[0] for category, source in  # type: ignore[index]
        (("BOT", "astar"), ("H1", "human")))  # fmt: skip
    conn.commit()
    out = tmp_path / "never.csv"
    res = CliRunner().invoke(cli, ["export", "--run", str(planned), "--out", str(out)])
    assert res.exit_code == 1 and res.stdout == "" and not out.exists()
    assert f"run {planned} has no observations: it is a planned route that was never followed;" \
        f" `iia follow --run {planned}`" in " ".join(res.stderr.split())  # fmt: skip
    res = CliRunner().invoke(cli, ["export", "--run", str(human)])
    assert res.exit_code == 1 and res.stdout == ""
    assert "`iia load observations`" in res.stderr
