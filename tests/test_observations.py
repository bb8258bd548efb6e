"""Loading observation logs: CSV, NDJSON, GPX; idempotence; bad input rejects only its run."""

from __future__ import annotations

import csv
import json
import math
import uuid
from pathlib import Path

import psycopg
import pytest
from typer.testing import CliRunner

from loaders.observation_files import Job, load_jobs, terrain
from loaders.observations import LoadResult, RunMeta
from service.cli.main import app as cli
from service.metric_catalogue import STATISTICS
from tests.conftest import DATA, DISSERTATION
from tests.support.terrains import insert_terrain

SAMPLE = DISSERTATION / "sample_trace.csv"
HEADER = "timestamp_ms,x,y,z,vx,vy\n"


def make_terrain(db: psycopg.Connection, srid: int = 0) -> str:
    _, name = insert_terrain(db, prefix="obs", srid=srid, unit_m=1.0 if srid else 0.01905)
    db.commit()
    return name


def load(db: psycopg.Connection, name: str, *paths: Path, category: str = "H1") -> LoadResult:
    t = terrain(db, name)
    return load_jobs(db, t, [Job(p, RunMeta(category)) for p in paths])


def count_obs(db: psycopg.Connection, name: str) -> int:
    row = db.execute(
        "SELECT count(*) FROM iia.observation o JOIN iia.run r ON r.id = o.run_id"
        " JOIN iia.terrain t ON t.id = r.terrain_id WHERE t.name = %s",
        (name,),
    ).fetchone()
    assert row is not None
    return int(row[0])


def test_sample_trace_steps_and_headings(db: psycopg.Connection) -> None:
    name = make_terrain(db)
    result = load(db, name, SAMPLE)
    assert result.count("loaded") == 1 and result.observations == 8
    rid = result.runs[0].run_id
    rows = list(csv.DictReader(SAMPLE.open()))
    steps = db.execute(
        "SELECT t_ms, x, y, z, step_length, heading_rad FROM iia_api.observation_step"
        " WHERE run_id = %s ORDER BY seq",
        (rid,),
    ).fetchall()
    assert [s[0] for s in steps] == [int(r["timestamp_ms"]) for r in rows]
    for prev, cur, s in zip(rows, rows[1:], steps[1:], strict=False):
        d = math.dist([float(prev[k]) for k in "xyz"], [float(cur[k]) for k in "xyz"])
        assert s[4] == pytest.approx(d, rel=1e-12)
    for r, s in zip(rows, steps, strict=True):
        assert s[5] == pytest.approx(math.atan2(float(r["vy"]), float(r["vx"])), rel=1e-12)
    # second step: 96.54 right, 65.27 down, 2.16 up
    assert steps[1][4] == pytest.approx(math.sqrt(96.54**2 + 65.27**2 + 2.16**2))


def test_observation_step_of_one_run_reads_one_run(db: psycopg.Connection) -> None:
    """A run_id condition on the view reaches the observation scan (the function is inlined
    and run_id is the windows' partition key): the rows are those of that run's own window,
    and the plan reads the primary key instead of computing every run and filtering."""
    name = make_terrain(db)
    rid = load(db, name, SAMPLE).runs[0].run_id
    other = load(db, make_terrain(db), SAMPLE).runs[0].run_id  # the same samples, a new run
    cols = "SELECT seq, is_first, is_last, kept, moving, step_length, moving_dt_ms, heading_rad"
    view = cols + " FROM iia_api.observation_step WHERE run_id = %s ORDER BY seq"
    func = cols + " FROM iia_api.trace_steps(ARRAY[%s]::bigint[]) ORDER BY seq"
    for run in (rid, other):
        got = db.execute(view, (run,)).fetchall()
        assert got == db.execute(func, (run,)).fetchall()
        assert got[0][1] and got[-1][2] and not any(r[1] for r in got[1:])
    plan = "\n".join(r[0] for r in db.execute("EXPLAIN " + view, (rid,)).fetchall())
    assert "Function Scan" not in plan and "Index Cond: (run_id = " in plan, plan


def test_loading_twice_stores_once(db: psycopg.Connection) -> None:
    name = make_terrain(db)
    first = load(db, name, SAMPLE)
    again = load(db, name, SAMPLE)
    assert again.count("duplicate") == 1 and again.count("loaded") == 0
    assert again.runs[0].run_id == first.runs[0].run_id
    assert count_obs(db, name) == 8


def test_multi_run_file_bad_run_rejected_others_load(
    db: psycopg.Connection, tmp_path: Path
) -> None:
    name = make_terrain(db)
    lines = ["run,category,subject,timestamp_ms,x,y,z,vx,vy,vz,yaw"]
    for k, run in enumerate(["a", "b", "c"]):
        for i in range(5):
            t = 1000 - i * 250 if run == "b" and i == 3 else i * 250  # b goes backwards
            lines.append(f"{run},H{k + 1},s{k},{t},{i * 10 + k},0,0,40,0,0,0")
    f = tmp_path / "multi.csv"
    f.write_text("\n".join(lines) + "\n")
    result = load(db, name, f)
    assert [r.status for r in result.runs] == ["loaded", "rejected", "loaded"]
    err = result.runs[1].error or ""
    assert f"{f}:10" in err and "timestamp_ms" in err and "backwards" in err
    assert count_obs(db, name) == 10
    cats = db.execute(
        "SELECT ext_key, category, subject FROM iia.run r JOIN iia.terrain t"
        " ON t.id = r.terrain_id WHERE t.name = %s ORDER BY ext_key",
        (name,),
    ).fetchall()
    assert cats == [("a", "H1", "s0"), ("c", "H3", "s2")]


def test_runs_committed_in_batches_stay_atomic(db: psycopg.Connection, tmp_path: Path) -> None:
    """Across batch boundaries: a bad run stores nothing, a repeat of a run loaded earlier in
    the same batch is a duplicate of it, and every loaded run has its stored metrics."""
    from loaders import observation_batches as observations

    name = make_terrain(db)
    n_runs = observations.BATCH_RUNS * 2 + 5
    lines = ["run,timestamp_ms,x,y,z,vx,vy"]
    for k in range(n_runs):
        src = 3 if k == 4 else k  # run 4 repeats run 3's samples
        for i in range(6):
            t = 0 if k == 40 and i == 5 else i * 250  # run 40 goes back in time on its last row
            lines.append(f"r{k},{t},{i * (src + 1)},{i % 2},0,{4 * (src + 1)},0")
    f = tmp_path / "many.csv"
    f.write_text("\n".join(lines) + "\n")
    result = load(db, name, f)
    status = [r.status for r in result.runs]
    assert status.count("loaded") == n_runs - 2
    assert status[4] == "duplicate" and result.runs[4].run_id == result.runs[3].run_id
    assert status[40] == "rejected" and f"{f}:{2 + 40 * 6 + 5}:" in (result.runs[40].error or "")
    assert count_obs(db, name) == (n_runs - 2) * 6
    stored = db.execute(
        "SELECT r.ext_key, m.n_observations, m.path_length FROM iia.run r"
        " JOIN iia.terrain t ON t.id = r.terrain_id JOIN iia_api.run_metrics m ON m.run_id = r.id"
        " WHERE t.name = %s",
        (name,),
    ).fetchall()
    assert len(stored) == n_runs - 2 and {n for _, n, _ in stored} == {6}
    k = 7  # steps of (k + 1, ±1, 0)
    assert dict((e, p) for e, _, p in stored)[f"r{k}"] == pytest.approx(5 * math.hypot(k + 1, 1))


def test_overlong_run_metadata_rejects_its_run_with_the_field(
    db: psycopg.Connection, tmp_path: Path
) -> None:
    name = make_terrain(db)
    lines = ["run,category,timestamp_ms,x,y,z,vx,vy"]
    for k, (run, cat) in enumerate((("a", "H1"), ("b", "H" * 51), ("c", "H2"))):
        lines += [f"{run},{cat},{i * 250},{i + k},0,0,4,0" for i in range(4)]
    f = tmp_path / "meta.csv"
    f.write_text("\n".join(lines) + "\n")
    result = load(db, name, f)
    assert [r.status for r in result.runs] == ["loaded", "rejected", "loaded"]
    err = result.runs[1].error or ""
    assert f"{f}:6" in err and "category" in err and "longer than 50" in err


def test_a_batch_the_server_refuses_is_redone_run_by_run(tmp_path: Path) -> None:
    """The combined write of a batch fails (here: a trigger refuses one run); each run is then
    written in its own savepoint, so only that run is rejected and the others load."""
    from tests.support.database import fresh_database

    with fresh_database("iia_batch") as url, psycopg.connect(url) as conn:
        conn.execute(
            "CREATE FUNCTION refuse_r2() RETURNS trigger LANGUAGE plpgsql AS $$ BEGIN"
            " IF NEW.ext_key = 'r2' THEN RAISE EXCEPTION 'refused'; END IF; RETURN NEW; END $$"
        )
        conn.execute(
            "CREATE TRIGGER refuse BEFORE INSERT ON iia.run FOR EACH ROW EXECUTE FUNCTION refuse_r2()"
        )
        conn.commit()
        name = make_terrain(conn)
        lines = ["run,timestamp_ms,x,y,z,vx,vy"]
        for k in range(5):
            lines += [f"r{k},{i * 250},{i * (k + 1)},0,0,{4 * (k + 1)},0" for i in range(4)]
        f = tmp_path / "refused.csv"
        f.write_text("\n".join(lines) + "\n")
        result = load(conn, name, f)
        assert [r.status for r in result.runs] == ["loaded"] * 2 + ["rejected"] + ["loaded"] * 2
        assert "refused the run" in (result.runs[2].error or "")
        assert count_obs(conn, name) == 16
        assert conn.execute("SELECT count(*) FROM iia_api.run_metrics").fetchone() == (4,)


def test_a_big_log_loaded_by_two_processes_gives_the_serial_outcomes(
    db: psycopg.Connection, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Process k loads the runs at positions k mod 2; merged, the outcomes are the serial
    load's: a bad run, a key that comes back, a repeated run (wherever it lands)."""
    import loaders.observation_parallel as par

    lines = ["run,timestamp_ms,x,y,z,vx,vy"]
    keys = [f"r{k}" for k in range(9)] + ["r3"]  # r3 comes back at the end
    for k, key in enumerate(keys):
        src = 2 if k == 6 else k  # run 6 repeats run 2's samples
        for i in range(5):
            t = 0 if k == 4 and i == 3 else i * 250  # run 4 goes back in time
            lines.append(f"{key},{t},{i * (src + 1)},{i % 3},0,{4 * (src + 1)},1")
    f = tmp_path / "shared.csv"
    f.write_text("\n".join(lines) + "\n")
    serial = load(db, make_terrain(db), f)
    monkeypatch.setattr(par, "PARALLEL_BYTES", 0)
    name = make_terrain(db)
    shared = load_jobs(db, terrain(db, name), [Job(f, RunMeta("H1"))], workers=2)

    def view(r: LoadResult) -> list[tuple[object, ...]]:
        return [(o.key, o.first_line, o.observations if o.status == "loaded" else 0, o.error)
                for o in r.runs]  # fmt: skip

    assert view(shared) == view(serial)
    assert [o.status for o in serial.runs].count("rejected") == 2
    pair = {o.status for o in shared.runs if o.key in ("r2", "r6")}
    assert pair == {"loaded", "duplicate"}
    assert count_obs(db, name) == count_obs(db, serial_name(db, serial)) == 7 * 5
    stored = db.execute(
        "SELECT count(*) FROM iia_api.run_metrics m JOIN iia.terrain t ON t.id = m.terrain_id"
        " WHERE t.name = %s",
        (name,),
    ).fetchone()
    assert stored == (7,)


@pytest.mark.parametrize("workers", [2, 3])
def test_a_key_that_comes_back_to_the_same_process_stays_its_own_run(
    db: psycopg.Connection, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, workers: int
) -> None:
    """Run d's two groups land on one process (positions 0 and `workers`): the second is
    rejected on its own, as in a serial load, and the first still loads (before the fix the
    process saw d's rows back to back and rejected both as one run)."""
    import loaders.observation_parallel as par

    groups = ["d", "c", "e"][:workers] + ["d"]
    lines = ["run,timestamp_ms,x,y,z,vx,vy"]
    for g, key in enumerate(groups):
        lines += [f"{key},{i * 250},{i * (g + 1)},{i % 3},0,{4 * (g + 1)},1" for i in range(3)]
    f = tmp_path / "back.csv"
    f.write_text("\n".join(lines) + "\n")
    serial = load(db, make_terrain(db), f)
    monkeypatch.setattr(par, "PARALLEL_BYTES", 0)
    shared = load_jobs(db, terrain(db, make_terrain(db)), [Job(f, RunMeta("H1"))], workers=workers)

    def view(r: LoadResult) -> list[tuple[object, ...]]:
        return [(o.key, o.first_line, o.status, o.observations, o.error) for o in r.runs]

    assert view(shared) == view(serial)
    back = 2 + 3 * workers  # the line where d comes back
    assert [(o.key, o.status, o.first_line) for o in serial.runs] == [
        *((k, "loaded", 2 + 3 * g) for g, k in enumerate(groups[:-1])),
        ("d", "rejected", back),
    ]
    assert f":{back}: field 'run': the rows of run 'd' are not contiguous" in (
        serial.runs[-1].error or ""
    )


def test_a_bad_header_with_two_processes_is_the_serial_error(
    db: psycopg.Connection, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import loaders.observation_parallel as par

    f = tmp_path / "nohead.csv"
    f.write_text("run,timestamp_ms,x,y\nr1,0,1,2\n")
    serial = load(db, make_terrain(db), f)
    monkeypatch.setattr(par, "PARALLEL_BYTES", 0)
    shared = load_jobs(db, terrain(db, make_terrain(db)), [Job(f, RunMeta("H1"))], workers=2)
    assert [(o.status, o.error) for o in shared.runs] == [(o.status, o.error) for o in serial.runs]
    assert "missing column(s) z, vx, vy" in (shared.runs[0].error or "")


def serial_name(db: psycopg.Connection, result: LoadResult) -> str:
    rid = next(o.run_id for o in result.runs if o.status == "loaded")
    row = db.execute(
        "SELECT t.name FROM iia.terrain t JOIN iia.run r ON r.terrain_id = t.id WHERE r.id = %s",
        (rid,),
    ).fetchone()
    assert row is not None
    return str(row[0])


def _bad(tmp_path: Path, body: str) -> Path:
    f = tmp_path / f"bad-{uuid.uuid4().hex[:6]}.csv"
    f.write_text(body)
    return f


@pytest.mark.parametrize("case", ["missing", "nonnumeric", "nan", "backwards", "duplicate"])
def test_bad_input_is_rejected_with_line_and_field(
    db: psycopg.Connection, tmp_path: Path, case: str
) -> None:
    name = make_terrain(db)
    rows = [f"{i * 250},{i},0,0,4,0" for i in range(1500)]
    want: tuple[str, ...]
    if case == "missing":
        f, want = _bad(tmp_path, "timestamp_ms,x,y,vx,vy\n0,1,2,3,4\n"), (":1:", "missing", "z")
    elif case == "nonnumeric":
        rows[1232] = "308000,abc,0,0,4,0"  # file line 1,234
        f, want = _bad(tmp_path, HEADER + "\n".join(rows)), (":1234:", "'x'", "not a number")
    elif case == "nan":
        rows[9] = "2250,1,NaN,0,4,0"
        f, want = _bad(tmp_path, HEADER + "\n".join(rows)), (":11:", "'y'", "finite")
    elif case == "backwards":
        rows[20] = "100,20,0,0,4,0"
        f, want = _bad(tmp_path, HEADER + "\n".join(rows)), (":22:", "timestamp_ms", "backwards")
    else:
        rows[20] = "4750,20,0,0,4,0"
        f, want = _bad(tmp_path, HEADER + "\n".join(rows)), (":22:", "duplicate time stamp")
    result = load(db, name, f)
    assert result.count("rejected") == 1 and result.count("loaded") == 0
    for w in want:
        assert w in (result.runs[0].error or "")
    assert count_obs(db, name) == 0
    assert db.execute(
        "SELECT count(*) FROM iia.run r JOIN iia.terrain t ON t.id = r.terrain_id"
        " WHERE t.name = %s",
        (name,),
    ).fetchone() == (0,)


@pytest.mark.parametrize(("n", "at", "column"), [(1500, 700, 1), (25_000, 22_000, 4)])
def test_a_value_nearer_0_than_the_metrics_bear_rejects_its_run(
    db: psycopg.Connection, tmp_path: Path, n: int, at: int, column: int
) -> None:
    """1e-200 squared underflows, which PostgreSQL refuses: a short run (metrics in memory)
    and a long one (streamed in chunks, metrics by SQL) are both rejected at the value's line
    (the long one's in its second chunk), and nothing is stored; 0 and 1e-90 load."""
    name = make_terrain(db)
    rows = [[str(i * 250), str(i), "0", "0", "4", "0"] for i in range(n)]
    rows[at][column] = "1e-200"
    rows[1][column] = "1e-90"
    f = _bad(tmp_path, HEADER + "\n".join(",".join(r) for r in rows))
    result = load(db, name, f)
    assert result.count("rejected") == 1 and result.count("loaded") == 0
    error = result.runs[0].error or ""
    field = ("timestamp_ms", "x", "y", "z", "vx", "vy")[column]
    assert f":{at + 2}:" in error and repr(field) in error and "1e-200" in error, error
    assert count_obs(db, name) == 0
    rows[at][column] = "0"
    f = _bad(tmp_path, HEADER + "\n".join(",".join(r) for r in rows))
    assert load(db, name, f).count("loaded") == 1 and count_obs(db, name) == n


def test_ndjson_loads_like_csv(db: psycopg.Connection, tmp_path: Path) -> None:
    name = make_terrain(db)
    f = tmp_path / "trace.ndjson"
    with f.open("w") as out:
        for r in csv.DictReader(SAMPLE.open()):
            out.write(
                json.dumps({k: float(v) if k != "timestamp_ms" else int(v) for k, v in r.items()})
                + "\n"
            )
    assert load(db, name, f).observations == 8
    assert load(db, name, SAMPLE).count("duplicate") == 1  # same normalized content


def test_gpx_walk_length_matches_geodesic(db: psycopg.Connection) -> None:
    from xml.etree.ElementTree import parse

    from pyproj import Geod

    name = make_terrain(db, srid=25832)
    gpx = DATA / "gpx" / "hamburg-walk.gpx"
    result = load(db, name, gpx)
    assert result.count("loaded") == 1 and result.observations == 427
    ns = {"g": "http://www.topografix.com/GPX/1/1"}
    pts = [
        (float(p.get("lon", 0)), float(p.get("lat", 0)))
        for p in parse(gpx).getroot().iterfind(".//g:trkpt", ns)
    ]
    geodesic = Geod(ellps="WGS84").line_length([p[0] for p in pts], [p[1] for p in pts])
    row = db.execute(
        "SELECT sum(sqrt((x - px) ^ 2 + (y - py) ^ 2)) FROM ("
        " SELECT x, y, lag(x) OVER w px, lag(y) OVER w py FROM iia_api.observation_step"
        " WHERE run_id = %s WINDOW w AS (ORDER BY seq)) s",
        (result.runs[0].run_id,),
    ).fetchone()
    assert row is not None
    assert row[0] == pytest.approx(geodesic, rel=0.01)


def test_gpx_needs_a_crs_and_refuses_entities(db: psycopg.Connection, tmp_path: Path) -> None:
    planar = make_terrain(db)
    result = load(db, planar, DATA / "gpx" / "hamburg-walk.gpx")
    assert "srid 0" in (result.runs[0].error or "")
    evil = tmp_path / "evil.gpx"
    evil.write_text(
        '<?xml version="1.0"?><!DOCTYPE gpx [<!ENTITY a "aaaa">]>'
        '<gpx><trk><trkseg><trkpt lat="1" lon="1"><time>&a;</time></trkpt>'
        "</trkseg></trk></gpx>"
    )
    result = load(db, make_terrain(db, srid=25832), evil)
    assert result.count("rejected") == 1 and "refused" in (result.runs[0].error or "")


def test_cli_load_and_metrics(db: psycopg.Connection, tmp_path: Path) -> None:
    name = make_terrain(db)
    runner = CliRunner()
    res = runner.invoke(
        cli, ["load", "observations", "--terrain", name, "--category", "H2", "--json", str(SAMPLE)]
    )
    assert res.exit_code == 0, res.output
    rid = json.loads(res.stdout)["runs"][0]["run_id"]
    again = runner.invoke(
        cli, ["load", "observations", "--terrain", name, "--category", "H2", str(SAMPLE)]
    )
    assert again.exit_code == 0 and "already stored" in again.stdout
    res = runner.invoke(cli, ["metrics", "--run", str(rid), "--json"])
    m = json.loads(res.stdout)
    for key in STATISTICS:
        assert key in m
    assert m["n_observations"] == 8
    res = runner.invoke(cli, ["metrics", "--terrain", name, "--csv"])
    rows = list(csv.DictReader(res.stdout.splitlines()))
    assert len(rows) == 1 and int(rows[0]["run_id"]) == rid
    bad = runner.invoke(
        cli,
        ["load", "observations", "--terrain", "no-such-terrain", "--category", "H1", str(SAMPLE)],
    )
    assert bad.exit_code == 2 and "no terrain named 'no-such-terrain'" in bad.output
    manifest = tmp_path / "manifest.csv"
    manifest.write_text(f"file,category,subject,config,run\n{SAMPLE},H4,p7,,r1\n")
    res = runner.invoke(
        cli,
        [
            "load",
            "observations",
            "--terrain",
            make_terrain(db),
            "--manifest",
            str(manifest),
            "--json",
        ],
    )
    assert json.loads(res.stdout)["loaded"] == 1
