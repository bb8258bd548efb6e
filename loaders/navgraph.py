"""Navigation-graph dumps (docs/navgraph-format.md): one JSON file, or two CSV files.

JSON is read record by record (`loaders.jsonstream`, bounded memory whatever the file's
size), type-checked in Python and streamed through COPY; CSV bytes go to COPY unparsed
(the server parses them, and names the line of a malformed value; a line `\\.`, which COPY
would take for the end of the data, is quoted first). Both then share
`loaders.graph.merge_graph`. `load_navgraph` also dispatches OSM files to
`loaders.osm.load_osm`, so one entry point takes every graph format.
"""

from __future__ import annotations

import csv
import io
import itertools
import math
import re
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

import psycopg

from loaders.bulk import LoadReport, bulk_transaction, copy_csv, copy_rows
from loaders.graph import (
    FLAG_SEPARATOR,
    NAVPOINT_STAGE,
    REACHSPEC_STAGE,
    Origin,
    create_graph_staging,
    merge_graph,
)
from loaders.graph_direct import load_csv_direct
from loaders.jsonfile import read_json
from loaders.jsonstream import Item, stream_object
from loaders.terrain import TerrainMeta, create_terrain
from service.errors import InvalidInput, LoadError

FORMATS = ("json", "csv", "overpass", "pbf")

#: CSV column → staging column; the first group of each is required.
NAVPOINT_CSV = {"id": "ext_id", "x": "x", "y": "y", "z": "z", "kind": "kind", "flags": "flags"}
NAVPOINT_REQUIRED = ("id", "x", "y")
REACHSPEC_CSV = {
    "from": "from_id", "to": "to_id", "cost_factor": "cost_factor",
    "collision_radius": "collision_radius", "flags": "flags", "one_way": "one_way",
    "length": "length",
}  # fmt: skip
REACHSPEC_REQUIRED = ("from", "to")
TERRAIN_KEYS = ("unit_m", "srid", "walk_speed", "description")


def detect_format(path: Path, fmt: str | None = None) -> str:
    """One of FORMATS: the given `fmt`, else from the name (and, for .json, the content)."""
    if fmt is not None:
        fmt = fmt.lower()
        if fmt == "osm":
            fmt = "pbf" if path.name.lower().endswith(".pbf") else "overpass"
        if fmt not in FORMATS:
            raise LoadError(str(path), f"unknown format {fmt!r}; expected one of {FORMATS}")
        return fmt
    name = path.name.lower()
    if path.is_dir() or name.endswith(".csv"):
        return "csv"
    if name.endswith(".pbf"):
        return "pbf"
    if name.endswith(".json"):
        if name.endswith((".overpass.json", ".osm.json")):
            return "overpass"
        # Sniffed before load_navgraph checks the path: say what is wrong, no traceback.
        try:
            with open(path, "rb") as f:
                head = f.read(1 << 16)
        except FileNotFoundError as exc:
            raise LoadError(str(path), "no such file") from exc
        except OSError as exc:
            raise LoadError(str(path), f"cannot read the file: {exc.strerror}") from exc
        return "overpass" if b'"elements"' in head and b'"navpoints"' not in head else "json"
    raise LoadError(str(path), "unknown format: name it .json, .csv or .osm.pbf, or pass --format")


def load_navgraph(
    conn: psycopg.Connection,
    terrain: str,
    path: Path,
    *,
    fmt: str | None = None,
    replace: bool = False,
) -> LoadReport:
    """Load a navgraph dump (or an OSM file) as terrain `terrain`.

    Runs in one `bulk_transaction`: commits when `conn` is idle, else joins the caller's
    transaction as a savepoint. Nothing is stored when anything fails.
    """
    path = Path(path)
    if not path.exists():
        raise LoadError(str(path), "no such file")
    kind = detect_format(path, fmt)
    if kind in ("overpass", "pbf"):
        from loaders.osm import load_osm

        return load_osm(conn, terrain, path, replace=replace)
    if kind == "json":
        return _load_json(conn, terrain, path, replace)
    return _load_csv(conn, terrain, path, replace)


# --- JSON -------------------------------------------------------------------------------


def _number(value: Any, optional: bool = False) -> float | None:
    if value is None and optional:
        return None
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ValueError("not a finite number")
    return float(value)


def _flags(value: Any) -> str:
    if value is None:
        return ""
    if not isinstance(value, list) or not all(
        isinstance(f, str) and f and FLAG_SEPARATOR not in f and "\x00" not in f for f in value
    ):
        raise ValueError(f"a list of non-empty strings without {FLAG_SEPARATOR!r} or NUL")
    return FLAG_SEPARATOR.join(value)


def _text(value: Any, optional: bool = False) -> str | None:
    if value is None and optional:
        return None
    if isinstance(value, int) and not isinstance(value, bool):
        return str(value)
    if not isinstance(value, str):
        raise ValueError("not a string")
    if "\x00" in value:
        raise ValueError("holds a NUL character (PostgreSQL text cannot)")
    return value


def _records(file: str, items: Iterable[Item], name: str, spec: dict[str, Any]
             ) -> Iterator[tuple[Any, ...]]:  # fmt: skip
    """Type-check each record of `items` by `spec` (key → converter) and yield its row."""
    for item in items:
        rec, i = item.value, item.index
        if not isinstance(rec, dict):
            raise LoadError(file, "a record must be an object", line=item.line,
                            record=f"{name}[{i}]")  # fmt: skip
        row = []
        for key, convert in spec.items():
            try:
                row.append(convert(rec.get(key)))
            except ValueError as exc:
                label = rec.get("id", "") if name == "navpoints" else ""
                record = f"{name}[{i}]" + (f" id {label!r}" if label else "")
                if name == "reachspecs":
                    record += f" {rec.get('from')!r} -> {rec.get('to')!r}"
                raise LoadError(file, str(exc), line=item.line, record=record,
                                field=key) from exc  # fmt: skip
        yield tuple(row)


_NAVPOINT_SPEC = {
    "id": _text, "kind": lambda v: _text(v, True), "x": _number, "y": _number,
    "z": lambda v: _number(v, True), "flags": _flags,
}  # fmt: skip
_REACHSPEC_SPEC = {
    "from": _text, "to": _text, "length": lambda v: _number(v, True),
    "cost_factor": lambda v: _number(v, True), "collision_radius": lambda v: _number(v, True),
    "flags": _flags, "one_way": lambda v: _bool(v),
}  # fmt: skip


def _bool(value: Any) -> bool:
    if value is None:
        return False
    if not isinstance(value, bool):
        raise ValueError("not true or false")
    return value


def terrain_meta(file: str, doc: Any, source: str) -> TerrainMeta:
    """TerrainMeta from a `terrain` object (defaults: UT2004 units, srid 0)."""
    if doc is None:
        return TerrainMeta(source=source)
    if not isinstance(doc, dict):
        raise LoadError(file, "terrain must be an object", record="terrain")
    unknown = sorted(set(doc) - set(TERRAIN_KEYS))
    if unknown:
        raise LoadError(file, f"unknown keys {unknown}; allowed: {TERRAIN_KEYS}", record="terrain")
    try:
        return TerrainMeta(**{k: doc[k] for k in TERRAIN_KEYS if k in doc}, source=source)
    except InvalidInput as exc:
        raise LoadError(file, exc.message, record="terrain") from exc


_ARRAYS = {
    "navpoints": (NAVPOINT_STAGE, ["ext_id", "kind", "x", "y", "z", "flags"], _NAVPOINT_SPEC),
    "reachspecs": (
        REACHSPEC_STAGE,
        ["from_id", "to_id", "length", "cost_factor", "collision_radius", "flags", "one_way"],
        _REACHSPEC_SPEC,
    ),
}


def _stage_json(conn: psycopg.Connection, path: Path, report: LoadReport) -> Any:
    """COPY the dump's records into the staging tables as they are read; its `terrain`."""
    file = str(path)
    meta_doc: Any = None
    staged: dict[str, int] = {}
    for key, group in itertools.groupby(stream_object(path, set(_ARRAYS)), lambda it: it.key):
        items = list(itertools.islice(group, 1))
        first = items[0]
        if key == "terrain":
            meta_doc = first.value
        if key not in _ARRAYS:
            continue
        if first.index is None and not isinstance(first.value, list):
            raise LoadError(file, f'"{key}" must be a list', line=first.line, record=key)
        stage, columns, spec = _ARRAYS[key]
        records = (it for it in itertools.chain(items, group) if it.index is not None)
        with report.timed(f"copy_{key}"):
            staged[key] = copy_rows(conn, stage, columns, _records(file, records, key, spec))
    if "navpoints" not in staged:
        raise LoadError(file, 'not a navgraph dump: no "navpoints" list')
    if not staged["navpoints"]:
        raise LoadError(file, "no navpoints", record="navpoints")
    return meta_doc


def _load_json(conn: psycopg.Connection, terrain: str, path: Path, replace: bool) -> LoadReport:
    file = str(path)
    report = LoadReport(terrain)
    with bulk_transaction(conn):
        create_graph_staging(conn)
        meta_doc = _stage_json(conn, path, report)
        meta = terrain_meta(file, meta_doc, f"navgraph:{path.name}")
        tid, report.messages = create_terrain(conn, terrain, meta, replace=replace, file=file)
        merge_graph(conn, tid, meta.srid, Origin(file, file), report)
    return report


# --- CSV --------------------------------------------------------------------------------


def csv_paths(path: Path) -> tuple[Path, Path, Path]:
    """(navpoints.csv, reachspecs.csv, terrain.json) for a directory or a navpoints file."""
    if path.is_dir():
        return path / "navpoints.csv", path / "reachspecs.csv", path / "terrain.json"
    name = path.name
    if name.endswith("navpoints.csv"):
        stem = name[: -len("navpoints.csv")]
        return path, path.with_name(stem + "reachspecs.csv"), path.with_name(stem + "terrain.json")
    raise LoadError(
        str(path), "a CSV navgraph is a directory, or a file named [NAME.]navpoints.csv beside "
        "[NAME.]reachspecs.csv"
    )  # fmt: skip


def _header(stream: io.BufferedReader, file: str, allowed: dict[str, str],
            required: tuple[str, ...]) -> tuple[list[str], dict[str, str]]:  # fmt: skip
    """The staging columns named by the CSV header line, and their CSV labels."""
    first = stream.readline()
    if not first.strip():
        raise LoadError(file, "the file is empty (no header line)", line=1)
    try:
        names = next(csv.reader([first.decode("utf-8-sig")]))
    except UnicodeDecodeError as exc:
        raise LoadError(file, "not UTF-8 text", line=1) from exc
    except csv.Error as exc:  # e.g. a field longer than the csv module's limit
        raise LoadError(file, f"not a CSV header line: {exc}", line=1) from exc
    names = [n.strip() for n in names]
    unknown = [n for n in names if n not in allowed]
    if unknown:
        raise LoadError(file, f"unknown columns {unknown}; allowed: {list(allowed)}", line=1)
    if len(set(names)) != len(names):
        raise LoadError(file, "a column appears twice in the header", line=1)
    missing = [n for n in required if n not in names]
    if missing:
        raise LoadError(file, f"missing required columns {missing}", line=1)
    return [allowed[n] for n in names], {allowed[n]: n for n in names}


def _copy_file(conn: psycopg.Connection, path: Path, stage: str, allowed: dict[str, str],
               required: tuple[str, ...]) -> int:  # fmt: skip
    file = str(path)
    if not path.is_file():
        raise LoadError(file, "no such file")
    with open(path, "rb") as stream:
        columns, labels = _header(stream, file, allowed, required)
        return copy_csv(conn, stage, columns, _EscapedEnd(stream), file=file, labels=labels)


_END_MARKER = re.compile(rb"^\\\.(\r?)$", re.M)


class _EscapedEnd:
    """A CSV byte stream read in whole lines, with every line `\\.` quoted (`"\\."`): COPY
    takes an unquoted one for the end of the data and would silently drop what follows."""

    def __init__(self, stream: io.BufferedReader) -> None:
        self.stream = stream

    def read(self, n: int) -> bytes:
        chunk = self.stream.read(n)
        if chunk and not chunk.endswith(b"\n"):
            chunk += self.stream.readline()  # end on a line boundary
        if b"\\." in chunk:
            chunk = _END_MARKER.sub(rb'"\\."\1', chunk)
        return chunk


def _load_csv(conn: psycopg.Connection, terrain: str, path: Path, replace: bool) -> LoadReport:
    nav, reach, meta_path = csv_paths(path)
    meta_doc = None
    if meta_path.is_file():
        meta_doc = read_json(meta_path)
    meta = terrain_meta(str(meta_path), meta_doc, f"navgraph:{nav.name}")
    report = LoadReport(terrain)
    with bulk_transaction(conn):
        tid, report.messages = create_terrain(
            conn, terrain, meta, replace=replace, file=str(meta_path)
        )
        headers = (
            lambda f: _header(f, str(nav), NAVPOINT_CSV, NAVPOINT_REQUIRED)[0],
            lambda f: _header(f, str(reach), REACHSPEC_CSV, REACHSPEC_REQUIRED)[0],
        )
        if load_csv_direct(conn, tid, meta.srid, (nav, reach), headers, report):
            return report
        create_graph_staging(conn)  # the input needs the staging path (or has an error)
        with report.timed("copy_navpoints"):
            n = _copy_file(conn, nav, NAVPOINT_STAGE, NAVPOINT_CSV, NAVPOINT_REQUIRED)
        if n == 0:
            raise LoadError(str(nav), "no navpoints (only a header line)")
        with report.timed("copy_reachspecs"):
            _copy_file(conn, reach, REACHSPEC_STAGE, REACHSPEC_CSV, REACHSPEC_REQUIRED)
        origin = Origin(str(nav), str(reach), by_line=True)
        merge_graph(conn, tid, meta.srid, origin, report)
    return report
