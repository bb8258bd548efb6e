"""Snapping coordinates to a terrain's nearest navpoint, within a distance limit.

`iia_api.nearest_navpoint` finds the terrain's nearest navpoint (only that terrain's, whatever
else shares the coordinate frame). A snap farther than the limit is refused with a 422 that
says how far the nearest navpoint is: most often the coordinates are in another frame
(longitude/latitude sent to a UTM terrain). The limit is the caller's `max_snap_distance`
(terrain units) or the terrain's default, `iia_api.snap_limit`: 10 % of the diagonal of its
navpoints' extent, at least 100 m (docs/navgraph-format.md, "Snapping").
"""

from __future__ import annotations

from dataclasses import dataclass

import psycopg

from service.errors import InvalidInput, NotFound
from service.terrains import terrain_by_id

#: The default limit is never below this many metres (in terrain units: / unit_m).
FLOOR_M = 100.0


@dataclass(frozen=True)
class Snap:
    """A coordinate snapped to a navpoint: its id, ext id and distance in terrain units."""

    navpoint_id: int
    ext_id: str
    distance: float


class SnapLimit:
    """The largest snap distance on one terrain: given, or the terrain's default.

    The default reads the terrain's extent, so it is computed once and only when a snap is
    longer than the 100 m floor (every shorter one is within any default).
    """

    def __init__(self, conn: psycopg.Connection, terrain_id: int, given: float | None) -> None:
        terrain = terrain_by_id(conn, terrain_id)
        self.conn, self.terrain_id, self.given = conn, terrain_id, given
        self.unit_m, self.srid = terrain.unit_m, terrain.srid
        self._default: float | None = None

    def value(self) -> float:
        """The limit in terrain units."""
        if self.given is not None:
            return self.given
        if self._default is None:
            row = self.conn.execute("SELECT iia_api.snap_limit(%s)", (self.terrain_id,)).fetchone()
            assert row is not None
            self._default = float(row[0])
        return self._default

    def exceeded_by(self, distance: float) -> bool:
        """Whether a snap of `distance` terrain units is too far."""
        if self.given is None and distance <= FLOOR_M / self.unit_m:
            return False
        return distance > self.value()

    def reason(self, x: float, y: float, snap: Snap) -> str:
        """Why the snap of (x, y) is refused: how far, the limit, and the likely cause."""
        frame = f"EPSG:{self.srid}" if self.srid else "the terrain's own planar frame (srid 0)"
        return (
            f"the nearest navpoint to ({x:g}, {y:g}) is {snap.ext_id!r}, "
            f"{snap.distance:,.1f} terrain units ({snap.distance * self.unit_m:,.0f} m) away: "
            f"farther than the snap limit of {self.value():,.1f} units (coordinates are in "
            f"{frame})"
        )


def nearest(conn: psycopg.Connection, terrain_id: int, x: float, y: float) -> Snap | None:
    """The terrain's navpoint nearest to (x, y) in the plane; None for a terrain without any."""
    row = conn.execute(
        "SELECT navpoint_id, ext_id, distance FROM iia_api.nearest_navpoint(%s, %s, %s)",
        (terrain_id, x, y),
    ).fetchone()
    return None if row is None else Snap(int(row[0]), str(row[1]), float(row[2]))


def snap(conn: psycopg.Connection, limit: SnapLimit, x: float, y: float, *, field: str) -> Snap:
    """(x, y) snapped to its terrain's nearest navpoint; a 422 when that is beyond `limit`."""
    found = nearest(conn, limit.terrain_id, x, y)
    if found is None:
        raise NotFound("the terrain has no navpoints", field=field)
    if limit.exceeded_by(found.distance):
        raise InvalidInput(
            limit.reason(x, y, found) + "; a larger max_snap_distance allows a longer snap",
            field=field,
            distance=found.distance,
            max_snap_distance=limit.value(),
            navpoint=found.ext_id,
        )
    return found
