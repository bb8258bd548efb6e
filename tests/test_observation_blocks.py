"""The block parser of CSV logs (loaders/observation_blocks.py) against the line parser:
random multi-run logs with metadata columns, optional vz/yaw and hostile lines at random
places (block boundaries included) give the same rows, the same errors (file, line, field,
reason), and loaded, the same outcomes, stored rows, content hashes and stored metrics."""

from __future__ import annotations

import io
import random
from pathlib import Path
from typing import Any

import numpy as np
import psycopg
import pytest

import loaders.observation_batches as batches
import loaders.observation_parallel as parallel
import loaders.observations as observations
from loaders import observation_copy as oc
from loaders.observation_batches import load_rows
from loaders.observation_files import Job, load_jobs, terrain
from loaders.observation_formats import BlockParsing, csv_rows
from loaders.observations import Block, LoadResult, Row, RunMeta
from service.errors import LoadError
from tests.support.terrains import insert_terrain

#: Replacements of one field: numbers in awkward spellings, and what the line parser refuses.
FIELD_HOSTILE = [
    "abc", "", " ", "1_0", "\u0661", "nan", "NaN", "inf", "-inf", "True", "false", "1e400",
    "1e-200", "5e-324", "0", "-0.0", "1.5e3", " 12.5 ", "+3", "1e", ".", "0x10", "1.0e0",
    "2.2250738585072011e-308", "12345678901234567890.5", "1.5e-05", "7.",
]  # fmt: skip
#: Replacements of a time stamp.
TIME_HOSTILE = ["5.0", "1e3", "5.5", "1e16", "-0", " 7", "+8", "x", "", "1_000", "9" * 30]


def _number(rng: random.Random) -> str:
    v = rng.uniform(-1000, 1000)
    kind = rng.random()
    if kind < 0.6:
        return f"{v:.3f}"
    if kind < 0.8:
        return repr(v)
    if kind < 0.9:
        return f"{v:.4e}"
    return str(int(v))


def make_log(
    rng: random.Random, *, runs: int, per: tuple[int, int], hostile: float, keys: bool = True
) -> bytes:
    """A multi-run CSV log; `hostile`: the share of lines spoiled one way or another (their
    run keys too unless not `keys`)."""
    opt = rng.sample(["vz", "yaw"], rng.randint(0, 2))
    meta = rng.sample(["category", "subject", "config"], rng.randint(0, 3))
    extra = ["note"] if rng.random() < 0.3 else []
    names = ["run", "timestamp_ms", "x", "y", "z", "vx", "vy", *opt, *meta, *extra]
    rng.shuffle(names)
    lines: list[bytes] = [",".join(names).encode()]
    for r in range(runs):
        key = f"r{r}" if rng.random() < 0.9 else f"walker-{r}-\u00e4"
        t = rng.randint(-(10**12), 10**12)
        cat = rng.choice(["H1", "H2", "", "B1"])
        for _ in range(rng.randint(*per)):
            t += rng.randint(1, 400)
            f = {"run": key, "timestamp_ms": str(t), "note": rng.choice(["", "ok", "a b"])}
            for c in ("x", "y", "z", "vx", "vy"):
                f[c] = _number(rng)
            for c in opt:
                f[c] = _number(rng) if rng.random() < 0.7 else ""
            for c in meta:
                f[c] = {"category": cat, "subject": "s1", "config": ""}[c]
            if "category" in meta and rng.random() < 0.02:
                f["category"] = "H9"  # metadata changing inside a run
            if rng.random() < hostile:
                _spoil(rng, f, names, keys)
            lines.append(",".join(f[n] for n in names).encode())
            if keys and rng.random() < hostile / 4:
                lines[-1] = _spoil_line(rng, lines[-1])
    eol = b"\r\n" if rng.random() < 0.2 else b"\n"
    data = eol.join(lines)
    return data if rng.random() < 0.2 else data + eol


def _spoil(rng: random.Random, f: dict[str, str], names: list[str], keys: bool) -> None:
    kind = rng.random() * (1.0 if keys else 0.8)  # not keys: no quotes either (csv.Error)
    if kind < 0.55:
        c = rng.choice(["x", "y", "z", "vx", "vy", *(n for n in names if n in ("vz", "yaw"))])
        f[c] = rng.choice(FIELD_HOSTILE)
    elif kind < 0.7:
        f["timestamp_ms"] = rng.choice(TIME_HOSTILE)
    elif kind < 0.8:
        f["timestamp_ms"] = str(int(f["timestamp_ms"]) - rng.randint(0, 1000))  # out of order
    elif kind < 0.9:
        f["run"] = rng.choice([f" {f['run']}", f"{f['run']} ", "r0", '"r1"', ""])
    else:
        c = rng.choice(names)
        f[c] = rng.choice(['"1.5"', '"a,b"', '"open', "a\x00b", "\ufeff1"])


def _spoil_line(rng: random.Random, line: bytes) -> bytes:
    return rng.choice([
        b"", b"   ", line + b"\r", line.replace(b",", b"", 1), line + b",9", b"\xef\xbb\xbf" + line,
        line.replace(b"1", b"\xff", 1), line + b"\r\r", b"\r".join(line.split(b",", 1)),
        line.replace(b"0", b"\t0", 1), line + b"\n",
    ])  # fmt: skip


def flat(rows: list[Row]) -> list[tuple[Any, ...]]:
    """Per line: number, key, metadata (on a run's first row only, the only one used), and
    the sample's bytes or the error's message and field."""
    out: list[tuple[Any, ...]] = []
    prev: object = object()
    for r in rows:
        first, prev = r.key != prev, r.key
        if type(r.rec) is Block:
            for i, (line, sample) in enumerate(zip(r.rec.lines, r.rec.array, strict=True)):
                out.append((int(line), r.key, r.meta if first and i == 0 else None,
                            sample.tobytes()))  # fmt: skip
        elif isinstance(r.rec, LoadError):
            out.append((r.line, r.key, r.meta if first else None, r.rec.message, r.rec.field))
        else:
            assert isinstance(r.rec, tuple)
            out.append((r.line, r.key, r.meta if first else None, oc.samples([r.rec]).tobytes()))
    return out


def parse(data: bytes, blocks: BlockParsing | None, **kw: Any) -> list[Row]:
    return list(csv_rows(io.BytesIO(data), "log.csv", blocks=blocks, **kw))


def small_blocks(rng: random.Random) -> BlockParsing:
    return BlockParsing(block_bytes=rng.randint(60, 3000), min_lines=1)


@pytest.mark.parametrize("seed", range(60))
def test_block_rows_equal_the_line_rows(seed: int) -> None:
    rng = random.Random(seed)
    hostile = rng.choice([0.0, 0.002, 0.01, 0.05, 0.3])
    data = make_log(rng, runs=rng.randint(1, 40), per=(1, 120), hostile=hostile)
    blocks = small_blocks(rng)
    lines = parse(data, None)
    got = parse(data, blocks)
    assert flat(got) == flat(lines)
    if hostile == 0.0 and b"\xc3" not in data:  # clean ASCII blocks take the fast path
        assert any(type(r.rec) is Block for r in got)
    for share in ((0, 2), (1, 2), (2, 3)):
        assert flat(parse(data, blocks, share=share)) == flat(parse(data, None, share=share))


def test_the_fast_path_takes_clean_blocks_and_leaves_the_hostile_ones() -> None:
    """A clean block is parsed at once, a block with one bad line line by line, exactly."""
    rows = [f"r{i // 50},{1000 + i},{i}.5,1,2,3,4" for i in range(400)]
    rows[120] = "r2,1120,1.5,oops,2,3,4"
    data = ("run,t_ms,x,y,z,vx,vy\n" + "\n".join(rows) + "\n").encode()
    got = parse(data, BlockParsing(block_bytes=1000, min_lines=1))
    assert sum(len(r.rec) for r in got if isinstance(r.rec, Block)) > 300
    errors = [r.rec.message for r in got if isinstance(r.rec, LoadError)]
    assert errors == ["log.csv:122: field 'y': not a number: 'oops'"]
    assert flat(got) == flat(parse(data, None))


def _load(
    conn: psycopg.Connection,
    name: str,
    data: bytes,
    blocks: BlockParsing | None,
    file: str = "log.csv",
) -> LoadResult:
    t = terrain(conn, name)
    rows = csv_rows(io.BytesIO(data), file, blocks=blocks)
    return load_rows(conn, t.id, t.srid, file, rows, RunMeta("H1"), ext_key="log")


def stored(conn: psycopg.Connection, result: LoadResult) -> dict[str, Any]:
    """What a load stored, with run ids replaced by the run's place among the outcomes."""
    ids = [r.run_id for r in result.runs]
    place: dict[int | None, int] = {rid: i for i, rid in enumerate(ids) if rid is not None}
    outcomes = [
        {k: v for k, v in r.as_dict().items() if k != "run_id"} | {"run": place.get(r.run_id)}
        for r in result.runs
    ]
    rows = conn.execute(
        "SELECT o.run_id, o.seq, o.t_ms, ST_AsEWKB(o.geom), o.vx, o.vy, o.vz, o.yaw"
        " FROM iia.observation o WHERE o.run_id = ANY(%s) ORDER BY o.run_id, o.seq",
        (list(place),),
    ).fetchall()
    runs = conn.execute(
        "SELECT id, category, subject, route_config_id, ext_key, content_sha256 FROM iia.run"
        " WHERE id = ANY(%s) ORDER BY id",
        (list(place),),
    ).fetchall()
    metrics = conn.execute(
        "SELECT run_id, to_jsonb(m) - 'run_id' - 'terrain_id' - 'computed_at' FROM"
        " iia.run_metric_store m WHERE run_id = ANY(%s) ORDER BY run_id",
        (list(place),),
    ).fetchall()
    conn.rollback()
    return {
        "outcomes": outcomes,
        "rows": sorted((place[r[0]], *r[1:]) for r in rows),
        "runs": sorted((place[r[0]], *r[1:]) for r in runs),
        "metrics": sorted((place[m[0]], m[1]) for m in metrics),
    }


@pytest.mark.parametrize("seed", range(8))
def test_loads_store_the_same_rows_hashes_outcomes_and_metrics(
    db: psycopg.Connection, monkeypatch: pytest.MonkeyPatch, seed: int
) -> None:
    """Both parsers load the same log into a terrain each: the same outcomes (errors with
    their lines and fields, duplicates), stored samples, hashes and metrics; long runs are
    streamed in chunks that split blocks (CHUNK_ROWS 40)."""
    monkeypatch.setattr(observations, "CHUNK_ROWS", 40)
    monkeypatch.setattr(batches, "CHUNK_ROWS", 40)
    rng = random.Random(1000 + seed)
    data = make_log(rng, runs=rng.randint(5, 30), per=(2, 150), hostile=rng.choice([0, 0.01]))
    data += data.split(b"\n", 1)[1] if seed % 3 == 0 else b""  # the runs again: duplicates
    blocks = small_blocks(rng)
    found = []
    for parser in (None, blocks):
        _, name = insert_terrain(db, prefix="blocks", unit_m=1.0)
        db.commit()
        found.append(stored(db, _load(db, name, data, parser)))
    assert found[0] == found[1]
    assert found[0]["rows"]  # something was stored


def test_runs_below_min_abs_fail_on_the_same_line_in_every_chunk(
    db: psycopg.Connection, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A value nearer 0 than MIN_ABS is found by RunWriter after a chunk is taken: with a bad
    line later in the same chunk the bad line's error wins, in a later chunk the value's."""
    monkeypatch.setattr(observations, "CHUNK_ROWS", 30)
    monkeypatch.setattr(batches, "CHUNK_ROWS", 30)
    rows = [f"a,{1000 + i},{i}.25,1,2,3,4" for i in range(100)]
    rows[5] = "a,1005,1e-150,1,2,3,4"  # chunk 1
    rows[20] = "a,1020,1,2,3,4"  # chunk 1: a missing field
    rows += [f"b,{1000 + i},{i}.25,1,2,3,4" for i in range(100)]
    rows[105] = "b,1005,1e-150,1,2,3,4"  # chunk 1
    rows[150] = "b,1050,x,2,3,4,5"  # chunk 2
    data = ("run,timestamp_ms,x,y,z,vx,vy\n" + "\n".join(rows) + "\n").encode()
    found = []
    for parser in (None, BlockParsing(block_bytes=500, min_lines=1)):
        _, name = insert_terrain(db, prefix="blocks", unit_m=1.0)
        db.commit()
        found.append(stored(db, _load(db, name, data, parser)))
    assert found[0] == found[1]
    assert [o["error"] for o in found[1]["outcomes"]] == [
        "log.csv:22: expected 7 fields, found 6",
        "log.csv:107: field 'x': a value nearer 0 than ±1e-100 other than 0: 1e-150 (write 0)",
    ]


def test_parallel_load_of_a_big_log_equals_the_serial_line_parser(
    db: psycopg.Connection, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """`--jobs 2` on a log of several default blocks (the processes parse blocks, 1 MiB)
    stores what the serial line parser stores, spoiled run keys included (a run whose key
    comes back after a spoiled line: the part before it loads, the part after is refused)."""
    rng = random.Random(7)
    data = make_log(rng, runs=400, per=(80, 160), hostile=0.0005)
    assert len(data) > 3 << 20
    log = tmp_path / "big.csv"
    log.write_bytes(data)
    _, serial = insert_terrain(db, prefix="blocks", unit_m=1.0)
    _, shared = insert_terrain(db, prefix="blocks", unit_m=1.0)
    db.commit()
    expected = stored(db, _load(db, serial, data, None, str(log)))
    monkeypatch.setattr(parallel, "PARALLEL_BYTES", 1)
    got = load_jobs(db, terrain(db, shared), [Job(log, RunMeta("H1"), key="log")], workers=2)
    assert [r.status for r in got.runs].count("loaded") > 200
    assert stored(db, got) == expected


def test_hostile_spellings_are_parsed_as_python_does() -> None:
    """Every hostile field alone in a block of clean lines: the same sample or error."""
    base = [f"r,{1000 + i},1.5,2,3,4,5,6,7" for i in range(40)]
    for text in FIELD_HOSTILE + TIME_HOSTILE:
        for col in range(1, 9):
            rows = list(base)
            f = rows[17].split(",")
            f[col] = text
            rows[17] = ",".join(f)
            data = ("run,timestamp_ms,x,y,z,vx,vy,vz,yaw\n" + "\n".join(rows) + "\n").encode()
            blocks = BlockParsing(block_bytes=10_000, min_lines=1)
            assert flat(parse(data, blocks)) == flat(parse(data, None)), (text, col)


def test_absent_optional_values_are_the_line_parsers_nan() -> None:
    """An empty vz or yaw is the NaN of `oc.samples` bit for bit (the content hash)."""
    data = ("run,timestamp_ms,x,y,z,vx,vy,vz,yaw\n"
            + "".join(f"r,{i},1,2,3,4,5,,{i}\n" for i in range(1, 30))).encode()  # fmt: skip
    got = parse(data, BlockParsing(block_bytes=10_000, min_lines=1))
    assert type(got[0].rec) is Block
    a = got[0].rec.array
    assert np.isnan(a[:, 6]).all()
    assert a[:, 6].tobytes() == oc.samples([(1, 1.0, 2.0, 3.0, 4.0, 5.0, None, 1.0)])[
        :, 6
    ].tobytes() * len(a)


def test_the_run_after_a_rejected_short_run_keeps_its_first_sample(
    db: psycopg.Connection,
) -> None:
    """A short run refused after it was read whole (a value nearer 0 than MIN_ABS) does not
    take the next run's first row with it (it did before: b stored 2 of its 3 samples)."""
    data = (
        b"run,timestamp_ms,x,y,z,vx,vy\na,1,1e-150,1,1,1,1\na,2,1,1,1,1,1\n"
        b"b,1,1,1,1,1,1\nb,2,2,1,1,1,1\nb,3,3,1,1,1,1\n"
    )
    for parser in (None, BlockParsing(block_bytes=40, min_lines=1)):
        _, name = insert_terrain(db, prefix="blocks", unit_m=1.0)
        db.commit()
        result = _load(db, name, data, parser)
        got = [(r.key, r.status, r.first_line, r.observations) for r in result.runs]
        assert got == [("a", "rejected", 2, 0), ("b", "loaded", 4, 3)]


def test_a_load_skips_the_observation_marks_only_in_its_own_transactions(
    db: psycopg.Connection, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Migration 0025: the loader's transactions skip the observation insert trigger (their
    runs are marked by their own insert); the stored metrics are those of the SQL for short
    and streamed runs alike, and afterwards a write of observations marks its run again."""
    monkeypatch.setattr(observations, "CHUNK_ROWS", 50)
    monkeypatch.setattr(batches, "CHUNK_ROWS", 50)
    rows = [f"{k},{1000 + 250 * i},{i * 3.5},{(i % 7) * 2.0},0,1,2" for k, n in
            (("short", 30), ("long", 140)) for i in range(n)]  # fmt: skip
    data = ("run,timestamp_ms,x,y,z,vx,vy\n" + "\n".join(rows) + "\n").encode()
    _, name = insert_terrain(db, prefix="blocks", unit_m=1.0)
    db.commit()
    result = _load(db, name, data, BlockParsing(block_bytes=2000, min_lines=1))
    ids = [r.run_id for r in result.runs]
    assert [r.status for r in result.runs] == ["loaded", "loaded"]
    setting = db.execute("SELECT current_setting('iia.load_new_runs', true)").fetchone()
    assert setting is not None and setting[0] in ("", None)
    stored_n = "SELECT n_observations FROM iia.run_metric_store WHERE run_id = %s"
    sql_n = "SELECT n_observations, cd FROM iia_api.compute_run_metrics(ARRAY[%s::bigint])"
    for rid, n in zip(ids, (30, 140), strict=True):
        assert db.execute(stored_n, (rid,)).fetchone() == (n,)
        cd = db.execute("SELECT cd FROM iia.run_metric_store WHERE run_id = %s", (rid,))
        assert db.execute(sql_n, (rid,)).fetchone() == (n, pytest.approx(cd.fetchone()[0]))  # type: ignore[index]
    db.execute(
        "INSERT INTO iia.observation (run_id, seq, t_ms, geom, vx, vy)"
        " VALUES (%s, 30, 999999, ST_MakePoint(1, 2, 0), 1, 1)",
        (ids[0],),
    )
    db.commit()
    assert db.execute(stored_n, (ids[0],)).fetchone() == (31,)
    db.rollback()


def test_an_upload_into_an_existing_run_stores_the_same_with_blocks(
    db: psycopg.Connection,
) -> None:
    """`load_into_run` (the HTTP upload) with the block parser: the same rows, hash and
    metrics as with the line parser, or the same error."""
    from loaders.observations import load_into_run
    from service.runs import create_empty_run

    rng = random.Random(5)
    data = make_log(rng, runs=1, per=(400, 400), hostile=0.0)
    bad = data[: len(data) // 2] + b"oops\n" + data[len(data) // 2 :]
    _, name = insert_terrain(db, prefix="blocks", unit_m=1.0)
    db.commit()
    for body in (data, bad):
        found = []
        for parser in (None, BlockParsing(block_bytes=3000, min_lines=1)):
            rid = create_empty_run(db, name, category="H1")
            db.commit()
            try:
                rows = csv_rows(io.BytesIO(body), "body", blocks=parser)
                got = stored(db, LoadResult([load_into_run(db, rid, "body", rows)]))
                result: Any = (got["outcomes"], [r[1:] for k in ("rows", "runs", "metrics")
                                                 for r in got[k]])  # fmt: skip
            except LoadError as exc:
                db.rollback()
                result = exc.message
            found.append(result)
            db.execute("DELETE FROM iia.run WHERE id = %s", (rid,))
            db.commit()
        assert found[0] == found[1]
