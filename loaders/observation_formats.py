"""CSV and NDJSON observation logs → `Row`s, line by line (constant memory).

Layout (dissertation Table 5.1): `timestamp_ms, x, y, z, vx, vy`, optional `vz, yaw`,
an optional run key column (many runs per file) and optional run metadata columns
`category, subject, config`. NDJSON objects use the same names. Other columns are ignored.
A bad line becomes a `Row` holding a `LoadError` (file:line, field, reason).
"""

from __future__ import annotations

import csv
import functools
import math
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from typing import IO, Any

from loaders.observations import Record, Row, not_contiguous
from service.errors import LoadError
from service.jsonsafe import JsonLimits, JsonProblem, loads

REQUIRED = ("timestamp_ms", "x", "y", "z", "vx", "vy")
OPTIONAL = ("vz", "yaw")
META = ("category", "subject", "config")
#: Largest magnitude of a value (beyond it sums and squares in the metrics overflow).
MAX_ABS = 1e12
#: Largest magnitude of a time stamp in ms (about 31,700 years): differences and sums of
#: time stamps stay exact in a double and far inside a bigint.
MAX_T_MS = 10**15
#: An NDJSON line is a flat object.
LINE_LIMITS = JsonLimits(max_depth=4, max_keys=1000, max_values=10_000)
ALIASES = {"t_ms": "timestamp_ms", "timestamp": "timestamp_ms", "time_ms": "timestamp_ms"}


def _number(text: str, file: str, line: int, name: str) -> float:
    try:
        v = float(text)
    except ValueError:
        reason = "a value is required" if not text.strip() else f"not a number: {text.strip()!r}"
        raise LoadError(file, reason, line=line, field=name) from None
    if not math.isfinite(v) or abs(v) > MAX_ABS:
        raise LoadError(
            file,
            f"not a finite number within ±{MAX_ABS:g}: {text.strip()!r}",
            line=line,
            field=name,
        )
    return v


def _timestamp(text: str, file: str, line: int) -> int:
    try:
        t = int(text)
    except ValueError:
        v = _number(text, file, line, "timestamp_ms")
        if v != int(v):
            raise LoadError(
                file,
                f"not a whole number of milliseconds: {text.strip()!r}",
                line=line,
                field="timestamp_ms",
            ) from None
        t = int(v)
    return _in_range(t, file, line)


def _in_range(t: int, file: str, line: int) -> int:
    if -MAX_T_MS <= t <= MAX_T_MS:
        return t
    raise LoadError(file, f"a time stamp beyond ±{MAX_T_MS:.0e} ms: {str(t)[:40]}", line=line,
                    field="timestamp_ms")  # fmt: skip


def _line_text(raw: bytes) -> tuple[str, str | None]:
    """A line's text and why it is unusable (invalid UTF-8, a NUL character), or None."""
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        column = len(raw[: exc.start].decode("utf-8", "replace")) + 1
        why = f"not UTF-8 text (byte 0x{raw[exc.start]:02x} at column {column})"
        return raw.decode("utf-8", "replace"), why
    if "\x00" in text:
        return text, f"a NUL character at column {text.index(chr(0)) + 1}"
    return text, None


#: `Row(*fields)` without the Python-level `__new__` of a NamedTuple (once per line).
new_row: Callable[[tuple[Any, ...]], Row] = functools.partial(tuple.__new__, Row)


def _header(names: list[str], file: str, run_column: str) -> dict[str, int]:
    cols = {ALIASES.get(n.strip().lower(), n.strip().lower()): i for i, n in enumerate(names)}
    missing = [c for c in REQUIRED if c not in cols]
    if missing:
        raise LoadError(
            file,
            f"missing column(s) {', '.join(missing)}; the layout is "
            f"{', '.join(REQUIRED)} [, vz, yaw]",
            line=1,
        )
    if run_column.lower() in cols:
        cols["__run"] = cols[run_column.lower()]
    return cols


@dataclass(frozen=True)
class BlockParsing:
    """How `csv_rows` reads a CSV log in blocks (`loaders.observation_blocks`): `block_bytes`
    of whole lines at a time, parsed at array speed when the block has at least `min_lines`
    lines and passes every check of the line parser; else line by line."""

    block_bytes: int = 1 << 20
    min_lines: int = 256


#: The default: blocks of 1 MiB; a smaller file (or block) is parsed line by line, as it
#: costs less than the array parser's start.
BLOCKS = BlockParsing()


@dataclass
class CsvState:
    """A CSV log's columns and the parse position, shared by the line and the block parser:
    the line number, and the runs seen (counted for `share`, their keys for contiguity)."""

    file: str
    width: int
    cols: dict[str, int]
    share: tuple[int, int] | None
    lineno: int = 1
    group: int = -1
    prev_key: object = field(default_factory=object)
    again: bool = False
    keys: set[str | None] = field(default_factory=set)

    @property
    def irun(self) -> int | None:
        return self.cols.get("__run")

    @property
    def imeta(self) -> list[int | None]:
        return [self.cols.get(c) for c in META]


def csv_rows(
    stream: IO[bytes],
    file: str,
    *,
    run_column: str = "run",
    on_bytes: Callable[[int], None] | None = None,
    share: tuple[int, int] | None = None,
    blocks: BlockParsing | None = BLOCKS,
) -> Iterator[Row]:
    """The rows of a CSV log (header line first). A header without the layout is a LoadError.

    `share=(k, n)`: only the runs whose position in the file (0, 1, 2, … counting runs of
    consecutive lines with one key) is k modulo n; the other lines are split for their key
    only (line numbers stay those of the file). n processes with k = 0 … n-1 share a log.
    `blocks`: parse blocks of lines at once where they allow it (`Block` rows); None: line
    by line only. Both give the same samples and the same errors.
    """
    head = stream.readline()
    if not head.strip():
        raise LoadError(file, "empty file: no header line", line=1)
    try:
        names = next(csv.reader([head.decode("utf-8-sig")]))
    except UnicodeDecodeError:
        raise LoadError(file, "not UTF-8 text", line=1) from None
    except csv.Error as exc:
        raise LoadError(file, f"not a CSV header line: {exc}", line=1) from None
    st = CsvState(file, len(names), _header(names, file, run_column), share)
    if on_bytes is not None:
        on_bytes(len(head))
    if blocks is not None:
        from loaders.observation_blocks import block_rows

        yield from block_rows(st, stream, blocks, on_bytes)
    else:
        yield from line_rows(st, stream, on_bytes)


def line_rows(
    st: CsvState, lines: Iterable[bytes], on_bytes: Callable[[int], None] | None = None
) -> Iterator[Row]:
    """The rows of CSV data lines (after the header), line by line, from position `st`."""
    file = st.file
    cols = st.cols
    it, ix, iy, iz, ivx, ivy = (cols[c] for c in REQUIRED)
    ivz, iyaw = cols.get("vz"), cols.get("yaw")
    irun = st.irun
    imeta = st.imeta
    has_meta = any(i is not None for i in imeta)
    width = st.width
    share = st.share
    lineno, done = st.lineno, 0
    mine, of = share if share is not None else (0, 1)
    group, prev_key, again, keys = st.group, st.prev_key, st.again, st.keys
    big = MAX_ABS
    try:
        for raw in lines:
            lineno += 1
            done += len(raw)
            if on_bytes is not None and lineno % 8192 == 0:
                on_bytes(done)
                done = 0
            try:  # the common case inline: valid UTF-8 without NUL
                text = raw.decode("utf-8")
                unusable = None if "\x00" not in text else _line_text(raw)[1]
            except UnicodeDecodeError:
                text, unusable = _line_text(raw)
            text = text.rstrip("\r\n")
            if not text or text.isspace():
                continue
            try:
                p = next(csv.reader([text])) if '"' in text else text.split(",")
            except csv.Error as exc:
                if prev_key is not None:
                    group, prev_key = group + 1, None
                if group % of == mine:
                    yield Row(lineno, None, None, LoadError(file, f"not CSV: {exc}", line=lineno))
                continue
            key = p[irun].strip() if irun is not None and irun < len(p) else None
            if key != prev_key:
                group, prev_key = group + 1, key
                again = key in keys
                keys.add(key)
            if group % of != mine:
                continue
            if again and share is not None:  # its earlier rows went to another process
                yield Row(lineno, key, None, not_contiguous(file, key, lineno))
                again = False
                continue
            meta = None
            if has_meta:
                meta = tuple(
                    p[i].strip() or None if i is not None and i < len(p) else None for i in imeta
                )
            if unusable is not None:
                yield Row(lineno, key, meta, LoadError(file, unusable, line=lineno))  # type: ignore[arg-type]
                continue
            if len(p) != width:
                err = LoadError(file, f"expected {width} fields, found {len(p)}", line=lineno)
                yield Row(lineno, key, meta, err)  # type: ignore[arg-type]
                continue
            try:
                x, y, z, vx, vy = (
                    float(p[ix]),
                    float(p[iy]),
                    float(p[iz]),
                    float(p[ivx]),
                    float(p[ivy]),
                )
                # the checks of _number, in line (false for NaN, inf)
                ok = (-big <= x <= big and -big <= y <= big and -big <= z <= big
                      and -big <= vx <= big and -big <= vy <= big)  # fmt: skip
            except ValueError:
                ok = False
            try:
                if not ok:
                    x, y, z, vx, vy = (
                        _number(p[i], file, lineno, n)
                        for i, n in zip((ix, iy, iz, ivx, ivy), REQUIRED[1:], strict=True)
                    )
                try:
                    t = int(p[it])
                    if not -MAX_T_MS <= t <= MAX_T_MS:
                        t = _in_range(t, file, lineno)
                except ValueError:
                    t = _timestamp(p[it], file, lineno)
                vz = (
                    _number(p[ivz], file, lineno, "vz")
                    if ivz is not None and p[ivz].strip()
                    else None
                )
                yaw = (
                    _number(p[iyaw], file, lineno, "yaw")
                    if iyaw is not None and p[iyaw].strip()
                    else None
                )
            except LoadError as exc:
                yield Row(lineno, key, meta, exc)  # type: ignore[arg-type]
                continue
            yield new_row((lineno, key, meta, (t, x, y, z, vx, vy, vz, yaw)))
    finally:
        st.lineno, st.group, st.prev_key, st.again = lineno, group, prev_key, again
        if on_bytes is not None and done:
            on_bytes(done)


def _json_number(
    obj: dict[str, Any], name: str, file: str, line: int, required: bool
) -> float | None:
    v = obj.get(name)
    if v is None:
        if required:
            raise LoadError(file, "a value is required", line=line, field=name)
        return None
    if isinstance(v, bool) or not isinstance(v, int | float | str):
        raise LoadError(file, f"not a number: {v!r}", line=line, field=name)
    return _number(str(v), file, line, name)


def ndjson_rows(
    stream: IO[bytes],
    file: str,
    *,
    run_column: str = "run",
    on_bytes: Callable[[int], None] | None = None,
) -> Iterator[Row]:
    """The rows of an NDJSON log: one JSON object per line with the CSV's field names."""
    lineno = 0
    for raw in stream:
        lineno += 1
        if on_bytes is not None:
            on_bytes(len(raw))
        if not raw.strip():
            continue
        key: str | None = None
        meta: tuple[str | None, str | None, str | None] | None = None
        try:
            obj = loads(raw, LINE_LIMITS)
            if not isinstance(obj, dict):
                raise LoadError(file, "expected a JSON object", line=lineno)
            obj = {ALIASES.get(k.lower(), k.lower()): v for k, v in obj.items()}
            key = None if obj.get(run_column) is None else str(obj[run_column])
            if any(c in obj for c in META):
                meta = tuple(
                    None if obj.get(c) is None else str(obj[c])  # type: ignore[assignment]
                    for c in META
                )
            for name, value in ((run_column, key), *zip(META, meta or (), strict=False)):
                if value is not None and "\x00" in value:
                    raise LoadError(file, "a NUL character", line=lineno, field=name)
            t = obj.get("timestamp_ms")
            if isinstance(t, bool) or t is None:
                raise LoadError(
                    file,
                    "a value is required" if t is None else "not a number",
                    line=lineno,
                    field="timestamp_ms",
                )
            x, y, z, vx, vy = (
                _json_number(obj, n, file, lineno, True) or 0.0 for n in REQUIRED[1:]
            )
            rec: Record = (
                _timestamp(str(t), file, lineno),
                x,
                y,
                z,
                vx,
                vy,
                _json_number(obj, "vz", file, lineno, False),
                _json_number(obj, "yaw", file, lineno, False),
            )
        except JsonProblem as exc:
            where = f" (column {exc.column})" if exc.column is not None else ""
            reason = f"not JSON: {exc.reason}{where}" if exc.syntax else f"{exc}"
            yield Row(lineno, key, meta, LoadError(file, reason, line=lineno))
            continue
        except LoadError as exc:
            yield Row(lineno, key, meta, exc)
            continue
        yield Row(lineno, key, meta, rec)
