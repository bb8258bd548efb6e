"""The binary COPY of observations: the stored rows are the parsed values bit for bit (the
same rows as the text COPY stored before), short runs and streamed long ones alike, and the
content hash is the one migration 0024 computes in SQL from stored rows."""

from __future__ import annotations

import hashlib
import struct
from pathlib import Path

import psycopg
import pytest
from psycopg import sql

import loaders.observation_batches as batches
import loaders.observations as observations
from loaders.observation_files import Job, load_jobs, terrain
from loaders.observations import RunMeta
from service.migrate import MIGRATIONS_DIR
from tests.support.terrains import insert_terrain

HEADER = "run,timestamp_ms,x,y,z,vx,vy,vz,yaw"
#: Awkward doubles: shortest repr with 17 digits, -0.0, large and tiny magnitudes.
VALUES = ["0.1", "-0.0", "123456789.12345679", "1.5e-30", "-987654.321", "2.5e11", "7"]

_COLUMNS = sql.SQL(
    "o.run_id, o.seq, o.t_ms, o.vx, o.vy, o.vz, o.yaw, ST_X(o.geom), ST_Y(o.geom),"
    " ST_Z(o.geom), ST_SRID(o.geom), ST_AsEWKB(o.geom)"
)


def write_log(path: Path) -> list[list[str]]:
    """Three runs: a long one (streamed in chunks below), one whose vz and yaw are present on
    some samples only, one without them; the fields of each line."""
    lines: list[list[str]] = []
    for run, n in (("long", 23), ("mixed", 6), ("bare", 4)):
        for i in range(n):
            v = [VALUES[(i + k) % len(VALUES)] for k in range(7)]
            vz = v[5] if run == "long" or (run == "mixed" and i % 2) else ""
            yaw = v[6] if run == "long" or (run == "mixed" and i % 3 == 0) else ""
            lines.append([run, str(10**15 - 10_000 + 250 * i), *v[:5], vz, yaw])
    path.write_text("\n".join([HEADER, *(",".join(f) for f in lines)]) + "\n")
    return lines


def old_text_row(run_id: int, seq: int, f: list[str], srid: int) -> str:
    """The row as the text COPY of the previous loader sent it (EWKB hex, repr floats)."""
    x, y, z = (float(f[k]) for k in (2, 3, 4))
    if srid:
        head = struct.pack("<BII", 1, 0xA0000001, srid).hex()
    else:
        head = struct.pack("<BI", 1, 0x80000001).hex()
    opt = ["\\N" if not s else repr(float(s)) for s in f[7:9]]
    return "\t".join([str(run_id), str(seq), f[1], head + struct.pack("<ddd", x, y, z).hex(),
                      repr(float(f[5])), repr(float(f[6])), *opt]) + "\n"  # fmt: skip


@pytest.mark.parametrize("srid", [0, 25832])
def test_stored_rows_are_the_parsed_values_and_the_old_text_copys(
    db: psycopg.Connection, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, srid: int
) -> None:
    monkeypatch.setattr(observations, "CHUNK_ROWS", 10)  # "long": chunks of 10, 10, 3
    monkeypatch.setattr(batches, "CHUNK_ROWS", 10)
    _, name = insert_terrain(db, prefix="bcopy", srid=srid, unit_m=1.0)
    db.commit()
    log = tmp_path / "log.csv"
    lines = write_log(log)
    result = load_jobs(db, terrain(db, name), [Job(log, RunMeta("H1"))])
    assert [r.status for r in result.runs] == ["loaded"] * 3
    ids = {r.key: r.run_id for r in result.runs}
    stored = db.execute(
        sql.SQL(
            "SELECT {} FROM iia.observation o JOIN iia.run r ON r.id = o.run_id"
            " WHERE r.terrain_id = (SELECT id FROM iia.terrain WHERE name = %s)"
            " ORDER BY o.run_id, o.seq"
        ).format(_COLUMNS),
        (name,),
    ).fetchall()
    # every value bit for bit as Python parses the file's text (-0.0 keeps its sign)
    seqs: dict[str, int] = {}
    expected = []
    for f in lines:
        seq = seqs[f[0]] = seqs.get(f[0], -1) + 1
        opt = [float(s) if s else None for s in f[7:9]]
        expected.append((ids[f[0]], seq, int(f[1]), float(f[5]), float(f[6]), *opt,
                         float(f[2]), float(f[3]), float(f[4]), srid))  # fmt: skip
    got = [row[:11] for row in stored]
    assert sorted(expected) == got
    assert all(
        struct.pack(">d", a) == struct.pack(">d", b)
        for e, g in zip(sorted(expected), got, strict=True)
        for a, b in zip(e[3:10], g[3:10], strict=True)
        if a is not None and b is not None
    )
    # the same rows as the text COPY of the previous loader stores in a table of this layout
    db.execute("CREATE TEMP TABLE old_copy (LIKE iia.observation)")
    seqs.clear()
    with db.cursor() as cur, cur.copy("COPY old_copy FROM STDIN") as copy:
        for f in lines:
            seq = seqs[f[0]] = seqs.get(f[0], -1) + 1
            copy.write(old_text_row(ids[f[0]] or 0, seq, f, srid))
    old = db.execute(
        sql.SQL("SELECT {} FROM old_copy o ORDER BY o.run_id, o.seq").format(_COLUMNS)
    ).fetchall()
    assert old == stored
    db.rollback()


def test_the_content_hash_is_the_migrations_sql_of_the_stored_rows(
    db: psycopg.Connection, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Migration 0024 recomputes the stored runs' hashes in SQL: on rows the loader stored it
    gives the loader's hash, which is the SHA-256 of the big-endian doubles (NaN = absent)."""
    monkeypatch.setattr(observations, "CHUNK_ROWS", 10)
    monkeypatch.setattr(batches, "CHUNK_ROWS", 10)
    _, name = insert_terrain(db, prefix="bhash", unit_m=1.0)
    db.commit()
    log = tmp_path / "log.csv"
    lines = write_log(log)
    result = load_jobs(db, terrain(db, name), [Job(log, RunMeta("H1"))])
    ids = [r.run_id for r in result.runs]
    query = "SELECT id, content_sha256 FROM iia.run WHERE id = ANY(%s) ORDER BY id"
    loaded = db.execute(query, (ids,)).fetchall()
    for key, (_, sha) in zip(("long", "mixed", "bare"), loaded, strict=True):
        raw = b"".join(
            struct.pack(">8d", *(float(s) if s else float("nan") for s in f[1:9]))
            for f in lines
            if f[0] == key
        )
        assert sha == hashlib.sha256(raw).hexdigest(), key
    db.execute("UPDATE iia.run SET content_sha256 = 'old-' || id WHERE id = ANY(%s)", (ids,))
    db.execute((MIGRATIONS_DIR / "0024_content_hash_binary.sql").read_text())
    assert db.execute(query, (ids,)).fetchall() == loaded
    db.rollback()
    # a re-load of the file is recognised run by run
    again = load_jobs(db, terrain(db, name), [Job(log, RunMeta("H1"))])
    assert [(r.status, r.run_id) for r in again.runs] == [("duplicate", i) for i in ids]
