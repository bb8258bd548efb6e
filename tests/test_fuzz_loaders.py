"""Hostile files for every loader: mutated (truncated, re-encoded, garbage, NaN / Infinity /
1e308, huge lines; numbers of 400 and 5,000 digits, time stamps beyond a bigint, deep
nesting, lone surrogates, NUL bytes, Latin-1 bytes, COPY's end-of-data line `\\.`)
navgraph JSON/CSV, Overpass JSON, PBF and observation CSV/NDJSON/GPX. Each load either
succeeds or raises a DomainError naming the file; a failed load stores nothing (row
counts), and nothing else escapes. The number of examples per test is
IIA_FUZZ_EXAMPLES (default 25; the suite stays small, a long run is a parameter away)."""

from __future__ import annotations

import json
import os
import uuid
from collections.abc import Callable
from pathlib import Path

import psycopg
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from loaders.navgraph import load_navgraph
from loaders.observation_files import Job, load_jobs
from loaders.observations import RunMeta
from service.errors import DomainError, LoadError
from service.terrains import Terrain
from tests.conftest import DATA

TABLES = ("terrain", "navpoint", "reachspec", "obstacle", "route_config", "run", "observation")
EXAMPLES = int(os.environ.get("IIA_FUZZ_EXAMPLES", "25"))
FUZZ = settings(
    max_examples=EXAMPLES,
    deadline=None,
    database=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
NAVGRAPH = json.dumps(
    {
        "terrain": {"unit_m": 1, "walk_speed": 1.4},
        "navpoints": [{"id": f"p{i}", "x": 10.0 * i, "y": 5.0, "z": 0} for i in range(6)],
        "reachspecs": [{"from": f"p{i}", "to": f"p{i + 1}"} for i in range(5)],
    },
    indent=1,
).encode()
NAV_CSV = b"id,x,y,z\n" + b"".join(b"p%d,%d,5,0\n" % (i, 10 * i) for i in range(6))
REACH_CSV = b"from,to\n" + b"".join(b"p%d,p%d\n" % (i, i + 1) for i in range(5))
OVERPASS = json.dumps(
    {
        "elements": [
            *({"type": "node", "id": i, "lat": 53.55 + i * 1e-4, "lon": 9.93} for i in range(1, 6)),
            {"type": "way", "id": 9, "nodes": [1, 2, 3, 4, 5], "tags": {"highway": "footway"}},
        ]
    }
).encode()
OBS_CSV = b"timestamp_ms,x,y,z,vx,vy\n" + b"".join(
    b"%d,%d,0,0,4,0\n" % (i * 250, i) for i in range(40)
)
OBS_NDJSON = b"".join(
    json.dumps({"timestamp_ms": i * 250, "x": i, "y": 0, "z": 0, "vx": 4, "vy": 0}).encode() + b"\n"
    for i in range(40)
)
HOSTILE_NUMBERS = [b"NaN", b"nan", b"Infinity", b"-Infinity", b"inf", b"1e308", b"-1e308", b"1e999"]
#: Numbers the adversarial test of issue 19 used: 400 and 5,000 digits, beyond a bigint.
HUGE_NUMBERS = [b"1" + b"0" * 400, b"9" * 5000, b"9000000000000000000", b"-9000000000000000000",
                b"123456789012345678901234"]  # fmt: skip
DEEP = b'{"a": ' * 300 + b"1" + b"}" * 300
#: Bytes spliced in: a NUL, Latin-1, a lone surrogate (JSON escape), COPY's end-of-data line.
HOSTILE_BYTES = [b"\x00", b"\xe9", b"\\ud800", b"\n\\.\n", b"\r\n\\.\r\n", b"[" * 5000]


def counts(conn: psycopg.Connection) -> dict[str, int]:
    return {
        t: int(
            conn.execute(
                psycopg.sql.SQL("SELECT count(*) FROM {}").format(psycopg.sql.Identifier("iia", t))
            ).fetchone()[0]  # type: ignore[index]
        )
        for t in TABLES
    }


def mutations() -> st.SearchStrategy[Callable[[bytes], bytes]]:
    """Ways to damage a file: truncate, splice garbage, swap in hostile numbers, re-encode,
    a huge line, repeat or negate a time stamp."""

    def truncate(at: float) -> Callable[[bytes], bytes]:
        return lambda b: b[: int(len(b) * at)]

    def splice(at: float, junk: bytes) -> Callable[[bytes], bytes]:
        return lambda b: b[: int(len(b) * at)] + junk + b[int(len(b) * at) :]

    def number(which: int, word: bytes) -> Callable[[bytes], bytes]:
        def f(b: bytes) -> bytes:
            import re

            spots = [m.span() for m in re.finditer(rb"(?<![\w.])-?\d+(\.\d+)?(?![\w.])", b)]
            if not spots:
                return b
            s, e = spots[which % len(spots)]
            return b[:s] + word + b[e:]

        return f

    def encode(codec: str) -> Callable[[bytes], bytes]:
        return lambda b: b.decode("utf-8").encode(codec)

    def huge(at: float) -> Callable[[bytes], bytes]:
        return splice(at, b"x" * 2_000_000)

    return st.one_of(
        st.floats(0, 1).map(truncate),
        st.builds(splice, st.floats(0, 1), st.binary(min_size=1, max_size=64)),
        st.builds(number, st.integers(0, 200), st.sampled_from(HOSTILE_NUMBERS)),
        st.builds(number, st.integers(0, 200), st.sampled_from([*HUGE_NUMBERS, DEEP])),
        st.builds(splice, st.floats(0, 1), st.sampled_from(HOSTILE_BYTES)),
        st.sampled_from(["utf-16", "utf-32", "cp500"]).map(encode),
        st.floats(0, 1).map(huge),
        st.just(lambda b: b.replace(b"250,", b"0,", 3)),  # repeated time stamps
        st.just(lambda b: b.replace(b"500,", b"-500,", 1)),  # a negative time stamp
    )


def attempt(conn: psycopg.Connection, file: str, load: Callable[[], object]) -> bool:
    """Run `load`; True when it stored; on an error: a DomainError naming `file`, nothing kept."""
    before = counts(conn)
    conn.commit()
    try:
        load()
    except DomainError as exc:
        conn.rollback()
        assert exc.message, exc
        if isinstance(exc, LoadError):
            assert exc.file.endswith(Path(file).name) and exc.reason
        assert counts(conn) == before, exc.message
        return False
    conn.commit()
    return True


@given(mutate=mutations())
@FUZZ
def test_navgraph_json(
    conn: psycopg.Connection, tmp_path: Path, mutate: Callable[[bytes], bytes]
) -> None:
    path = tmp_path / f"{uuid.uuid4().hex}.json"
    path.write_bytes(mutate(NAVGRAPH))
    attempt(conn, str(path), lambda: load_navgraph(conn, f"fz-{path.stem}", path, fmt="json"))


@given(mutate=mutations(), which=st.booleans())
@FUZZ
def test_navgraph_csv(
    conn: psycopg.Connection, tmp_path: Path, mutate: Callable[[bytes], bytes], which: bool
) -> None:
    d = tmp_path / uuid.uuid4().hex
    d.mkdir()
    (d / "navpoints.csv").write_bytes(mutate(NAV_CSV) if which else NAV_CSV)
    (d / "reachspecs.csv").write_bytes(REACH_CSV if which else mutate(REACH_CSV))
    attempt(conn, "s.csv", lambda: load_navgraph(conn, f"fz-{d.name}", d, fmt="csv"))


@given(mutate=mutations())
@FUZZ
def test_overpass_json(
    conn: psycopg.Connection, tmp_path: Path, mutate: Callable[[bytes], bytes]
) -> None:
    path = tmp_path / f"{uuid.uuid4().hex}.overpass.json"
    path.write_bytes(mutate(OVERPASS))
    attempt(conn, str(path), lambda: load_navgraph(conn, f"fz-{path.stem}", path, fmt="overpass"))


@given(cut=st.floats(0.0, 0.99), junk=st.binary(min_size=0, max_size=4096))
@settings(max_examples=10, deadline=None, database=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])  # fmt: skip
def test_pbf_truncated_or_garbage(
    conn: psycopg.Connection, tmp_path: Path, cut: float, junk: bytes
) -> None:
    real = (DATA / "osm" / "helsinki-centre.osm.pbf").read_bytes()
    path = tmp_path / f"{uuid.uuid4().hex}.osm.pbf"
    path.write_bytes(real[: int(len(real) * cut)] + junk)
    stored = attempt(
        conn, str(path), lambda: load_navgraph(conn, f"fz-{path.stem}", path, fmt="pbf")
    )
    assert not stored or junk == b"" or cut > 0.5


@pytest.fixture
def obs_terrain(conn: psycopg.Connection) -> Terrain:
    name = f"fz-obs-{uuid.uuid4().hex[:8]}"
    tid = conn.execute(
        "INSERT INTO iia.terrain (name, srid, unit_m, walk_speed) VALUES (%s, 32632, 1, 1.4)"
        " RETURNING id",
        (name,),
    ).fetchone()[0]  # type: ignore[index]
    conn.commit()
    return Terrain(int(tid), name, 32632, 1.0, 1.4)


def _load_log(conn: psycopg.Connection, t: Terrain, path: Path) -> tuple[int, int, int]:
    """Load one log; (runs stored, observations stored by those runs, rejected)."""
    before = counts(conn)
    conn.commit()
    result = load_jobs(conn, t, [Job(path, RunMeta("H1"))])
    after = counts(conn)
    loaded = [r for r in result.runs if r.status == "loaded"]
    rejected = [r for r in result.runs if r.status == "rejected"]
    for r in rejected:
        assert r.error and path.name in r.error
    # nothing partial: exactly the loaded runs and their observations were added
    assert after["run"] - before["run"] == len(loaded)
    assert after["observation"] - before["observation"] == sum(r.observations for r in loaded)
    return len(loaded), sum(r.observations for r in loaded), len(rejected)


@given(mutate=mutations(), fmt=st.sampled_from(["csv", "ndjson"]))
@FUZZ
def test_observation_logs(
    conn: psycopg.Connection, obs_terrain: Terrain, tmp_path: Path,
    mutate: Callable[[bytes], bytes], fmt: str,
) -> None:  # fmt: skip
    path = tmp_path / f"{uuid.uuid4().hex}.{fmt}"
    path.write_bytes(mutate(OBS_CSV if fmt == "csv" else OBS_NDJSON))
    _load_log(conn, obs_terrain, path)


@pytest.mark.parametrize("word", HOSTILE_NUMBERS)
def test_hostile_numbers_in_a_log_are_rejected_with_the_line(
    conn: psycopg.Connection, obs_terrain: Terrain, tmp_path: Path, word: bytes
) -> None:
    path = tmp_path / "n.csv"
    path.write_bytes(OBS_CSV.replace(b"\n2500,10,", b"\n2500," + word + b",", 1))
    result = load_jobs(conn, obs_terrain, [Job(path, RunMeta("H1"))])
    [run] = result.runs
    assert run.status == "rejected" and run.error is not None
    assert "n.csv:12" in run.error and "'x'" in run.error, run.error


@pytest.mark.parametrize(
    ("change", "reason"),
    [(b"\n500,", "duplicate time stamp"), (b"\n-250,", "time goes backwards")],
)
def test_repeated_or_negative_time_stamps(
    conn: psycopg.Connection, obs_terrain: Terrain, tmp_path: Path, change: bytes, reason: str
) -> None:
    path = tmp_path / "t.csv"
    path.write_bytes(OBS_CSV.replace(b"\n750,", change, 1))
    assert _load_log(conn, obs_terrain, path) == (0, 0, 1)
    result = load_jobs(conn, obs_terrain, [Job(path, RunMeta("H1"))])
    assert reason in (result.runs[0].error or "")


XXE = b"""<?xml version="1.0"?>
<!DOCTYPE gpx [<!ENTITY xxe SYSTEM "file:///etc/passwd">]>
<gpx><trk><name>&xxe;</name><trkseg><trkpt lat="53.5" lon="9.9"><time>2023-01-01T00:00:00Z</time>
</trkpt></trkseg></trk></gpx>"""
LAUGHS = b"""<?xml version="1.0"?>
<!DOCTYPE lolz [<!ENTITY lol "lol"><!ENTITY lol2 "&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;">
<!ENTITY lol3 "&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;">]>
<gpx><trk><name>&lol3;</name></trk></gpx>"""


@pytest.mark.parametrize("doc", [XXE, LAUGHS], ids=["external-entity", "entity-expansion"])
def test_gpx_entities_are_refused(
    conn: psycopg.Connection, obs_terrain: Terrain, tmp_path: Path, doc: bytes
) -> None:
    path = tmp_path / "evil.gpx"
    path.write_bytes(doc)
    assert _load_log(conn, obs_terrain, path) == (0, 0, 1)
    result = load_jobs(conn, obs_terrain, [Job(path, RunMeta("H1"))])
    assert "refused" in (result.runs[0].error or "")


@pytest.mark.parametrize("encoding", ["UTF-NaN", "x" * 300])
def test_a_gpx_in_an_unknown_encoding_is_refused_with_a_reason(
    conn: psycopg.Connection, obs_terrain: Terrain, tmp_path: Path, encoding: str
) -> None:
    """An XML declaration naming an encoding Python does not know (found by the fuzzer)."""
    real = (DATA / "gpx" / "hamburg-walk.gpx").read_bytes()
    head, rest = real.split(b"?>", 1)
    path = tmp_path / "enc.gpx"
    path.write_bytes(b'<?xml version="1.0" encoding="%s"?>' % encoding.encode() + rest)
    assert head.startswith(b"<?xml")
    assert _load_log(conn, obs_terrain, path) == (0, 0, 1)
    result = load_jobs(conn, obs_terrain, [Job(path, RunMeta("H1"))])
    assert "not readable XML: unknown encoding" in (result.runs[0].error or "")


@given(mutate=mutations())
@settings(max_examples=15, deadline=None, database=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])  # fmt: skip
def test_gpx_mutated(
    conn: psycopg.Connection, obs_terrain: Terrain, tmp_path: Path, mutate: Callable[[bytes], bytes]
) -> None:
    real = (DATA / "gpx" / "hamburg-walk.gpx").read_bytes()
    path = tmp_path / f"{uuid.uuid4().hex}.gpx"
    path.write_bytes(mutate(real))
    _load_log(conn, obs_terrain, path)


def test_formula_text_in_names_is_stored_literally(
    conn: psycopg.Connection, obs_terrain: Terrain, tmp_path: Path
) -> None:
    formula = '=cmd|" /C calc"!A0'
    path = tmp_path / "f.csv"
    path.write_bytes(
        b"run,subject,timestamp_ms,x,y,z,vx,vy\n"
        + b"".join(b'r1,"=cmd|"" /C calc""!A0",%d,%d,0,0,4,0\n' % (i * 250, i) for i in range(5))
    )
    assert _load_log(conn, obs_terrain, path)[0] == 1
    row = conn.execute(
        "SELECT subject FROM iia.run WHERE terrain_id = %s", (obs_terrain.id,)
    ).fetchone()
    assert row == (formula,)
