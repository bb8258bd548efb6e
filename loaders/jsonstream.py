"""Read a big JSON document in bounded memory: the items of its top-level arrays one by one.

A navgraph dump or an Overpass file is one object whose few keys hold long arrays
(`navpoints`, `reachspecs`, `elements`). `stream_object` reads the file in 1 MiB pieces,
yields every item of the arrays named in `arrays` as soon as it is parsed, and any other
top-level value whole, so memory is one piece plus one item, whatever the file's size.
Each item is parsed by the standard C decoder under the number rules of `service.jsonsafe`
and checked by its limits (depth, keys, lone surrogates); a syntax error, invalid UTF-8,
an item larger than `MAX_ITEM_BYTES`, or a value beyond the limits is a `LoadError` with
the file, the line, and the item (`navpoints[17]`).
"""

from __future__ import annotations

import codecs
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

from service.errors import LoadError
from service.jsonsafe import Decoder, JsonLimits, JsonProblem, check

PIECE = 1 << 20
#: The largest one item (or other top-level value) may be, as text.
MAX_ITEM_BYTES = 16 << 20
#: Limits of one record: navgraph and OSM records are shallow.
RECORD_LIMITS = JsonLimits(max_depth=16, max_keys=10_000, max_values=1_000_000)
_WS = " \t\n\r"


@dataclass(frozen=True)
class Item:
    """One top-level value (`index` None) or one item of a top-level array."""

    key: str
    index: int | None
    value: Any
    line: int

    @property
    def where(self) -> str:
        return self.key if self.index is None else f"{self.key}[{self.index}]"


class _Text:
    """The file's text, decoded as it is read, with the line count of what was dropped."""

    def __init__(self, stream: IO[bytes], file: str) -> None:
        self.stream = stream
        self.file = file
        self.decoder = codecs.getincrementaldecoder("utf-8-sig")("strict")
        self.buf = ""
        self.pos = 0
        self.eof = False
        self.bytes_read = 0
        self._cpos = 0  # lines are counted incrementally up to this offset of buf
        self._clines = 0  # newlines in the file before buf[_cpos]

    def line(self, pos: int | None = None) -> int:
        """The 1-based line of offset `pos` of buf (default: the current position)."""
        p = self.pos if pos is None else pos
        if p >= self._cpos:
            self._clines += self.buf.count("\n", self._cpos, p)
            self._cpos = p
            return self._clines + 1
        return self._clines - self.buf.count("\n", p, self._cpos) + 1

    def more(self) -> bool:
        """Read another piece (dropping what was consumed); False at the end of the file."""
        if self.eof:
            return False
        if self.pos > PIECE:
            if self._cpos < self.pos:
                self.line(self.pos)
            self._cpos -= self.pos
            self.buf, self.pos = self.buf[self.pos :], 0
        data = self.stream.read(PIECE)
        try:
            text = self.decoder.decode(data, final=not data)
        except UnicodeDecodeError as exc:
            good = data[: exc.start].decode("utf-8", "replace")
            line = self.line(len(self.buf)) + good.count("\n")
            offset = self.bytes_read + exc.start
            raise LoadError(self.file, f"not UTF-8 text (byte {offset})", line=line) from None
        self.bytes_read += len(data)
        self.buf += text
        self.eof = not data
        return True

    def peek(self) -> str:
        """The next non-blank character ('' at the end of the file), not consumed."""
        while True:
            while self.pos < len(self.buf) and self.buf[self.pos] in _WS:
                self.pos += 1
            if self.pos < len(self.buf):
                return self.buf[self.pos]
            if not self.more():
                return ""

    def expect(self, chars: str, what: str) -> str:
        c = self.peek()
        if not c or c not in chars:
            found = repr(c) if c else "the end of the file"
            raise LoadError(self.file, f"not valid JSON: expected {what}, found {found}",
                            line=self.line())  # fmt: skip
        self.pos += 1
        return c


def _value(text: _Text, decoder: Decoder, where: str) -> tuple[Any, int]:
    """Decode the value at the current position (reading more while it is incomplete)."""
    text.peek()
    start = text.pos
    while True:
        try:
            value, end = decoder.raw_decode(text.buf, start)
        except JsonProblem as exc:
            incomplete = exc.syntax and not text.eof
            if incomplete and len(text.buf) - start <= MAX_ITEM_BYTES:
                keep = text.pos
                text.more()
                start -= keep - text.pos  # `more` may drop the consumed front of buf
                continue
            if incomplete:
                raise LoadError(text.file, f"{where} is larger than {MAX_ITEM_BYTES} bytes",
                                line=text.line(start), record=where) from None  # fmt: skip
            line = text.line(0) - 1 + (exc.line or 1)
            raise LoadError(text.file, f"not valid JSON: {exc.reason} (column {exc.column})",
                            line=line, record=where) from None  # fmt: skip
        if end == len(text.buf) and not text.eof:  # a number may go on in the next piece
            keep = text.pos
            text.more()
            start -= keep - text.pos
            continue
        line = text.line(start)
        text.pos = end
        try:
            check(value, RECORD_LIMITS)
        except JsonProblem as exc:
            raise LoadError(text.file, str(exc), line=line, record=where) from None
        return value, line


def stream_object(path: Path, arrays: set[str], *, stream: IO[bytes] | None = None
                  ) -> Iterator[Item]:  # fmt: skip
    """The top-level values of the JSON object in `path`, the arrays in `arrays` item by item."""
    file = str(path)
    with stream if stream is not None else open(path, "rb") as f:
        text = _Text(f, file)
        decoder = Decoder(RECORD_LIMITS)
        if text.peek() == "":
            raise LoadError(file, "the file is empty")
        text.expect("{", "an object")
        seen: set[str] = set()
        if text.peek() == "}":
            text.pos += 1
        else:
            while True:
                key, _ = _value(text, decoder, "a key")
                if not isinstance(key, str):
                    raise LoadError(file, "not valid JSON: an object key must be a string",
                                    line=text.line())  # fmt: skip
                if key in seen:
                    raise LoadError(file, f"the key {key!r} appears twice", line=text.line())
                seen.add(key)
                text.expect(":", "':'")
                if key in arrays and text.peek() == "[":
                    yield from _items(text, decoder, key)
                else:
                    value, line = _value(text, decoder, key)
                    yield Item(key, None, value, line)
                if text.expect(",}", "',' or '}'") == "}":
                    break
        if text.peek() != "":
            raise LoadError(file, "not valid JSON: extra data after the object", line=text.line())


def _items(text: _Text, decoder: Decoder, key: str) -> Iterator[Item]:
    text.expect("[", "'['")
    if text.peek() == "]":
        text.pos += 1
        yield Item(key, None, [], text.line())  # an empty array is still the key's value
        return
    i = 0
    while True:
        value, line = _value(text, decoder, f"{key}[{i}]")
        yield Item(key, i, value, line)
        i += 1
        if text.expect(",]", "',' or ']'") == "]":
            return


def read_document(path: Path) -> Any:
    """A small JSON file (terrain.json) read whole, under the same rules."""
    items = list(stream_object(path, set()))
    return {it.key: it.value for it in items}
