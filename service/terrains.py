"""Terrain look-ups shared by the API and the CLI."""

from __future__ import annotations

from typing import Any

import psycopg
from psycopg.rows import dict_row

from service.errors import NotFound
from service.units import UT2004_UNIT_M

__all__ = ["UT2004_UNIT_M", "list_terrains", "terrain_id", "terrain_info"]


def real_world(srid: int) -> bool:
    """Whether a terrain is a piece of the real world: georeferenced (srid ≠ 0). Real-world
    terrains walk with the human walker and plan with patience by default; a game's own
    frame (srid 0, e.g. UT2004 maps) keeps the dissertation's bot and IIA* (docs/locomotion.md)."""
    return srid != 0


def terrain_id(conn: psycopg.Connection, name: str) -> int:
    """The id of the terrain called `name`, or NotFound."""
    row = conn.execute("SELECT id FROM iia.terrain WHERE name = %s", (name,)).fetchone()
    if row is None:
        raise NotFound(f"no terrain named {name!r}", field="terrain")
    return int(row[0])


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
