"""Hostile files of the adversarial test (issue 19, D7-D15): each load is an error naming the
file and the line or record, or stores exactly what it says; each test failed before its
fix. D12 (an interrupted load reports what was committed) is in test_hardening_interrupt.py."""

from __future__ import annotations

import json
import tracemalloc
import uuid
from pathlib import Path

import psycopg
import pytest
from fastapi.testclient import TestClient

from loaders.configs import load_configs
from loaders.gpx import gpx_rows
from loaders.jsonstream import stream_object
from loaders.navgraph import load_navgraph
from loaders.observation_files import Job, load_jobs
from loaders.observations import RunMeta
from service.app import create_app
from service.errors import LoadError
from service.settings import Settings
from service.terrains import Terrain
from tests.support.hardening import deep
from tests.test_fuzz_loaders import NAVGRAPH, OBS_CSV, counts, obs_terrain

__all__ = ["obs_terrain"]  # the fixture

NAV = json.loads(NAVGRAPH)


def _refused(conn: psycopg.Connection, path: Path, fmt: str, match: str) -> LoadError:
    """Load `path`; it must fail with a LoadError naming the file and matching, storing nothing."""
    before = counts(conn)
    conn.commit()
    with pytest.raises(LoadError, match=match) as info:
        load_navgraph(conn, f"hl-{uuid.uuid4().hex[:8]}", path, fmt=fmt)
    conn.rollback()
    assert path.name in info.value.file, info.value.message
    assert counts(conn) == before
    return info.value


def _log(conn: psycopg.Connection, t: Terrain, path: Path) -> list[dict[str, object]]:
    result = load_jobs(conn, t, [Job(path, RunMeta("H1"))])
    return [r.as_dict() for r in result.runs]


# --- D7: an unknown SRID ---------------------------------------------------------------------


def test_an_unknown_srid_is_refused_at_load(conn: psycopg.Connection, tmp_path: Path) -> None:
    path = tmp_path / "srid.json"
    path.write_text(json.dumps({**NAV, "terrain": {"srid": 999999, "unit_m": 1}}))
    err = _refused(conn, path, "json", "srid 999999 is not a coordinate reference system")
    assert err.field == "srid" and err.record == "terrain"


def test_a_terrain_with_an_unknown_srid_still_serves_its_runs(database_url: str) -> None:
    from tests.support.fuzz import seed_database

    seed_database(database_url, "hl-bad-srid")
    with psycopg.connect(database_url) as conn:
        conn.execute("UPDATE iia.terrain SET srid = 999999 WHERE name = 'hl-bad-srid'")
    with TestClient(create_app(Settings(database_url=database_url))) as client:  # type: ignore[arg-type]
        resp = client.post("/terrains/hl-bad-srid/routes", json={"config": "c1", "seed": 4})
        assert resp.status_code == 201, resp.text
        assert resp.json()["path_wgs84"] is None
        assert client.get(f"/runs/{resp.json()['run_id']}").status_code == 200


# --- D8: a line "\." in a navgraph CSV ---------------------------------------------------------


def test_an_end_of_data_line_in_a_csv_is_no_silent_truncation(
    conn: psycopg.Connection, tmp_path: Path
) -> None:
    d = tmp_path / "g"
    d.mkdir()
    rows = [f"p{i},{10 * i},5,0" for i in range(21)]
    (d / "navpoints.csv").write_text("id,x,y,z\n" + "\n".join(rows[:9] + ["\\."] + rows[9:]) + "\n")
    (d / "reachspecs.csv").write_text("from,to\n" + "".join(f"p{i},p{i + 1}\n" for i in range(20)))
    err = _refused(conn, d, "csv", r"navpoints\.csv:11")
    assert "missing data" in err.reason
    # quoted, it is an id like any other
    (d / "navpoints.csv").write_text("id,x,y,z\n" + "\n".join(rows) + '\n"\\.",500,5,0\n')
    report = load_navgraph(conn, f"hl-{uuid.uuid4().hex[:8]}", d, fmt="csv")
    assert report.counts["navpoints"] == 22


# --- D9: a time stamp beyond a bigint's range rejects its run, not the batch ----------------


def _nine_runs(bad: str) -> bytes:
    lines = ["run,timestamp_ms,x,y,z,vx,vy"]
    for r in range(9):
        lines += [f"r{r},{i * 250 if (r, i) != (4, 3) else bad},{i + r},0,0,4,0" for i in range(8)]
    return ("\n".join(lines) + "\n").encode()


@pytest.mark.parametrize("bad", ["9000000000000000000", "-9000000000000000000",
                                 "123456789012345678901234"])  # fmt: skip
def test_a_huge_time_stamp_rejects_only_its_run(
    conn: psycopg.Connection, obs_terrain: Terrain, tmp_path: Path, bad: str
) -> None:
    path = tmp_path / "nine.csv"
    path.write_bytes(_nine_runs(bad))
    runs = _log(conn, obs_terrain, path)
    assert [r["status"] for r in runs].count("loaded") == 8, runs
    [rejected] = [r for r in runs if r["status"] == "rejected"]
    assert "nine.csv:37" in str(rejected["error"]) and "timestamp_ms" in str(rejected["error"])
    again = _log(conn, obs_terrain, path)
    assert [r["status"] for r in again].count("duplicate") == 8


def test_a_batch_that_fails_at_commit_is_redone_run_by_run(
    conn: psycopg.Connection, obs_terrain: Terrain, tmp_path: Path
) -> None:
    poison = f"poison-{uuid.uuid4().hex[:6]}"
    conn.execute(f"""
        CREATE FUNCTION iia.hl_poison() RETURNS trigger LANGUAGE plpgsql AS $$
        BEGIN IF NEW.subject = '{poison}' THEN RAISE EXCEPTION 'poisoned run'; END IF;
        RETURN NULL; END $$;
        CREATE CONSTRAINT TRIGGER hl_poison AFTER INSERT ON iia.run
        DEFERRABLE INITIALLY DEFERRED FOR EACH ROW EXECUTE FUNCTION iia.hl_poison();
    """)
    conn.commit()
    try:
        lines = ["run,subject,timestamp_ms,x,y,z,vx,vy"]
        for r in range(9):
            subject = poison if r == 4 else "ok"
            lines += [f"r{r},{subject},{i * 250},{i + r},0,0,4,0" for i in range(8)]
        path = tmp_path / "poison.csv"
        path.write_text("\n".join(lines) + "\n")
        runs = _log(conn, obs_terrain, path)
        assert [r["status"] for r in runs].count("loaded") == 8, runs
        [rejected] = [r for r in runs if r["status"] == "rejected"]
        assert rejected["key"] == "r4" and "poison.csv:34" in str(rejected["error"])
        assert "refused the run" in str(rejected["error"]) and "poisoned" in str(rejected["error"])
        stored = conn.execute("SELECT count(*) FROM iia.run WHERE terrain_id = %s",
                              (obs_terrain.id,)).fetchone()  # fmt: skip
        assert stored == (8,)
    finally:
        conn.rollback()
        conn.execute("DROP TRIGGER hl_poison ON iia.run; DROP FUNCTION iia.hl_poison()")
        conn.commit()


# --- D10, D11: hostile JSON, NUL characters: errors with the file and the place ---------------


def _navgraph(tmp_path: Path, text: str) -> Path:
    path = tmp_path / f"{uuid.uuid4().hex[:6]}.json"
    path.write_text(text)
    return path


@pytest.mark.parametrize(
    ("change", "match"),
    [
        (lambda t: t.replace('"x": 10.0', '"x": 1' + "0" * 400, 1), r":\d+ \(navpoints\[1\]\).*"),
        (lambda t: t.replace('"x": 10.0', '"x": 1' + "0" * 5000, 1), r"longer than 100"),
        (lambda t: t.replace('"z": 0', '"z": ' + deep(400), 1), r"nested deeper"),
        (lambda t: t.replace('"p2"', '"\\ud800"', 1), r"navpoints\[2\]\).*lone surrogate"),
        (lambda t: t.replace('"p2"', '"p\\u00002"', 1), r"navpoints\[2\].*field 'id'.*NUL"),
        (lambda t: t.replace('"id": "p3"', '"id": "p3", "kind": "a\\u0000"', 1), r"'kind'.*NUL"),
        (lambda t: t.replace('"x": 10.0', '"x": 1e999', 1), r"beyond the range of a double"),
    ],
)
def test_hostile_navgraph_json(
    conn: psycopg.Connection, tmp_path: Path, change: object, match: str
) -> None:
    text = change(NAVGRAPH.decode())  # type: ignore[operator]
    _refused(conn, _navgraph(tmp_path, text), "json", match)


def _overpass(elements: list[object]) -> str:
    nodes = [{"type": "node", "id": i, "lat": 53.55 + i * 1e-4, "lon": 9.93} for i in range(1, 5)]
    way = {"type": "way", "id": 9, "nodes": [1, 2, 3, 4], "tags": {"highway": "footway"}}
    return json.dumps({"elements": [*nodes, way, *elements]})


@pytest.mark.parametrize(
    ("text", "match"),
    [
        (_overpass([]).replace('"lat": 53.5501', '"lat": 5' + "0" * 400), r"elements\[0\]"),
        (_overpass([json.loads(deep(300))]), r"elements\[5\].*nested deeper"),
        (_overpass([{"type": "node", "id": 7, "lat": "53.5", "lon": "9.9"}]),
         r"node/7.*lat and lon must be numbers"),
        (_overpass([{"type": "relation", "id": 8, "tags": {"building": "yes"}, "members": 5}]),
         r"relation/8.*members must be a list"),
    ],
)  # fmt: skip
def test_hostile_overpass_json(
    conn: psycopg.Connection, tmp_path: Path, text: str, match: str
) -> None:
    _refused(conn, _navgraph(tmp_path, text), "overpass", match)


@pytest.mark.parametrize(
    "member",
    [
        {"type": "way", "role": "outer", "geometry": [{"lat": 53.55}, {"lat": 53.56, "lon": 9.9}]},
        {"type": "way", "role": "outer", "ref": [1]},
        {"type": "way", "role": "outer", "geometry": [{"lat": "x", "lon": "y"}] * 3},
    ],
)
def test_broken_building_members_drop_the_building(
    conn: psycopg.Connection, tmp_path: Path, member: dict[str, object]
) -> None:
    rel = {"type": "relation", "id": 8, "tags": {"building": "yes"}, "members": [member]}
    path = _navgraph(tmp_path, _overpass([rel]))
    report = load_navgraph(conn, f"hl-{uuid.uuid4().hex[:8]}", path, fmt="overpass")
    conn.commit()
    assert report.counts["navpoints"] == 4 and report.dropped["buildings_not_assembled"] == 1


@pytest.mark.parametrize(
    ("line", "match"),
    [
        ("c2,p0," + "x" * 140_000, r"c\.csv:3: not CSV: field larger than field limit"),
        ("c\x002,p0,p3", r"c\.csv:3: field 'name': a NUL character"),
    ],
)
def test_hostile_configs(conn: psycopg.Connection, tmp_path: Path, line: str, match: str) -> None:
    name = f"hl-{uuid.uuid4().hex[:8]}"
    load_navgraph(conn, name, _navgraph(tmp_path, NAVGRAPH.decode()), fmt="json")
    conn.commit()
    path = tmp_path / "c.csv"
    path.write_text(f"name,start,destination\nc1,p0,p2\n{line}\n")
    with pytest.raises(LoadError, match=match):
        load_configs(conn, name, path)


@pytest.mark.parametrize("value", ["1e200", "-1e308", "1e308"])
def test_huge_config_coordinates(conn: psycopg.Connection, tmp_path: Path, value: str) -> None:
    name = f"hl-{uuid.uuid4().hex[:8]}"
    load_navgraph(conn, name, _navgraph(tmp_path, NAVGRAPH.decode()), fmt="json")
    conn.commit()
    path = tmp_path / "xy.csv"
    path.write_text(f"name,start_x,start_y,dest_x,dest_y\nc1,0,5,{value},5\n")
    with pytest.raises(LoadError, match=r"xy\.csv:2: field 'dest_x': a coordinate beyond"):
        load_configs(conn, name, path)


@pytest.mark.parametrize(
    ("line", "match"),
    [
        ('{"timestamp_ms": 1' + "0" * 5000 + ', "x": 1, "y": 0, "z": 0, "vx": 4, "vy": 0}',
         r"o\.ndjson:3: .*longer than 100"),
        ('{"timestamp_ms": 500, "x": 1' + "0" * 400 + ', "y": 0, "z": 0, "vx": 4, "vy": 0}',
         r"o\.ndjson:3: .*longer than 100"),
        ('{"timestamp_ms": 500, "x": ' + deep(5000) + ', "y": 0, "z": 0, "vx": 4, "vy": 0}',
         r"o\.ndjson:3: .*nested deeper"),
        ('{"timestamp_ms": 500, "x": 1, "y": 0, "z": 0, "vx": 4, "vy": 0, "subject": "a\\u0000"}',
         r"o\.ndjson:3: field 'subject': a NUL character"),
        ('{"timestamp_ms": 123456789012345678901234, "x": 1, "y": 0, "z": 0, "vx": 4, "vy": 0}',
         r"o\.ndjson:3: field 'timestamp_ms': a time stamp beyond"),
    ],
)  # fmt: skip
def test_hostile_ndjson(
    conn: psycopg.Connection, obs_terrain: Terrain, tmp_path: Path, line: str, match: str
) -> None:
    good = [json.dumps({"timestamp_ms": i * 250, "x": i, "y": 0, "z": 0, "vx": 4, "vy": 0})
            for i in range(2)]  # fmt: skip
    path = tmp_path / "o.ndjson"
    path.write_text("\n".join([*good, line]) + "\n")
    [run] = _log(conn, obs_terrain, path)
    assert run["status"] == "rejected"
    import re

    assert re.search(match, str(run["error"])), run["error"]


def test_hostile_ndjson_over_http_is_422(
    settings: Settings, conn: psycopg.Connection, obs_terrain: Terrain
) -> None:
    with TestClient(create_app(settings)) as client:
        run = client.post(f"/terrains/{obs_terrain.name}/runs", json={"category": "H1"}).json()
        for line in ('{"timestamp_ms": ' + "9" * 5000 + "}", '{"x": ' + deep(5000) + "}"):
            resp = client.post(f"/runs/{run['run_id']}/observations", content=line.encode(),
                               headers={"Content-Type": "application/x-ndjson"})  # fmt: skip
            assert resp.status_code == 422, resp.text
            assert "body:1" in resp.json()["error"]["message"]


def test_nul_and_long_numbers_in_a_csv_log(
    conn: psycopg.Connection, obs_terrain: Terrain, tmp_path: Path
) -> None:
    path = tmp_path / "nul.csv"
    path.write_bytes(b"run,subject,timestamp_ms,x,y,z,vx,vy\nr1,a\x00b,0,0,0,0,4,0\n"
                     b"r2,ok,0,0,0,0,4,0\nr2,ok,250,1,0,0,4,0\n")  # fmt: skip
    runs = _log(conn, obs_terrain, path)
    assert [r["status"] for r in runs] == ["rejected", "loaded"]
    assert "nul.csv:2: a NUL character at column 5" in str(runs[0]["error"])


# --- D13: invalid UTF-8 is refused with its place ---------------------------------------------


def test_latin1_in_a_csv_subject_is_rejected_with_the_line(
    conn: psycopg.Connection, obs_terrain: Terrain, tmp_path: Path
) -> None:
    path = tmp_path / "latin.csv"
    path.write_bytes(b"run,subject,timestamp_ms,x,y,z,vx,vy\n"
                     + b"".join(b"r1,J\xfcrgen,%d,%d,0,0,4,0\n" % (i * 250, i) for i in range(3))
                     + b"r2,Juergen,0,0,0,0,4,0\nr2,Juergen,250,1,0,0,4,0\n")  # fmt: skip
    runs = _log(conn, obs_terrain, path)
    assert [r["status"] for r in runs] == ["rejected", "loaded"], runs
    assert "latin.csv:2: not UTF-8 text (byte 0xfc at column 5)" in str(runs[0]["error"])
    assert conn.execute("SELECT count(*) FROM iia.run WHERE subject LIKE %s",
                        ("%\ufffd%",)).fetchone() == (0,)  # fmt: skip


# --- D14: big files in bounded memory ----------------------------------------------------------


def test_gpx_waypoints_before_the_track_take_no_memory(tmp_path: Path) -> None:
    path = tmp_path / "wpt.gpx"
    wpt = b'<wpt lat="53.5" lon="9.9"><name>w</name><ele>1</ele></wpt>\n'
    trk = b"".join(b'<trkpt lat="53.55" lon="9.93"><time>2023-01-01T00:00:%02dZ</time></trkpt>'
                   % i for i in range(30))  # fmt: skip
    with path.open("wb") as f:
        f.write(b'<?xml version="1.0"?><gpx>')
        f.write(wpt * 200_000)  # 12 MB
        f.write(b"<trk><name>walk</name><trkseg>" + trk + b"</trkseg></trk></gpx>")
    tracemalloc.start()
    with path.open("rb") as f:
        rows = list(gpx_rows(f, "wpt.gpx", srid=32632))
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert len(rows) == 30 and {r.key for r in rows} == {"walk"}
    assert peak < 4 << 20, peak


def test_a_big_navgraph_json_is_read_in_bounded_memory(tmp_path: Path) -> None:
    path = tmp_path / "big.json"
    with path.open("w") as f:
        f.write('{"reachspecs": [], "navpoints": [')
        f.write(",\n".join(f'{{"id": "p{i}", "x": {i}.5, "y": 2.25, "z": 0}}'
                           for i in range(300_000)))  # fmt: skip
        f.write('], "terrain": {"unit_m": 1}}')
    assert path.stat().st_size > 10 << 20
    tracemalloc.start()
    n = 0
    for item in stream_object(path, {"navpoints", "reachspecs"}):
        n += item.key == "navpoints" and item.index is not None
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert n == 300_000
    assert peak < 8 << 20, peak


# --- D15: one rule for empty inputs; two tracks of one name ------------------------------------


@pytest.mark.parametrize(
    ("name", "data"),
    [
        ("empty.ndjson", b""),
        ("blank.ndjson", b"\n\n"),
        ("header.csv", b"timestamp_ms,x,y,z,vx,vy\n"),
        ("empty.csv", b""),
        ("notrack.gpx", b'<?xml version="1.0"?><gpx><wpt lat="1" lon="2"/></gpx>'),
    ],
)
def test_every_empty_log_is_rejected(
    conn: psycopg.Connection, obs_terrain: Terrain, tmp_path: Path, name: str, data: bytes
) -> None:
    path = tmp_path / name
    path.write_bytes(data)
    [run] = _log(conn, obs_terrain, path)
    assert run["status"] == "rejected"
    assert "empty" in str(run["error"]) or "no observations" in str(run["error"])


def test_two_tracks_of_one_name_are_two_runs(
    conn: psycopg.Connection, obs_terrain: Terrain, tmp_path: Path
) -> None:
    def trk(second: int) -> bytes:
        pts = b"".join(b'<trkpt lat="53.55%d" lon="9.93"><time>2023-01-01T00:%02d:%02dZ</time>'
                       b"</trkpt>" % (i, second, i) for i in range(5))  # fmt: skip
        return b"<trk><name>walk</name><trkseg>" + pts + b"</trkseg></trk>"

    path = tmp_path / "twice.gpx"
    path.write_bytes(b'<?xml version="1.0"?><gpx>' + trk(1) + trk(2) + b"</gpx>")
    runs = _log(conn, obs_terrain, path)
    assert [(r["status"], r["key"], r["observations"]) for r in runs] == [
        ("loaded", "walk", 5),
        ("loaded", "walk #2", 5),
    ]


def test_observation_csv_unchanged(conn: psycopg.Connection, obs_terrain: Terrain,
                                   tmp_path: Path) -> None:  # fmt: skip
    path = tmp_path / "ok.csv"
    path.write_bytes(OBS_CSV)
    [run] = _log(conn, obs_terrain, path)
    assert run["status"] == "loaded" and run["observations"] == 40
