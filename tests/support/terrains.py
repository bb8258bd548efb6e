"""The one factory of an empty terrain for tests and benchmarks; the factories of terrains
with navpoints build on it (`tests.support.graphs`, `tests.support.stats`)."""

from __future__ import annotations

import uuid

import psycopg

from service.units import UT2004_UNIT_M


def insert_terrain(
    conn: psycopg.Connection,
    name: str | None = None,
    *,
    prefix: str = "t",
    srid: int = 0,
    unit_m: float = UT2004_UNIT_M,
    walk_speed: float | None = None,
    source: str | None = None,
) -> tuple[int, str]:
    """Insert an empty terrain `name` (default `<prefix>-<random>`) in the caller's
    transaction; its id and name. `walk_speed` defaults to 1.4 m/s in terrain units (440 in
    a UT2004 frame)."""
    name = name or f"{prefix}-{uuid.uuid4().hex[:10]}"
    if walk_speed is None:  # 440 uu/s: the dissertation's bot
        walk_speed = 440.0 if unit_m == UT2004_UNIT_M else 1.4 / unit_m
    row = conn.execute(
        "INSERT INTO iia.terrain (name, srid, unit_m, walk_speed, source)"
        " VALUES (%s, %s, %s, %s, %s) RETURNING id",
        (name, srid, unit_m, walk_speed, source),
    ).fetchone()
    assert row is not None
    return int(row[0]), name
