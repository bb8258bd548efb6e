"""GPX walks → `Row`s in the terrain's CRS, one run per `<trk>`.

The XML is parsed with defusedxml (no DTDs, no entity expansion, no external entities) and
incrementally (`iterparse`): every element is cleared and detached from its parent once it
has been read (a track point with its children), so memory stays flat whatever the file
holds (200 MB of `<wpt>` before the track included). A run's key is its track's `<name>`
(else `trkN`); a name that an earlier track of the file has already taken gets ` #2`,
` #3`, …, so two tracks are never merged into one run. Positions are projected from
WGS 84 into the terrain's CRS (`terrain.srid`, pyproj); z is the elevation in terrain units.
Velocities are derived from positions and times: central differences inside a track,
one-sided at its ends. The number a row carries is the track point's ordinal in the file.
"""

from __future__ import annotations

from collections.abc import Iterator
from datetime import datetime
from typing import IO, Any

from defusedxml import DefusedXmlException
from defusedxml.ElementTree import iterparse

from loaders.observations import Row
from service.errors import LoadError

_Point = tuple[int, int, float, float, float]  # ordinal, t_ms, x, y, z


def _local(tag: str) -> str:
    return tag.rsplit("}", 1)[-1]


def _points(
    stream: IO[bytes], file: str, srid: int, unit_m: float
) -> Iterator[tuple[str, _Point | LoadError]]:
    from pyproj import CRS, Transformer

    try:
        to_terrain = Transformer.from_crs(CRS.from_epsg(4326), CRS.from_epsg(srid), always_xy=True)
    except Exception as exc:  # pyproj raises its own CRSError
        raise LoadError(file, f"the terrain's srid {srid} is not a known CRS") from exc
    n = 0
    trk = 0
    key = "trk1"
    named = False
    names: dict[str, int] = {}
    open_elements: list[Any] = []
    in_trkpt = False
    try:
        for event, el in iterparse(
            stream,
            events=("start", "end"),
            forbid_dtd=True,
            forbid_entities=True,
            forbid_external=True,
        ):
            tag = _local(el.tag)
            if event == "start":
                if tag == "trk":
                    trk, named = trk + 1, False
                    key = f"trk{trk}"
                elif tag == "trkpt":
                    in_trkpt = True
                open_elements.append(el)
                continue
            open_elements.pop()
            parent = open_elements[-1] if open_elements else None
            if tag == "name" and not named and parent is not None and _local(parent.tag) == "trk":
                named = True
                if el.text and el.text.strip():
                    name = el.text.strip()
                    names[name] = names.get(name, 0) + 1
                    key = name if names[name] == 1 else f"{name} #{names[name]}"
            if tag == "trkpt":
                in_trkpt = False
                n += 1
                yield key, _point(el, n, file, to_terrain, unit_m)
            elif in_trkpt:
                continue  # a track point's children are read at its end
            el.clear()
            if parent is not None:
                parent.remove(el)
    except DefusedXmlException as exc:
        raise LoadError(
            file, f"refused: {type(exc).__name__} (DTDs and entities are not allowed in GPX)"
        ) from exc
    except SyntaxError as exc:  # ParseError
        raise LoadError(file, f"not well-formed XML: {exc}") from exc
    except (LookupError, UnicodeError) as exc:  # an encoding declared that Python lacks
        raise LoadError(file, f"not readable XML: {exc}") from exc


def _point(el: object, n: int, file: str, to_terrain: object, unit_m: float) -> _Point | LoadError:
    rec = f"trkpt {n}"
    attrib = el.attrib  # type: ignore[attr-defined]
    try:
        lat, lon = float(attrib["lat"]), float(attrib["lon"])
    except (KeyError, ValueError):
        return LoadError(file, "lat and lon must be numbers", line=n, record=rec, field="lat")
    if not (-90 <= lat <= 90 and -180 <= lon <= 180):
        return LoadError(
            file, f"lat/lon out of range: {lat}, {lon}", line=n, record=rec, field="lat"
        )
    ele, when = 0.0, None
    for child in el:  # type: ignore[attr-defined]
        tag = _local(child.tag)
        if tag == "ele" and child.text:
            try:
                ele = float(child.text)
                if not abs(ele) <= 1e6:  # also NaN and infinity
                    raise ValueError(child.text)
            except ValueError:
                return LoadError(
                    file, f"not a number: {child.text!r}", line=n, record=rec, field="ele"
                )
        elif tag == "time" and child.text:
            when = child.text.strip()
    if when is None:
        return LoadError(file, "a time is required", line=n, record=rec, field="time")
    try:
        t_ms = round(datetime.fromisoformat(when).timestamp() * 1000)
    except ValueError:
        return LoadError(file, f"not an ISO 8601 time: {when!r}", line=n, record=rec, field="time")
    x, y = to_terrain.transform(lon, lat)  # type: ignore[attr-defined]
    return (n, t_ms, float(x), float(y), ele / unit_m)


def _velocity(a: _Point, b: _Point) -> tuple[float, float, float]:
    dt = (b[1] - a[1]) / 1000.0
    if dt <= 0:
        return 0.0, 0.0, 0.0
    return (b[2] - a[2]) / dt, (b[3] - a[3]) / dt, (b[4] - a[4]) / dt


def gpx_rows(stream: IO[bytes], file: str, *, srid: int, unit_m: float = 1.0) -> Iterator[Row]:
    """The track points of a GPX file as rows (key = track name), velocities derived."""
    if srid == 0:
        raise LoadError(
            file,
            "the terrain has no coordinate reference system (srid 0); GPX "
            "positions can only be loaded into a georeferenced terrain",
        )
    prev: _Point | None = None
    cur: tuple[str, _Point] | None = None
    for key, item in _points(stream, file, srid, unit_m):
        if isinstance(item, LoadError):
            yield Row(item.line or 0, key, None, item)
            continue
        if cur is not None:
            ckey, c = cur
            nxt = item if key == ckey else c
            yield _row(ckey, c, prev if prev is not None else c, nxt)
            prev = c if key == ckey else None
        cur = (key, item)
    if cur is not None:
        yield _row(cur[0], cur[1], prev if prev is not None else cur[1], cur[1])


def _row(key: str, p: _Point, a: _Point, b: _Point) -> Row:
    vx, vy, vz = _velocity(a, b)
    return Row(p[0], key, None, (p[1], p[2], p[3], p[4], vx, vy, vz, None))
