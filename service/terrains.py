"""Terrain look-ups shared by the API and the CLI."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import psycopg
from psycopg.rows import dict_row

from service.errors import NotFound
from service.units import UT2004_UNIT_M

__all__ = [
    "UT2004_UNIT_M",
    "Terrain",
    "find_terrain",
    "list_terrains",
    "route_config_id",
    "terrain_by_id",
    "terrain_id",
    "terrain_info",
]


@dataclass(frozen=True)
class Terrain:
    """A stored terrain's identity and frame: srid 0 is a game's own frame, `unit_m` metres
    per terrain unit, `walk_speed` the default walking speed in units/s."""

    id: int
    name: str
    srid: int
    unit_m: float
    walk_speed: float


_TERRAIN = "SELECT id, name, srid, unit_m, walk_speed FROM iia.terrain WHERE "


def _terrain(row: tuple[Any, ...] | None) -> Terrain | None:
    if row is None:
        return None
    return Terrain(int(row[0]), str(row[1]), int(row[2]), float(row[3]), float(row[4]))


def real_world(srid: int) -> bool:
    """Whether a terrain is a piece of the real world: georeferenced (srid ≠ 0). Real-world
    terrains walk with the human walker and plan with patience by default; a game's own
    frame (srid 0, e.g. UT2004 maps) keeps the dissertation's bot and IIA* (docs/locomotion.md)."""
    return srid != 0


def find_terrain(conn: psycopg.Connection, name: str, *, field: str = "terrain") -> Terrain:
    """The terrain called `name`, or NotFound (naming `field`)."""
    found = _terrain(conn.execute(_TERRAIN + "name = %s", (name,)).fetchone())
    if found is None:
        raise NotFound(f"no terrain named {name!r}", field=field)
    return found


def terrain_by_id(conn: psycopg.Connection, tid: int) -> Terrain:
    """The terrain with id `tid`, or NotFound."""
    found = _terrain(conn.execute(_TERRAIN + "id = %s", (tid,)).fetchone())
    if found is None:
        raise NotFound(f"no terrain with id {tid}", field="terrain")
    return found


def terrain_id(conn: psycopg.Connection, name: str) -> int:
    """The id of the terrain called `name`, or NotFound."""
    return find_terrain(conn, name).id


def route_config_id(conn: psycopg.Connection, tid: int, name: str) -> int | None:
    """The id of route configuration `name` of terrain `tid`, None when it has none such
    (the caller says so in its own words: a file's line, a request's field)."""
    row = conn.execute(
        "SELECT id FROM iia.route_config WHERE terrain_id = %s AND name = %s", (tid, name)
    ).fetchone()
    return None if row is None else int(row[0])


def list_terrains(conn: psycopg.Connection) -> list[dict[str, Any]]:
    with conn.cursor(row_factory=dict_row) as cur:
        cur.execute(
            "SELECT name, srid, unit_m, walk_speed, description, source, navpoints, reachspecs,"
            " obstacles, route_configs FROM iia_api.terrain_summary ORDER BY name"
        )
        return list(cur.fetchall())


def terrain_info(conn: psycopg.Connection, name: str, *, components: bool = True) -> dict[str, Any]:
    """Counts, extent, units and (optionally) connected components of one terrain."""
    tid = terrain_id(conn, name)
    with conn.cursor(row_factory=dict_row) as cur:
        cur.execute(
            "SELECT name, srid, unit_m, walk_speed, description, source, created_at, navpoints,"
            " reachspecs, obstacles, route_configs, ST_XMin(extent) AS xmin, ST_YMin(extent) AS ymin,"
            " ST_XMax(extent) AS xmax, ST_YMax(extent) AS ymax FROM iia_api.terrain_summary WHERE id = %s",
            (tid,),
        )
        row = cur.fetchone()
    assert row is not None
    info: dict[str, Any] = {
        k: row[k]
        for k in (
            "name",
            "srid",
            "unit_m",
            "walk_speed",
            "description",
            "source",
            "navpoints",
            "reachspecs",
            "obstacles",
            "route_configs",
        )
    }
    info["created_at"] = row["created_at"].isoformat()
    info["georeferenced"] = real_world(row["srid"])
    info["extent"] = (
        None if row["xmin"] is None else [row["xmin"], row["ymin"], row["xmax"], row["ymax"]]
    )
    if components:
        sizes = conn.execute(
            "SELECT count(*) AS n FROM iia_api.terrain_components(%s) GROUP BY component"
            " ORDER BY n DESC",
            (tid,),
        ).fetchall()
        info["components"] = len(sizes)
        info["largest_component"] = int(sizes[0][0]) if sizes else 0
    return info
