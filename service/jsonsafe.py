"""Untrusted JSON within limits: one parser for request bodies, loaders and stored documents.

`loads` is `json.loads` with the holes of the standard parser closed: numbers that are not
doubles (`NaN`, `Infinity`, `1e999`) or are longer than `max_number_chars` (Python would
spend quadratic time on a 100,000-digit integer), nesting past Python's recursion limit,
and invalid UTF-8 become a `JsonProblem` with the line and column. `check` walks a parsed
value without recursion and finds what is nested deeper, holds more keys or values, or
holds text PostgreSQL cannot store (a lone surrogate) than `JsonLimits` allow, with the
path of the offending value. Both raise `JsonProblem`; the callers turn it into their own
error (HTTP 400/422, a loader's `LoadError`).
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class JsonLimits:
    """Bounds on a JSON document (the defaults are those of request bodies)."""

    max_depth: int = 32
    max_keys: int = 1000  # keys of one object
    max_values: int = 100_000  # values in the whole document
    max_number_chars: int = 100


class JsonProblem(ValueError):
    """Why a JSON text or value is refused; `line`/`column` (1-based) or `path` say where."""

    def __init__(
        self,
        reason: str,
        *,
        line: int | None = None,
        column: int | None = None,
        path: str | None = None,
        syntax: bool = False,
    ) -> None:
        super().__init__(reason)
        self.reason = reason
        self.line = line
        self.column = column
        self.path = path
        self.syntax = syntax  # the text is not JSON (as opposed to JSON beyond the limits)

    def where(self) -> str:
        """`line 3, column 7`, `at params.fit`, or empty."""
        if self.line is not None:
            return f"line {self.line}, column {self.column}"
        return f"at {self.path}" if self.path else ""

    def __str__(self) -> str:
        where = self.where()
        return f"{where}: {self.reason}" if where else self.reason


class _BadNumber(ValueError):
    def __init__(self, text: str, reason: str) -> None:
        super().__init__(reason)
        self.text = text
        self.reason = reason


def line_column(text: str, pos: int) -> tuple[int, int]:
    """1-based line and column of character offset `pos` of `text`."""
    line = text.count("\n", 0, pos) + 1
    return line, pos - (text.rfind("\n", 0, pos) + 1) + 1


def decode_utf8(data: bytes) -> str:
    """`data` as text; invalid UTF-8 is a JsonProblem naming its line, column and byte."""
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        good = data[: exc.start].decode("utf-8-sig", "replace")
        line, column = line_column(good, len(good))
        raise JsonProblem(
            f"not UTF-8 text (byte 0x{data[exc.start]:02x})",
            line=line,
            column=column,
            syntax=True,
        ) from None


class Decoder:
    """`json.JSONDecoder.raw_decode` with the number rules of `JsonLimits`; positions in errors."""

    def __init__(self, limits: JsonLimits | None = None) -> None:
        self.limits = limits or JsonLimits()
        most = self.limits.max_number_chars

        def parse_int(s: str) -> int:
            if len(s) > most:
                raise _BadNumber(s, f"a number longer than {most} characters")
            return int(s)

        def parse_float(s: str) -> float:
            if len(s) > most:
                raise _BadNumber(s, f"a number longer than {most} characters")
            v = float(s)
            if not math.isfinite(v):
                raise _BadNumber(s, f"the number {s[:40]} is beyond the range of a double")
            return v

        def parse_constant(s: str) -> Any:
            raise _BadNumber(s, f"{s} is not a JSON number")

        self._decoder = json.JSONDecoder(
            parse_int=parse_int, parse_float=parse_float, parse_constant=parse_constant
        )

    def raw_decode(self, text: str, pos: int = 0) -> tuple[Any, int]:
        """The value starting at `pos` and the offset after it; JsonProblem on bad text."""
        try:
            return self._decoder.raw_decode(text, pos)
        except json.JSONDecodeError as exc:
            line, column = line_column(text, exc.pos)
            raise JsonProblem(exc.msg, line=line, column=column, syntax=True) from None
        except _BadNumber as exc:
            at = _find_number(text, pos, exc.text)
            line, column = line_column(text, at)
            raise JsonProblem(exc.reason, line=line, column=column) from None
        except RecursionError:
            line, column = line_column(text, pos)
            raise JsonProblem(
                f"nested deeper than {self.limits.max_depth} levels (the value starting here)",
                line=line,
                column=column,
            ) from None

    def loads(self, text: str) -> Any:
        """A whole document (whitespace around it allowed), checked with `check`."""
        start = _WS.match(text, 0)
        value, end = self.raw_decode(text, start.end() if start else 0)
        rest = _WS.match(text, end)
        end = rest.end() if rest else end
        if end != len(text):
            line, column = line_column(text, end)
            raise JsonProblem("extra data after the JSON value", line=line, column=column,
                              syntax=True)  # fmt: skip
        check(value, self.limits)
        return value


_WS = re.compile(r"[ \t\n\r]*")


def _find_number(text: str, start: int, literal: str) -> int:
    """Offset of the first occurrence of the number `literal` at or after `start`."""
    at = text.find(literal, start)
    return at if at >= 0 else start


def loads(data: bytes | str, limits: JsonLimits | None = None) -> Any:
    """Parse and `check` a whole JSON document."""
    text = decode_utf8(data) if isinstance(data, bytes) else data
    return Decoder(limits).loads(text)


def check(value: Any, limits: JsonLimits | None = None, *, root: str = "") -> int:
    """Walk `value` (no recursion); JsonProblem with the path of the first value beyond the
    limits or holding a lone surrogate. Returns the number of values."""
    lim = limits or JsonLimits()
    stack: list[tuple[Any, int, tuple[str | int, ...]]] = [(value, 1, ())]
    seen = 0
    while stack:
        v, depth, path = stack.pop()
        seen += 1
        if seen > lim.max_values:
            raise JsonProblem(f"more than {lim.max_values} values", path=root or None)
        if isinstance(v, str):
            if _has_surrogate(v):
                raise JsonProblem("a string holds a lone surrogate (not valid Unicode)",
                                  path=_path(root, path))  # fmt: skip
            continue
        if not isinstance(v, dict | list):
            continue
        if depth > lim.max_depth:
            raise JsonProblem(f"nested deeper than {lim.max_depth} levels", path=_path(root, path))
        if isinstance(v, dict):
            if len(v) > lim.max_keys:
                raise JsonProblem(f"an object with {len(v)} keys; at most {lim.max_keys}",
                                  path=_path(root, path) or None)  # fmt: skip
            for k, item in v.items():
                if _has_surrogate(k):
                    raise JsonProblem("a key holds a lone surrogate (not valid Unicode)",
                                      path=_path(root, path))  # fmt: skip
                stack.append((item, depth + 1, (*path, k)))
        else:
            stack.extend((item, depth + 1, (*path, i)) for i, item in enumerate(v))
    return seen


def _has_surrogate(s: str) -> bool:
    try:
        s.encode("utf-8")
    except UnicodeEncodeError:
        return True
    return False


def _path(root: str, path: tuple[str | int, ...]) -> str:
    parts = [root] if root else []
    for p in path:
        parts.append(f"[{p}]" if isinstance(p, int) else str(p))
    return ".".join(parts).replace(".[", "[")


def bounded(value: Any, *, max_depth: int, max_bytes: int, root: str = "") -> Any:
    """`value` if it is JSON within `max_depth` levels and `max_bytes` serialized; else a
    JsonProblem. For free-form fields that are stored and served back (a profile's `fit`)."""
    check(value, JsonLimits(max_depth=max_depth, max_keys=10_000, max_values=max_bytes), root=root)
    try:
        size = len(json.dumps(value, allow_nan=False, separators=(",", ":")).encode())
    except (TypeError, ValueError) as exc:
        raise JsonProblem(f"not a JSON value: {exc}", path=root or None) from None
    if size > max_bytes:
        raise JsonProblem(f"{size} bytes as JSON; at most {max_bytes}", path=root or None)
    return value


def json_float(v: Any) -> float | None:
    """A number as a JSON-safe float: None for None and for NaN (which JSON cannot hold:
    an undefined statistic, a metric of too few samples)."""
    if v is None:
        return None
    f = float(v)
    return None if math.isnan(f) else f
