"""PostgreSQL's binary COPY format built from numpy columns, many rows at a time.

A binary COPY stream is a signature, then per row a 16-bit field count and per field a 32-bit
length (-1: NULL) and the value's bytes in the type's binary form (big-endian numbers; for
`geometry`, (E)WKB). Each column becomes one or two *pieces*: a fixed-width piece is an
(n, w) byte matrix (numpy), a variable one each row's bytes. `encode` lays the pieces of n
rows side by side: one matrix when every piece has a fixed width, else each row's pieces
joined in turn.
"""

from __future__ import annotations

import itertools
import struct
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

SIGNATURE = b"PGCOPY\n\xff\r\n\x00" + struct.pack(">ii", 0, 0)
TRAILER = struct.pack(">h", -1)
#: Text (`text`) element type of a binary array.
TEXT_OID = 25
#: EWKB type words: little-endian, with the Z and the SRID flag.
EWKB_POINTZ = 0x80000000 | 0x20000000 | 1
EWKB_LINESTRINGZ = 0x80000000 | 0x20000000 | 2


@dataclass(frozen=True)
class Piece:
    """Bytes of n rows: an (n, w) matrix (`data`, fixed width) or each row's own (`rows`)."""

    data: np.ndarray | None = None
    rows: Sequence[bytes] | None = None

    def row_bytes(self, n: int) -> Sequence[bytes]:
        if self.rows is not None:
            return self.rows
        assert self.data is not None
        w = self.data.shape[1]
        flat = np.ascontiguousarray(self.data).tobytes()
        return [flat[i : i + w] for i in range(0, n * w, w)]


def _matrix(rows: int, dtype: np.dtype, /, **columns: object) -> np.ndarray:
    """The (rows, itemsize) bytes of a structured array with these field values."""
    rec = np.empty(rows, dtype=dtype)
    for name, values in columns.items():
        rec[name] = values
    return rec.view(np.uint8).reshape(rows, dtype.itemsize)


def field_count(n: int, count: int) -> Piece:
    return Piece(_matrix(n, np.dtype([("c", ">i2")]), c=count))


def number(values: np.ndarray, kind: str) -> Piece:
    """A NOT NULL int4 ('>i4'), int8 ('>i8'), float8 ('>f8') or bool ('u1') column."""
    width = np.dtype(kind).itemsize
    return Piece(_matrix(len(values), np.dtype([("n", ">i4"), ("v", kind)]), n=width, v=values))


def nullable_float(values: np.ndarray) -> Piece:
    """A float8 column where NaN is NULL (fixed-width when no value or every value is NULL)."""
    null = np.isnan(values)
    if len(values) and null.all():
        return Piece(np.broadcast_to(np.frombuffer(_NULL, dtype=np.uint8), (len(values), 4)))
    mat = _matrix(len(values), np.dtype([("n", ">i4"), ("v", ">f8")]), n=8, v=values)
    if not null.any():
        return Piece(mat)
    rows = Piece(mat).row_bytes(len(values))
    return Piece(rows=[_NULL if is_null else r for r, is_null in zip(rows, null, strict=True)])


def text(values: Sequence[bytes]) -> list[Piece]:
    """A NOT NULL text column of UTF-8 values: the length words, then the bytes."""
    n = len(values)
    if n and values.count(values[0]) == n:  # one value (a default kind): a fixed width
        one = np.frombuffer(struct.pack(">i", len(values[0])) + values[0], dtype=np.uint8)
        return [Piece(np.broadcast_to(one, (n, len(one))))]
    lengths = np.fromiter(map(len, values), dtype=np.int64, count=n)
    return [Piece(_matrix(n, np.dtype([("n", ">i4")]), n=lengths)), Piece(rows=values)]


_NULL = struct.pack(">i", -1)
_EMPTY_ARRAY = struct.pack(">iiii", 12, 0, 0, TEXT_OID)


def text_array(values: Sequence[list[bytes]]) -> Piece:
    """A NOT NULL text[] column (one dimension, lower bound 1; [] is the empty array)."""
    n = len(values)
    if n == 0 or (not values[0] and values.count(values[0]) == n):
        return Piece(np.broadcast_to(np.frombuffer(_EMPTY_ARRAY, dtype=np.uint8), (n, 16)))
    parts = []
    for items in values:
        if not items:
            parts.append(_EMPTY_ARRAY)
            continue
        body = struct.pack(">iiiii", 1, 0, TEXT_OID, len(items), 1) + b"".join(
            struct.pack(">i", len(s)) + s for s in items
        )
        parts.append(struct.pack(">i", len(body)) + body)
    return Piece(rows=parts)


def point_z(x: np.ndarray, y: np.ndarray, z: np.ndarray, srid: int) -> Piece:
    """geometry(PointZ) as EWKB."""
    dtype = np.dtype([("n", ">i4"), ("o", "u1"), ("t", "<u4"), ("s", "<u4"),
                      ("x", "<f8"), ("y", "<f8"), ("z", "<f8")])  # fmt: skip
    return Piece(_matrix(len(x), dtype, n=dtype.itemsize - 4, o=1, t=EWKB_POINTZ, s=srid,
                         x=x, y=y, z=z))  # fmt: skip


def line_z(a: tuple[np.ndarray, ...], b: tuple[np.ndarray, ...], srid: int) -> Piece:
    """geometry(LineStringZ) a → b as EWKB (a, b: x, y, z arrays)."""
    dtype = np.dtype([("n", ">i4"), ("o", "u1"), ("t", "<u4"), ("s", "<u4"), ("k", "<u4"),
                      ("x0", "<f8"), ("y0", "<f8"), ("z0", "<f8"),
                      ("x1", "<f8"), ("y1", "<f8"), ("z1", "<f8")])  # fmt: skip
    return Piece(_matrix(len(a[0]), dtype, n=dtype.itemsize - 4, o=1, t=EWKB_LINESTRINGZ, s=srid,
                         k=2, x0=a[0], y0=a[1], z0=a[2], x1=b[0], y1=b[1], z1=b[2]))  # fmt: skip


def encode(n: int, pieces: Sequence[Piece]) -> bytes:
    """The binary COPY rows (no signature, no trailer) of n rows made of `pieces`."""
    merged: list[Piece] = []
    for p in pieces:  # neighbouring fixed pieces as one
        last = merged[-1].data if merged else None
        if p.data is not None and last is not None:
            merged[-1] = Piece(np.hstack([last, p.data]))
        else:
            merged.append(p)
    if len(merged) == 1 and merged[0].data is not None:
        return np.ascontiguousarray(merged[0].data).tobytes()
    # Variable widths: each row's pieces in turn, joined at C speed (bytes slices, no copy
    # per byte in Python).
    rows = zip(*(p.row_bytes(n) for p in merged), strict=True)
    return b"".join(itertools.chain.from_iterable(rows))
