"""A CSV observation log parsed in blocks of lines at array speed, with the line parser's
results exactly.

`block_rows` reads the data lines in blocks of whole lines (constant memory) and parses a
block with pandas' C reader (its float parser rounds correctly, as Python's `float` does)
into one `Block` per run segment: the (n, 8) sample array RunWriter hashes and COPYs. A
block is parsed this way only when it can be proved to hold nothing the line parser
(`loaders.observation_formats.line_rows`) treats specially; otherwise that block goes to the
line parser, so every error keeps its file, line, field and wording. A block is *plain* when:

- it has at least `min_lines` lines, is valid UTF-8, and holds no byte below 0x20 but the
  line feed (a carriage return only as CRLF), no DEL, no `"` (quoting), no byte order mark;
- every line has exactly the header's number of fields (so no line is empty);
- every number field begins with a digit, a sign or a point (an optional one may be empty):
  no spaces, and no letters (pandas reads `true` and `false` as 1 and 0);
- every time stamp parses as a whole number (pandas: as an integer, or a float with an
  integral value, as the line parser accepts) within ±MAX_T_MS, every x, y, z, vx, vy as a
  finite number within ±MAX_ABS, and every vz, yaw likewise or as an empty field (absent);
  anything pandas rejects (`1_0`, non-ASCII digits, `nan`…) falls back, and every string
  pandas accepts as a number Python's `float` accepts with the same value;
- the run key that starts each segment is its own `strip()` and at most MAX_KEY_BYTES long
  (so consecutive lines are of one run exactly when their key fields are the same bytes).

With `share` (`--jobs`), only the lines of the process's own run segments go to pandas; the
others are split for their key only, as the line parser does. Time order and the smallest magnitude (MIN_ABS) are checked by RunWriter on the arrays, as
for parsed lines. Metadata are the segment's first line's, stripped as the line parser does.
"""

from __future__ import annotations

import csv
import io
import itertools
import warnings
from collections.abc import Callable, Iterator
from typing import IO, Any, NamedTuple

import numpy as np

from loaders.observation_formats import (
    MAX_ABS,
    MAX_T_MS,
    REQUIRED,
    BlockParsing,
    CsvState,
    line_rows,
)
from loaders.observations import Block, Row, not_contiguous

#: Bytes allowed in a plain block: printable ASCII but `"` and DEL, the line feed, and every
#: byte of a multi-byte UTF-8 sequence (validity checked apart).
_ALLOWED = bytes([10, *(b for b in range(0x20, 0x7F) if b != ord('"')), *range(0x80, 0x100)])
_BOM = b"\xef\xbb\xbf"


def block_rows(
    st: CsvState,
    stream: IO[bytes],
    blocks: BlockParsing,
    on_bytes: Callable[[int], None] | None = None,
) -> Iterator[Row]:
    """The rows of the data lines of `stream` (after its header), block by block."""
    if not _plain_columns(st):
        yield from line_rows(st, stream, on_bytes)
        return
    rest = b""
    while True:
        chunk = stream.read(blocks.block_bytes)
        if not chunk:
            if rest:  # a last line without a line feed
                yield from line_rows(st, [rest], on_bytes)
            return
        buf = rest + chunk if rest else chunk
        cut = buf.rfind(b"\n") + 1
        if cut == 0:
            rest = buf
            continue
        block, rest = buf[:cut], buf[cut:]
        if on_bytes is not None:
            on_bytes(len(block))
        fast = _parse(st, block) if block.count(b"\n") >= blocks.min_lines else None
        if fast is None:
            yield from line_rows(st, io.BytesIO(block))
        else:
            yield from _segments(st, fast)


def _plain_columns(st: CsvState) -> bool:
    """Whether the columns the parser reads are distinct (a run or metadata column that is
    also a sample column is left to the line parser)."""
    used = [st.cols[c] for c in REQUIRED] + [
        i for i in (st.cols.get("vz"), st.cols.get("yaw"), st.irun, *st.imeta) if i is not None
    ]
    return len(used) == len(set(used))


def _plain_bytes(block: bytes) -> bytes | None:
    """`block` with CRLF as LF when its bytes pass the block-level checks, else None."""
    if b"\r" in block:
        if block.count(b"\r") != block.count(b"\r\n"):
            return None
        block = block.replace(b"\r\n", b"\n")
    if block.translate(None, _ALLOWED):
        return None
    if not block.isascii():
        if _BOM in block:
            return None
        try:
            block.decode("utf-8")
        except UnicodeDecodeError:
            return None
    return block


class _Fields:
    """Where the fields of a block's lines lie (byte offsets), made only when every line has
    `width` fields (an empty line has one)."""

    def __init__(self, arr: np.ndarray, nl: np.ndarray, commas: np.ndarray, width: int) -> None:
        self.arr, self.nl, self.width = arr, nl, width
        self.line_start = np.empty(len(nl), dtype=np.int64)
        self.line_start[0] = 0
        self.line_start[1:] = nl[:-1] + 1
        self.commas = commas.reshape(len(nl), width - 1)

    @classmethod
    def of(cls, block: bytes, width: int) -> _Fields | None:
        arr = np.frombuffer(block, dtype=np.uint8)
        nl = np.flatnonzero(arr == 10)
        commas = np.flatnonzero(arr == 44)
        if width < 2 or not len(nl) or len(commas) != len(nl) * (width - 1):
            return None
        f = cls(arr, nl, commas, width)
        if (f.commas[:, 0] < f.line_start).any() or (f.commas[:, -1] > nl).any():
            return None
        return f

    def start(self, j: int) -> np.ndarray:
        return self.line_start if j == 0 else self.commas[:, j - 1] + 1

    def end(self, j: int) -> np.ndarray:
        return self.nl if j == self.width - 1 else self.commas[:, j]

    def first_bytes_in(self, j: int, allowed: np.ndarray) -> bool:
        """Whether the first byte of field j (the separator after it when empty) of every
        line is one that `allowed` (a 256-entry table) allows."""
        return bool(allowed[self.arr[self.start(j)]].all())


def _table(chars: bytes) -> np.ndarray:
    t = np.zeros(256, dtype=bool)
    t[list(chars)] = True
    return t


#: How a number the block parser reads may begin: a digit, a sign or a point. Not a space,
#: a letter (pandas reads `true` and `false` as 1 and 0), nor anything else.
_NUMBER_START = _table(b"0123456789+-.")
#: The same, or the separator after an empty field (an absent vz or yaw).
_OPTIONAL_START = _table(b"0123456789+-.,\n")


def _read(block: bytes, st: CsvState) -> Any:
    """The block's number columns by pandas' C reader (a DataFrame), or None if it refuses."""
    import pandas as pd

    cols = st.cols
    optional = [cols[c] for c in ("vz", "yaw") if c in cols]
    dtype: dict[int, Any] = {cols["timestamp_ms"]: np.int64}
    dtype.update({cols[c]: np.float64 for c in REQUIRED[1:]})
    dtype.update({i: np.float64 for i in optional})
    try:
        with warnings.catch_warnings():  # pandas warns of what it then refuses
            warnings.simplefilter("ignore")
            return pd.read_csv(
                io.BytesIO(block),
                header=None,
                names=list(range(st.width)),
                usecols=sorted(dtype),
                dtype=dtype,
                engine="c",
                quoting=csv.QUOTE_NONE,
                skip_blank_lines=False,
                keep_default_na=False,
                na_filter=bool(optional),
                na_values={i: [""] for i in optional},
            )
    except Exception:  # any refusal: the line parser says why, or parses what pandas does not
        return None


#: Longest run key compared in a block (byte by byte, in one array); a block with a longer
#: one goes to the line parser.
MAX_KEY_BYTES = 64


def _key_segments(plain: bytes, fields: _Fields, j: int) -> tuple[list[int], list[str]] | None:
    """Where the block's run segments begin (and its end) and their keys: consecutive lines
    whose key fields (column j) are the same bytes. None when a key is longer than
    MAX_KEY_BYTES or is not its own `strip()` (the line parser's key)."""
    s, e = fields.start(j), fields.end(j)
    length = e - s
    k = int(length.max())
    if k > MAX_KEY_BYTES:
        return None
    change = length[1:] != length[:-1]
    if k:
        idx = np.minimum(s[:, None] + np.arange(k), len(fields.arr) - 1)
        key_bytes = fields.arr[idx]
        key_bytes[np.arange(k) >= length[:, None]] = 0  # no NUL in a plain block
        change |= (key_bytes[1:] != key_bytes[:-1]).any(axis=1)
    bounds = [0, *(np.flatnonzero(change) + 1).tolist(), len(length)]
    keys = [plain[s[i] : e[i]].decode() for i in bounds[:-1]]
    if any(key != key.strip() for key in keys):
        return None
    return bounds, keys


def _mine(st: CsvState, keys: list[str | None]) -> list[bool]:
    """Which run segments (their keys in order) are this process's share, counted as
    `_segments` counts them."""
    if st.share is None:
        return [True] * len(keys)
    k, of = st.share
    group, prev = st.group, st.prev_key
    out = []
    for key in keys:
        if key != prev:
            group, prev = group + 1, key
        out.append(group % of == k)
    return out


def _samples(st: CsvState, sub: bytes, fields: _Fields, rows: np.ndarray) -> np.ndarray | None:
    """The (n, 8) samples of the lines `rows` of the block (`sub`: those lines' bytes), or
    None when a value is one the fast path leaves to the line parser."""
    df = _read(sub, st)
    n = len(rows)
    if df is None or len(df) != n:
        return None
    cols = st.cols
    t = df[cols["timestamp_ms"]].to_numpy()
    if t.dtype != np.int64 or not ((t >= -MAX_T_MS) & (t <= MAX_T_MS)).all():
        return None
    a = np.empty((n, 8), dtype=np.float64)
    a[:, 0] = t
    for j, c in enumerate(REQUIRED[1:], start=1):
        a[:, j] = df[cols[c]].to_numpy(dtype=np.float64)
    if not (np.abs(a[:, 1:6]) <= MAX_ABS).all():  # false for NaN and inf
        return None
    for j, c in ((6, "vz"), (7, "yaw")):
        if c not in cols:
            a[:, j] = np.nan
            continue
        v = df[cols[c]].to_numpy(dtype=np.float64)
        absent = np.isnan(v)
        if absent.any():
            i, r = cols[c], rows[absent]
            if (fields.end(i)[r] != fields.start(i)[r]).any():  # NaN from text, not empty
                return None
        if not (np.abs(v[~absent]) <= MAX_ABS).all():
            return None
        a[:, j] = v
        a[absent, j] = np.nan  # the NaN of an absent value in `oc.samples`
    return a


def _parse(st: CsvState, block: bytes) -> _Parsed | None:
    """A plain block parsed (only the lines of this process's share), or None when it is
    not plain (module docstring)."""
    plain = _plain_bytes(block)
    if plain is None:
        return None
    fields = _Fields.of(plain, st.width)
    if fields is None:
        return None
    cols = st.cols
    optional = [cols[c] for c in ("vz", "yaw") if c in cols]
    if not all(fields.first_bytes_in(cols[c], _NUMBER_START) for c in REQUIRED) or not all(
        fields.first_bytes_in(i, _OPTIONAL_START) for i in optional
    ):
        return None
    n = len(fields.nl)
    keys: list[str | None] = [None]
    bounds = [0, n]
    if st.irun is not None:
        found = _key_segments(plain, fields, st.irun)
        if found is None:
            return None
        bounds, keys = found[0], list(found[1])
    segments = zip(itertools.pairwise(bounds), _mine(st, keys), strict=True)
    spans = [(s, e) for (s, e), m in segments if m]
    a = np.empty((0, 8))
    if spans:
        if len(spans) == len(keys):
            sub, rows = plain, np.arange(n)
        else:
            starts, ends = fields.line_start, fields.nl
            sub = b"".join(plain[starts[s] : ends[e - 1] + 1] for s, e in spans)
            rows = np.concatenate([np.arange(s, e) for s, e in spans])
        got = _samples(st, sub, fields, rows)
        if got is None:
            return None
        a = got
    return _Parsed(a, keys, bounds, plain, fields)


class _Parsed(NamedTuple):
    """A plain block: the samples of its lines in this process's share, the keys of its
    run segments (None: no run column), where they begin (and its end), and its fields."""

    samples: np.ndarray
    keys: list[str | None]
    bounds: list[int]
    plain: bytes
    fields: _Fields

    def meta(self, st: CsvState, line: int) -> tuple[str | None, ...] | None:
        """The metadata of line `line` of the block, as the line parser reads them."""
        if all(i is None for i in st.imeta):
            return None
        f, plain = self.fields, self.plain
        return tuple(
            None if i is None else plain[f.start(i)[line] : f.end(i)[line]].decode().strip() or None
            for i in st.imeta
        )


def _segments(st: CsvState, p: _Parsed) -> Iterator[Row]:
    """The `Block` rows of a parsed block: one per run segment of this process's share, with
    the line parser's run counting for `share` and its error for a key that comes back in
    another process."""
    n = p.bounds[-1]
    lines = np.arange(st.lineno + 1, st.lineno + 1 + n, dtype=np.int64)
    st.lineno += n
    share = st.share
    mine, of = share if share is not None else (0, 1)
    offset = 0
    for key, (s, e) in zip(p.keys, itertools.pairwise(p.bounds), strict=True):
        if key != st.prev_key:
            st.group, st.prev_key = st.group + 1, key
            st.again = key in st.keys
            st.keys.add(key)
        if st.group % of != mine:
            continue
        a = p.samples[offset : offset + e - s]
        offset += e - s
        if st.again and share is not None:  # its earlier rows went to another process
            line = int(lines[s])
            yield Row(line, key, None, not_contiguous(st.file, key, line))
            st.again = False
            s, a = s + 1, a[1:]
            if s == e:
                continue
        meta = p.meta(st, s)
        yield Row(int(lines[s]), key, meta, Block(a, lines[s:e]))  # type: ignore[arg-type]
