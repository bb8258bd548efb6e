"""Create a terrain row for a load, or replace an existing one (only when asked)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import psycopg
from psycopg import sql

from service.errors import Conflict, InvalidInput, LoadError
from service.terrains import UT2004_UNIT_M

#: UT2004 players' walking speed in unreal units per second (Table 5.1; docs/algorithm.md §6).
UT2004_WALK_SPEED = 440.0
#: Walking speed on real-world (metric) terrains, m/s.
HUMAN_WALK_SPEED_M_S = 1.4


@dataclass(frozen=True)
class TerrainMeta:
    """A terrain's frame: SRID (0 = a game's own planar frame), metres per unit, walk speed."""

    srid: int = 0
    unit_m: float = UT2004_UNIT_M
    walk_speed: float = UT2004_WALK_SPEED
    description: str | None = None
    source: str | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.srid, int) or isinstance(self.srid, bool) or self.srid < 0:
            raise InvalidInput("srid must be a non-negative integer", field="srid")
        for name in ("unit_m", "walk_speed"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise InvalidInput(f"{name} must be a number", field=name)
            if not math.isfinite(value) or value <= 0:
                raise InvalidInput(f"{name} must be a positive number", field=name)


def check_srid(conn: psycopg.Connection, srid: int, file: str | None = None) -> None:
    """A non-zero SRID must be one PostGIS knows (`spatial_ref_sys`): a terrain in an unknown
    frame could store routes but never transform them."""
    if srid == 0:
        return
    row = conn.execute("SELECT 1 FROM spatial_ref_sys WHERE srid = %s", (srid,)).fetchone()
    if row is None:
        reason = (
            f"srid {srid} is not a coordinate reference system PostGIS knows (not in"
            " spatial_ref_sys); use an EPSG code, or 0 for a game's own planar frame"
        )
        if file is not None:
            raise LoadError(file, reason, record="terrain", field="srid")
        raise InvalidInput(reason, field="srid")


def create_terrain(
    conn: psycopg.Connection,
    name: str,
    meta: TerrainMeta,
    *,
    replace: bool,
    file: str | None = None,
) -> tuple[int, list[str]]:
    """Insert terrain `name`; an existing one is deleted first (with all its data) if `replace`.

    Returns the new id and messages about what a replace removed. Without `replace` an
    existing terrain is a Conflict. The SRID must be known to PostGIS (`check_srid`; `file`
    names the file that gave it). Call inside the load's transaction.
    """
    check_srid(conn, meta.srid, file)
    if not name or len(name) > 200:
        raise InvalidInput("a terrain name has 1 to 200 characters", field="terrain")
    if "/" in name or any(ord(c) < 32 or ord(c) == 127 for c in name):
        # The name is a path segment of the HTTP API (/terrains/{name}): keep it addressable.
        raise InvalidInput(
            "a terrain name may not contain '/' or control characters", field="terrain"
        )
    row = conn.execute("SELECT id FROM iia.terrain WHERE name = %s FOR UPDATE", (name,)).fetchone()
    messages: list[str] = []
    if row is not None:
        if not replace:
            # `option`: what replaces it; the CLI and the API each say so in their own terms.
            raise Conflict(f"terrain {name!r} exists already", field="terrain", option="replace")
        messages.append(f"replaced terrain {name!r} ({_contents(conn, int(row[0]))})")
        # Reachspecs first: one set-based delete instead of per-row cascades from navpoints.
        conn.execute("DELETE FROM iia.reachspec WHERE terrain_id = %s", (row[0],))
        conn.execute("DELETE FROM iia.terrain WHERE id = %s", (row[0],))
    new = conn.execute(
        "INSERT INTO iia.terrain (name, srid, unit_m, walk_speed, description, source)"
        " VALUES (%s, %s, %s, %s, %s, %s) RETURNING id",
        (name, meta.srid, meta.unit_m, meta.walk_speed, meta.description, meta.source),
    ).fetchone()
    assert new is not None
    return int(new[0]), messages


def _contents(conn: psycopg.Connection, tid: int) -> str:
    counts: dict[str, Any] = {}
    for table in ("navpoint", "reachspec", "obstacle", "route_config", "run"):
        q = sql.SQL("SELECT count(*) FROM {} WHERE terrain_id = %s").format(
            sql.Identifier("iia", table)
        )
        r = conn.execute(q, (tid,)).fetchone()
        counts[table] = r[0] if r else 0
    return ", ".join(f"{v} {k}s removed" for k, v in counts.items())
