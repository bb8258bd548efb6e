"""A run's validated samples as one numpy array: its binary COPY rows and its content hash.

`samples(records)` turns parsed records (`loaders.observations.Record`) into an (n, 8)
float64 array of the columns t_ms, x, y, z, vx, vy, vz, yaw, NaN where vz or yaw is absent
(a parsed value is never NaN: the parsers reject it). Time stamps are exact in a double
(|t_ms| <= 10^15 < 2^53).

- `copy_rows(run_ids, arrays, srid)`: the rows of whole runs in PostgreSQL's binary COPY
  format (`loaders.pg_binary`), so the server stores the doubles and the EWKB point as sent,
  without parsing text; `copy_chunk` for a chunk of a long run.
- `hash_bytes(a)`: the canonical bytes of the content hash (`iia.run.content_sha256`):
  per sample the 8 values as big-endian IEEE doubles, NaN for an absent vz or yaw; the
  SHA-256 of a run is that of its samples' bytes in time order. Migration 0024 computes the
  same bytes in SQL for runs stored before (`float8send`), and a test compares the two.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import psycopg

from loaders import pg_binary as pb

#: The table's columns in the order of `copy_rows`.
COPY = "COPY iia.observation (run_id, seq, t_ms, geom, vx, vy, vz, yaw) FROM STDIN (FORMAT BINARY)"


def samples(records: Sequence[Sequence[float | None]]) -> np.ndarray:
    """The (n, 8) float64 array of parsed records (None → NaN)."""
    return np.array(records, dtype=np.float64).reshape(-1, 8)


def hash_bytes(a: np.ndarray) -> bytes:
    """The canonical bytes of samples `a` for the content hash (module docstring)."""
    return np.ascontiguousarray(a, dtype=">f8").tobytes()


def copy_rows(run_ids: Sequence[int], arrays: Sequence[np.ndarray], srid: int) -> bytes:
    """The binary COPY rows (no signature or trailer) of whole runs: samples `arrays[i]` of
    run `run_ids[i]`, numbered from 0; encoded together (numpy's cost per call is paid once)."""
    return copy_chunk(run_ids, arrays, [0] * len(arrays), srid)


def copy_chunk(
    run_ids: Sequence[int], arrays: Sequence[np.ndarray], seq0: Sequence[int], srid: int
) -> bytes:
    """Like `copy_rows`, the samples of run i numbered from `seq0[i]` (a long run's chunk)."""
    lengths = np.array([len(a) for a in arrays], dtype=np.int64)
    n = int(lengths.sum())
    a = np.concatenate(arrays) if len(arrays) != 1 else arrays[0]
    starts = np.cumsum(lengths) - lengths
    seq = np.arange(n, dtype=np.int64) + np.repeat(
        np.asarray(seq0, dtype=np.int64) - starts, lengths
    )
    return pb.encode(
        n,
        [
            pb.field_count(n, 8),
            pb.number(np.repeat(np.asarray(run_ids, dtype=np.int64), lengths), ">i8"),
            pb.number(seq.astype(np.int32), ">i4"),
            pb.number(a[:, 0].astype(np.int64), ">i8"),
            pb.point_z(a[:, 1], a[:, 2], a[:, 3], srid),
            pb.number(a[:, 4], ">f8"),
            pb.number(a[:, 5], ">f8"),
            pb.nullable_float(a[:, 6]),
            pb.nullable_float(a[:, 7]),
        ],
    )


def copy_body(conn: psycopg.Connection, body: bytes) -> None:
    """COPY the rows of `copy_rows` or `copy_chunk` in one statement."""
    with conn.cursor() as cur, cur.copy(COPY) as copy:
        copy.write(pb.SIGNATURE)
        copy.write(body)
        copy.write(pb.TRAILER)
