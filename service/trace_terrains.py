"""Trace-only terrains: a terrain without a navigation graph, for human walks recorded
where there is none (GPS walks of another city). Its walks are loaded as observations
(`iia load observations walk.gpx`), cut into legs (`service.legs`) and compared with
generated runs on another terrain by the dimensionless metrics (docs/calibration.md).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import psycopg

from service.errors import InvalidInput, LoadError

#: Walking speed of a real-world terrain, m/s (the followers' default speed there).
WALK_SPEED_M_S = 1.4


def projected_unit_m(srid: int) -> float:
    """Metres per unit of a projected CRS; InvalidInput when the CRS is unknown or not
    projected (a GPS walk in degrees cannot be measured in metres)."""
    from pyproj import CRS
    from pyproj.exceptions import CRSError

    try:
        crs = CRS.from_epsg(srid)
    except CRSError as exc:
        raise InvalidInput(
            f"EPSG:{srid} is not a known coordinate reference system", field="srid"
        ) from exc
    if not crs.is_projected:
        raise InvalidInput(
            f"EPSG:{srid} is not projected (its units are degrees); use a projected CRS in"
            " metres such as the walk's UTM zone (iia terrain create --utm-from FILE.gpx)",
            field="srid",
        )
    factor = crs.axis_info[0].unit_conversion_factor
    return float(factor)


def utm_of_gpx(path: Path) -> int:
    """The EPSG code of the UTM zone of a GPX file's first track point."""
    from defusedxml.ElementTree import iterparse

    from loaders.osm import utm_epsg

    try:
        with path.open("rb") as f:
            for _, el in iterparse(f, events=("end",), forbid_dtd=True, forbid_entities=True):
                if el.tag.rsplit("}", 1)[-1] == "trkpt":
                    return utm_epsg(float(el.attrib["lon"]), float(el.attrib["lat"]))
    except OSError as exc:
        raise LoadError(str(path), f"cannot read: {exc.strerror}") from exc
    except (KeyError, ValueError, SyntaxError) as exc:
        raise LoadError(str(path), f"no readable track point: {exc}") from exc
    raise LoadError(str(path), "the file has no track point")


def create_trace_terrain(
    conn: psycopg.Connection,
    name: str,
    srid: int,
    *,
    walk_speed_m_s: float = WALK_SPEED_M_S,
    description: str | None = None,
    replace: bool = False,
) -> dict[str, Any]:
    """Create an empty terrain in the projected CRS `srid` (the caller commits); one of the
    same name is a Conflict, or with `replace` deleted first (with all its data)."""
    from loaders.terrain import TerrainMeta, create_terrain

    unit_m = projected_unit_m(srid)
    if not 0 < walk_speed_m_s <= 10:
        raise InvalidInput("the walking speed must lie in (0, 10] m/s", field="walk_speed")
    meta = TerrainMeta(
        srid=srid,
        unit_m=unit_m,
        walk_speed=walk_speed_m_s / unit_m,
        description=description,
        source="trace-only",
    )
    tid, _ = create_terrain(conn, name, meta, replace=replace)
    return {"id": tid, "name": name, "srid": srid, "unit_m": unit_m, "source": "trace-only"}
