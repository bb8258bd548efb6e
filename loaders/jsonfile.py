"""Read a whole (small) JSON file under the rules of `service.jsonsafe`: a LoadError names
the file and line when it is not JSON, not UTF-8, too deep or holds unrepresentable
numbers. Big documents are streamed instead (`loaders.jsonstream`)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from service.errors import LoadError
from service.jsonsafe import JsonLimits, JsonProblem, loads

#: A whole-file document (terrain.json): shallow and small.
LIMITS = JsonLimits(max_depth=16, max_keys=10_000, max_values=1_000_000)
MAX_BYTES = 64 << 20


def read_json(path: Path) -> Any:
    """The parsed document; an empty file, non-UTF-8 bytes or a syntax error is a LoadError."""
    file = str(path)
    if path.stat().st_size > MAX_BYTES:
        raise LoadError(file, f"larger than {MAX_BYTES} bytes")
    data = path.read_bytes()
    if not data.strip():
        raise LoadError(file, "the file is empty")
    try:
        return loads(data, LIMITS)
    except JsonProblem as exc:
        if exc.line is not None:
            reason = f"not valid JSON: {exc.reason} (column {exc.column})"
            raise LoadError(file, reason, line=exc.line) from None
        raise LoadError(file, str(exc)) from None
