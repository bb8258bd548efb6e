"""Route configurations from CSV: named start/destination pairs of an existing terrain.

Two layouts, told apart by the header:
- `name,start,destination`: navpoint external ids;
- `name,start_x,start_y,dest_x,dest_y`: positions in the terrain's units, snapped to the
  nearest navpoint (`iia_api.nearest_navpoint`); the snap distances are reported, and a snap
  beyond the limit (`max_snap_distance`, default `iia_api.snap_limit`) is an error.
An existing name is an error unless `replace` (then its start and destination are updated
in place, so runs that refer to it keep the reference).
"""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path
from typing import Any, cast

import psycopg

from loaders.bulk import LoadReport, bulk_transaction, copy_rows, create_staging
from service.errors import LoadError
from service.snap import Snap, SnapLimit
from service.terrains import terrain_id

BY_ID = ("name", "start", "destination")
BY_XY = ("name", "start_x", "start_y", "dest_x", "dest_y")
STAGE = "stage_route_config"
#: Coordinates beyond this are refused (as a navgraph's are).
MAX_COORD = 1e10
#: Snap distances listed one by one in the report up to this many configurations.
LIST_SNAPS = 20

_RESOLVE_IDS = """
SELECT s.line, s.name, a.id, b.id, s.start_ext, s.dest_ext, 0.0, 0.0
FROM stage_route_config s
LEFT JOIN iia.navpoint a ON a.terrain_id = %(tid)s AND a.ext_id = s.start_ext
LEFT JOIN iia.navpoint b ON b.terrain_id = %(tid)s AND b.ext_id = s.dest_ext
ORDER BY s.line
"""

_RESOLVE_XY = """
SELECT s.line, s.name, a.navpoint_id, b.navpoint_id, a.ext_id, b.ext_id, a.distance, b.distance
FROM stage_route_config s
LEFT JOIN LATERAL iia_api.nearest_navpoint(%(tid)s, s.sx, s.sy) a ON true
LEFT JOIN LATERAL iia_api.nearest_navpoint(%(tid)s, s.dx, s.dy) b ON true
ORDER BY s.line
"""


def _rows(path: Path) -> tuple[bool, list[tuple[object, ...]]]:
    """(by coordinates?, rows with their line numbers), type-checked."""
    file = str(path)
    if not path.is_file():
        raise LoadError(file, "no such file")
    try:
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as exc:
        raise LoadError(file, "not UTF-8 text") from exc
    reader = csv.reader(io.StringIO(text))
    try:
        header = [h.strip() for h in next(reader, [])]
        return _read_rows(file, reader, header)
    except csv.Error as exc:  # e.g. a field longer than the csv module's limit
        raise LoadError(file, f"not CSV: {exc}", line=reader.line_num) from None


def _read_rows(file: str, reader: Any, header: list[str]) -> tuple[bool, list[tuple[object, ...]]]:
    if not header or header == [""]:
        raise LoadError(file, "the file is empty (no header line)", line=1)
    if tuple(header) not in (BY_ID, BY_XY):
        raise LoadError(file, f"the header must be {','.join(BY_ID)} or {','.join(BY_XY)}", line=1)
    by_xy = tuple(header) == BY_XY
    rows: list[tuple[object, ...]] = []
    for values in reader:
        line = reader.line_num
        if not any(v.strip() for v in values):
            continue
        if len(values) != len(header):
            raise LoadError(file, f"{len(values)} values, expected {len(header)}", line=line)
        values = [v.strip() for v in values]
        for col, value in zip(header, values, strict=True):
            if not value:
                raise LoadError(file, "a value is required", line=line, field=col)
            if "\x00" in value:
                raise LoadError(file, "a NUL character", line=line, field=col)
        if len(values[0]) > 200:
            raise LoadError(file, "a name has at most 200 characters", line=line, field="name")
        if by_xy:
            coords = []
            for col, value in zip(header[1:], values[1:], strict=True):
                try:
                    number = float(value)
                except ValueError:
                    number = math.nan
                if not math.isfinite(number):
                    raise LoadError(file, f"not a number: {value[:40]!r}", line=line, field=col)
                if abs(number) > MAX_COORD:
                    raise LoadError(file, f"a coordinate beyond ±{MAX_COORD:g}: {value[:40]}",
                                    line=line, field=col)  # fmt: skip
                coords.append(number)
            rows.append((line, values[0], None, None, *coords))
        else:
            rows.append((line, values[0], values[1], values[2], None, None, None, None))
    if not rows:
        raise LoadError(file, "no route configurations (only a header line)")
    return by_xy, rows


def _check_snaps(
    file: str, line: int, limit: SnapLimit, coords: list[float], *ends: tuple[str, float]
) -> None:
    """A LoadError naming the coordinate column of the first end snapped beyond `limit`."""
    for (ext_id, distance), k, field in zip(ends, (0, 2), ("start_x", "dest_x"), strict=True):
        if limit.exceeded_by(distance):
            reason = limit.reason(coords[k], coords[k + 1], Snap(0, ext_id, distance))
            err = LoadError(file, reason, line=line, field=field)
            err.details["option"] = "max_snap_distance"  # the CLI names its own flag
            raise err


def load_configs(
    conn: psycopg.Connection,
    terrain: str,
    path: Path,
    *,
    replace: bool = False,
    max_snap_distance: float | None = None,
) -> LoadReport:
    """Load the route configurations of `path` into existing terrain `terrain`; coordinates
    snap at most `max_snap_distance` terrain units (default: the terrain's, service.snap).

    Runs in one `bulk_transaction` (commits when `conn` is idle); all or nothing.
    """
    path = Path(path)
    file = str(path)
    by_xy, rows = _rows(path)
    report = LoadReport(terrain)
    with bulk_transaction(conn):
        tid = terrain_id(conn, terrain)
        create_staging(conn, STAGE, [
            ("line", "integer"), ("name", "text"), ("start_ext", "text"), ("dest_ext", "text"),
            ("sx", "float8"), ("sy", "float8"), ("dx", "float8"), ("dy", "float8"),
        ])  # fmt: skip
        copy_rows(conn, STAGE, ["line", "name", "start_ext", "dest_ext", "sx", "sy", "dx", "dy"],
                  rows)  # fmt: skip
        resolved = conn.execute(_RESOLVE_XY if by_xy else _RESOLVE_IDS, {"tid": tid}).fetchall()
        xy = {cast(int, r[0]): [cast(float, v) for v in r[4:8]] for r in rows} if by_xy else {}
        seen: dict[str, int] = {}
        limit = SnapLimit(conn, tid, max_snap_distance) if by_xy else None
        for line, name, start, dest, start_ext, dest_ext, d_start, d_dest in resolved:
            if name in seen:
                raise LoadError(file, f"duplicate name {name!r} (first at line {seen[name]})",
                                line=line, field="name")  # fmt: skip
            seen[name] = line
            if start is None or dest is None:
                what = (
                    "the terrain has no navpoints"
                    if by_xy
                    else (f"unknown navpoint {start_ext if start is None else dest_ext!r}")
                )
                field = "start" if start is None else "destination"
                raise LoadError(file, what, line=line, field=field)
            if limit is not None:
                _check_snaps(file, line, limit, xy[line], (start_ext, d_start), (dest_ext, d_dest))
            if start == dest:
                raise LoadError(file, f"start and destination are the same navpoint {start_ext!r}",
                                line=line, record=name)  # fmt: skip
            if by_xy and len(resolved) <= LIST_SNAPS:
                report.messages.append(f"{name}: start snapped to {start_ext} at {d_start:.3f}, "
                                       f"destination to {dest_ext} at {d_dest:.3f}")  # fmt: skip
        existing = {
            r[0]: r[1]
            for r in conn.execute(
                "SELECT name, id FROM iia.route_config WHERE terrain_id = %s AND name = ANY(%s)",
                (tid, list(seen)),
            )
        }
        if existing and not replace:
            name = min(existing, key=lambda n: seen[n])
            raise LoadError(file, f"route configuration {name!r} exists already; use --replace",
                            line=seen[name], field="name")  # fmt: skip
        with conn.cursor() as cur:
            cur.executemany(
                "INSERT INTO iia.route_config (terrain_id, name, start_id, dest_id)"
                " VALUES (%s, %s, %s, %s) ON CONFLICT (terrain_id, name)"
                " DO UPDATE SET start_id = EXCLUDED.start_id, dest_id = EXCLUDED.dest_id",
                [(tid, r[1], r[2], r[3]) for r in resolved],
            )
    report.counts = {"configs": len(resolved), "created": len(resolved) - len(existing),
                     "replaced": len(existing)}  # fmt: skip
    if by_xy:
        snaps = [d for r in resolved for d in (r[6], r[7])]
        report.counts["snapped"] = len(snaps)
        report.messages.append(f"snap distance: max {max(snaps):.3f}, mean "
                               f"{sum(snaps) / len(snaps):.3f} (terrain units)")  # fmt: skip
    return report
