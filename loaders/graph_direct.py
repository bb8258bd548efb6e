"""CSV navgraphs COPYed straight into `iia.navpoint` and `iia.reachspec` (binary COPY), the
ids, lengths and EWKB geometries computed in the client; no staging table, no INSERT … SELECT.

The client checks every rule of the staging path (`loaders.graph`) on the parsed columns
(numpy): required values, the number syntax, ranges, id lengths, duplicate and unknown ids.
It vouches only for input it parses exactly as PostgreSQL's CSV COPY would: no quotes, no
backslash, no NUL, no carriage return but in `\\r\\n` line ends, UTF-8, the same number of
fields on every line, plain decimal numbers. Anything else (and any rule broken) raises `NotCertain` inside a savepoint
that rolls back whatever was written, and the caller loads the files through the staging
path, which names the bad line and field as before (docs/navgraph-format.md). So both paths
store the same rows, and an error stores nothing.

The ids of each table are reserved from its sequence as one range (`_reserve`) and given in
file order, as the staging path's sequence draws give them.
"""

from __future__ import annotations

import io
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import psycopg
from psycopg import sql
from psycopg.copy import QueuedLibpqWriter

from loaders import pg_binary as pgb
from loaders.bulk import CHUNK, LoadReport
from loaders.graph import FLAG_SEPARATOR, load_table
from service.errors import LoadError

#: Lines parsed, encoded and written per COPY message batch.
BLOCK = 8 * CHUNK
_NUMBER_CHARS = b"0123456789.+-eE"
_TRUE = {b"t", b"true", b"1", b"y", b"yes", b"on"}
_FALSE = {b"f", b"false", b"0", b"n", b"no", b"off"}
_MAX_ABS = 1e10


class NotCertain(Exception):
    """The client cannot vouch for the input: the staging path must decide."""


def _blocks(stream: io.BufferedReader) -> Iterator[bytes]:
    """The rest of `stream` in blocks of whole lines, `\r\n` line ends made `\n` (COPY takes
    the first line's end for the whole file: a file that mixes them is not certain)."""
    crlf: bool | None = None
    while chunk := stream.read(BLOCK):
        if not chunk.endswith(b"\n"):
            chunk += stream.readline()
        lines, returns = chunk.count(b"\n"), chunk.count(b"\r")
        if returns and (returns != lines or chunk.count(b"\r\n") != lines or crlf is False):
            raise NotCertain("carriage returns other than in \\r\\n line ends")
        if returns:
            crlf = True
            chunk = chunk.replace(b"\r\n", b"\n")
        elif crlf and lines:
            raise NotCertain("\\r\\n and \\n line ends mixed")
        else:
            crlf = False if lines else crlf
        yield chunk


def _fields(block: bytes, k: int) -> list[list[bytes]]:
    """The k columns of a block of CSV lines without quotes (each line exactly k fields)."""
    if b'"' in block or b"\\" in block or b"\r" in block or b"\x00" in block:
        raise NotCertain("quoting, escapes or control characters")
    if not block.endswith(b"\n"):
        block += b"\n"
    try:
        block.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise NotCertain("not UTF-8") from exc
    arr = np.frombuffer(block, dtype=np.uint8)
    ends = np.flatnonzero((arr == 44) | (arr == 10))
    newline = arr[ends] == 10  # the line ends must be every k-th separator, and only those
    if len(ends) % k or not newline[k - 1 :: k].all() or newline.sum() != len(ends) // k:
        raise NotCertain("a line with another number of fields")
    fields = block.replace(b"\n", b",").split(b",")
    fields.pop()  # after the last line's comma
    return [fields[j::k] for j in range(k)]


def _floats(col: list[bytes], required: bool) -> np.ndarray:
    """Plain decimal numbers as PostgreSQL's float8 input reads them; NaN where empty (NULL)."""
    joined = b"".join(col)
    if joined.translate(None, _NUMBER_CHARS):
        raise NotCertain("not a plain decimal number")
    s = np.array(col, dtype="S")
    empty = s == b""
    if required and empty.any():
        raise NotCertain("a required number is missing")
    try:
        values = np.where(empty, b"nan", s).astype(np.float64)
    except ValueError as exc:
        raise NotCertain("a malformed number") from exc
    if b"e" in joined or b"E" in joined:  # an underflow to 0 is an error in PostgreSQL
        for i in np.flatnonzero((values == 0) & ~empty):
            if col[i].lower().split(b"e")[0].strip(b"+-0."):
                raise NotCertain("a number underflows")
    if (~empty & ~np.isfinite(values)).any():
        raise NotCertain("a number overflows")
    return values


def _texts(col: list[bytes], limit: int, required: bool) -> None:
    lengths = np.fromiter(map(len, col), dtype=np.int64, count=len(col))
    if required and (lengths == 0).any():
        raise NotCertain("a required value is missing")
    for i in np.flatnonzero(lengths > limit):  # bytes > characters: count those characters
        if len(col[i].decode("utf-8")) > limit:
            raise NotCertain("a value is too long")


def _flag_lists(col: list[bytes] | None, n: int) -> list[list[bytes]]:
    if col is None or not any(col):
        return [[]] * n
    return [v.split(FLAG_SEPARATOR.encode()) if v else [] for v in col]


class _Navpoints:
    """What the reachspecs need of the navpoints: row by ext_id, positions."""

    def __init__(self) -> None:
        self.row: dict[bytes, int] = {}
        self.x: list[np.ndarray] = []
        self.y: list[np.ndarray] = []
        self.z: list[np.ndarray] = []

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return np.concatenate(self.x), np.concatenate(self.y), np.concatenate(self.z)


def _navpoint_rows(
    cols: dict[str, list[bytes]], first: int, ids: np.ndarray, tid: int, srid: int, seen: _Navpoints
) -> bytes:
    ext = cols["ext_id"]
    n = len(ext)
    _texts(ext, 500, True)
    seen.row.update(zip(ext, range(first, first + n), strict=True))
    if len(seen.row) != first + n:
        raise NotCertain("a duplicate navpoint id")
    x, y = _floats(cols["x"], True), _floats(cols["y"], True)
    z = _floats(cols["z"], False) if "z" in cols else np.full(n, np.nan)
    z0 = np.where(np.isnan(z), 0.0, z)
    if (
        (np.abs(x) > _MAX_ABS).any()
        or (np.abs(y) > _MAX_ABS).any()
        or (np.abs(z0) > _MAX_ABS).any()
    ):
        raise NotCertain("a coordinate out of range")
    kind = cols.get("kind")
    if kind is not None:
        _texts(kind, 100, False)
        kind = [v or b"pathnode" for v in kind]
    seen.x.append(x)
    seen.y.append(y)
    seen.z.append(z0)
    pieces = [
        pgb.field_count(n, 6),
        pgb.number(ids[first : first + n], ">i8"),
        pgb.number(np.full(n, tid), ">i4"),
        *pgb.text(kind if kind is not None else [b"pathnode"] * n),
        pgb.text_array(_flag_lists(cols.get("flags"), n)),
        pgb.point_z(x, y, z0, srid),
        *pgb.text(ext),  # last: the fixed-width fields before it are one piece
    ]
    return pgb.encode(n, pieces)


def _bools(col: list[bytes]) -> np.ndarray:
    """PostgreSQL's boolean input (its common spellings); empty is NULL, read as false."""
    s = np.char.lower(np.array(col, dtype="S"))
    true = np.isin(s, list(_TRUE))
    if not (true | np.isin(s, list(_FALSE)) | (s == b"")).all():
        raise NotCertain("not a boolean")
    return true


def _reachspec_rows(
    cols: dict[str, list[bytes]], nav: tuple[np.ndarray, ...], ids: np.ndarray,
    own_ids: np.ndarray, row: dict[bytes, int], tid: int, srid: int,
) -> bytes:  # fmt: skip
    src_ext, dst_ext = cols["from_id"], cols["to_id"]
    n = len(src_ext)
    try:
        a = np.fromiter(map(row.__getitem__, src_ext), dtype=np.int64, count=n)
        b = np.fromiter(map(row.__getitem__, dst_ext), dtype=np.int64, count=n)
    except KeyError as exc:
        raise NotCertain("an unknown navpoint") from exc
    if (a == b).any():
        raise NotCertain("a reachspec joins a navpoint to itself")
    x, y, z = nav
    pa, pb = (x[a], y[a], z[a]), (x[b], y[b], z[b])
    given = _floats(cols["length"], False) if "length" in cols else np.full(n, np.nan)
    cost = _floats(cols["cost_factor"], False) if "cost_factor" in cols else np.full(n, np.nan)
    radius = (
        _floats(cols["collision_radius"], False) if "collision_radius" in cols
        else np.full(n, np.nan)
    )  # fmt: skip
    if (given < 0).any() or (cost < 1).any() or (radius < 0).any():
        raise NotCertain("a number out of range")
    dx, dy, dz = pb[0] - pa[0], pb[1] - pa[1], pb[2] - pa[2]
    length = np.where(np.isnan(given), np.sqrt(dx * dx + dy * dy + dz * dz), given)
    one_way = _bools(cols["one_way"]) if "one_way" in cols else np.zeros(n, dtype=bool)
    pieces = [
        pgb.field_count(n, 10),
        pgb.number(own_ids[:n], ">i8"),
        pgb.number(np.full(n, tid), ">i4"),
        pgb.number(ids[a], ">i8"),
        pgb.number(ids[b], ">i8"),
        pgb.number(length, ">f8"),
        pgb.number(np.where(np.isnan(cost), 1.0, cost), ">f8"),
        pgb.nullable_float(radius),
        pgb.text_array(_flag_lists(cols.get("flags"), n)),
        pgb.number((~one_way).astype(np.uint8), "u1"),
        pgb.line_z(pa, pb, srid),
    ]
    return pgb.encode(n, pieces)


#: The columns of the binary rows this module streams, in their order.
_COPY_COLUMNS = {
    "navpoint": ("id", "terrain_id", "kind", "flags", "geom", "ext_id"),
    "reachspec": (
        "id", "terrain_id", "source", "target", "length", "cost_factor", "collision_radius",
        "flags", "two_way", "geom",
    ),
}  # fmt: skip


def copy_statement(
    kind: str, table: sql.Identifier | None = None, *, freeze: bool = False
) -> sql.Composed:
    """The COPY of this module's `kind` rows ("navpoint" or "reachspec") into `table`
    (default `iia.<kind>`); `freeze` for a table created in the same transaction."""
    return sql.SQL("COPY {} ({}) FROM STDIN (FORMAT binary{})").format(
        table or sql.Identifier("iia", kind),
        sql.SQL(", ").join(map(sql.Identifier, _COPY_COLUMNS[kind])),
        sql.SQL(", FREEZE" if freeze else ""),
    )


def _reserve(conn: psycopg.Connection, table: str, n: int) -> np.ndarray:
    """n consecutive ids of `table`'s sequence, in one statement. The table is locked against
    other writers (SHARE ROW EXCLUSIVE, until commit; readers go on) first: an INSERT takes
    its lock before it draws from the sequence, so no other row can draw an id in the range."""
    conn.execute(sql.SQL("LOCK TABLE {} IN SHARE ROW EXCLUSIVE MODE").format(sql.SQL(table)))
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    row = conn.execute(
        "SELECT setval(s, nextval(s) + %(n)s - 1) - %(n)s + 1"
        " FROM pg_get_serial_sequence(%(t)s, 'id') AS s",
        {"n": n, "t": table},
    ).fetchone()
    assert row is not None
    return int(row[0]) + np.arange(n, dtype=np.int64)


def _copy(conn: psycopg.Connection, statement: sql.Composed, blocks: Iterator[bytes]) -> int:
    with conn.cursor() as cur:
        # a thread sends the data while the next block is parsed and encoded
        with cur.copy(statement, writer=QueuedLibpqWriter(cur)) as copy:
            copy.write(pgb.SIGNATURE)
            for data in blocks:
                copy.write(data)
            copy.write(pgb.TRAILER)
        return cur.rowcount


def _lines(path: Path, header_len: int) -> int:
    """Lines after the header (a last one without its newline counts)."""
    count, last = 0, b"\n"
    with open(path, "rb") as f:
        f.seek(header_len)
        while chunk := f.read(BLOCK):
            count, last = count + chunk.count(b"\n"), chunk[-1:]
    return count + (last != b"\n")


Header = Callable[[io.BufferedReader], list[str]]


def load_csv_direct(
    conn: psycopg.Connection,
    terrain_id: int,
    srid: int,
    files: tuple[Path, Path],
    headers: tuple[Header, Header],
    report: LoadReport,
) -> bool:
    """Load a CSV navgraph straight into the graph tables; False (nothing written) when the
    input needs the staging path. `headers` read each file's header line and return its
    staging column names (a LoadError there also sends the input to the staging path)."""
    if conn.info.encoding != "utf-8" or not all(p.is_file() for p in files):
        return False
    try:
        with conn.transaction():
            _load(conn, terrain_id, srid, files, headers, report)
    except (NotCertain, LoadError):
        for phase in ("insert_navpoints", "insert_reachspecs"):
            report.seconds.pop(phase, None)
        report.counts.clear()
        return False
    return True


def _load(
    conn: psycopg.Connection,
    tid: int,
    srid: int,
    files: tuple[Path, Path],
    headers: tuple[Header, Header],
    report: LoadReport,
) -> None:
    nav_path, reach_path = files
    seen = _Navpoints()
    conn.execute("SET LOCAL work_mem = '256MB'")  # the foreign keys' validating joins
    with open(nav_path, "rb") as stream:
        nav_cols = headers[0](stream)
        n = _lines(nav_path, stream.tell())
        if n == 0:
            raise NotCertain("no navpoints")
        ids = _reserve(conn, "iia.navpoint", n)

        def navpoints() -> int:
            done = 0

            def blocks() -> Iterator[bytes]:
                nonlocal done
                for block in _blocks(stream):
                    cols = dict(zip(nav_cols, _fields(block, len(nav_cols)), strict=True))
                    yield _navpoint_rows(cols, done, ids, tid, srid, seen)
                    done += len(cols["ext_id"])

            return _copy(conn, copy_statement("navpoint"), blocks())

        load_table(conn, tid, "navpoints", n, navpoints, report)
    nav = seen.arrays()
    with open(reach_path, "rb") as stream:
        reach_cols = headers[1](stream)
        m = _lines(reach_path, stream.tell())
        reach_ids = _reserve(conn, "iia.reachspec", m)

        def reachspecs() -> int:
            done = 0

            def blocks() -> Iterator[bytes]:
                nonlocal done
                for block in _blocks(stream):
                    cols = dict(zip(reach_cols, _fields(block, len(reach_cols)), strict=True))
                    rows = _reachspec_rows(cols, nav, ids, reach_ids[done:], seen.row, tid, srid)
                    done += len(cols["from_id"])
                    yield rows

            return _copy(conn, copy_statement("reachspec"), blocks())

        load_table(conn, tid, "reachspecs", m, reachspecs, report)
