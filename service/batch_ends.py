"""The ends of a batch's routes: each distinct pair resolved once, as `plan_and_store`
resolves it (`routing.connected_ends`: the ends, their positions, the component check), its answer or its error.

Routes whose ends are both navpoints by id are resolved for a whole chunk at once (`prefetch`:
one query for the navpoint ids, one for their components, one for the route configurations
of the pairs): a pair they fully answer (both navpoints known, distinct, their components
known) needs no query of its own. Any other pair (coordinates to snap, a route
configuration, an unknown navpoint, a component not cached yet) is resolved alone by the
single route's code, which also gives its errors, so the answers and errors are the single
request's.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import psycopg

from service.batch_db import CachedPlannerDb
from service.db import translate_errors
from service.errors import DomainError
from service.planner.queries import XYZ
from service.routing import RouteRequest, connected_ends


@dataclass(frozen=True)
class Ends:
    """A route's resolved ends: navpoint ids, route configuration, snaps, positions."""

    start: int
    dest: int
    config_id: int | None
    snaps: dict[str, Any]
    a: XYZ
    b: XYZ


def _key(req: RouteRequest) -> str:
    return req.model_dump_json(include={"config", "start", "destination", "max_snap_distance"})


def _named(req: RouteRequest) -> tuple[str, str] | None:
    """The ext ids of a route given by two navpoints, else None."""
    if req.config is not None or req.start is None or req.destination is None:
        return None
    a, b = req.start.navpoint, req.destination.navpoint
    return None if a is None or b is None else (a, b)


class EndsMemo:
    """Each distinct pair of ends of a batch resolved once."""

    def __init__(self, conn: psycopg.Connection, db: CachedPlannerDb) -> None:
        self.conn, self.db = conn, db
        self.known: dict[str, Ends | DomainError] = {}

    def prefetch(self, routes: Sequence[RouteRequest]) -> None:
        """Resolve the pairs of navpoint ends of `routes` not known yet, set-based."""
        todo: dict[str, tuple[str, str]] = {}
        for req in routes:
            pair = _named(req)
            if pair is not None and (key := _key(req)) not in self.known:
                todo[key] = pair
        if not todo:
            return
        try:
            with translate_errors():
                self._prefetch(todo)
        except DomainError:
            self.conn.rollback()  # each pair alone, as a single route (which gives its error)

    def _prefetch(self, todo: dict[str, tuple[str, str]]) -> None:
        tid = self.db.frame.id
        names = sorted({n for pair in todo.values() for n in pair})
        ids: dict[str, int] = {
            str(e): int(i)
            for e, i in self.conn.execute(
                "SELECT ext_id, id FROM iia.navpoint WHERE terrain_id = %s AND ext_id = ANY(%s)",
                (tid, names),
            ).fetchall()
        }
        pairs = [(ids[a], ids[b]) for a, b in todo.values() if a in ids and b in ids]
        parts = self._components(sorted(set(ids.values())))
        missing = [p for p in pairs if p[0] not in parts or p[1] not in parts]
        if missing:  # the terrain's components not cached yet: computed once, for all
            self.db.connected(*missing[0])
            parts = self._components(sorted(set(ids.values())))
        configs = {
            (int(s), int(d)): int(c)
            for s, d, c in self.conn.execute(
                "SELECT start_id, dest_id, min(id) FROM iia.route_config"
                " WHERE terrain_id = %s AND (start_id, dest_id) IN"
                " (SELECT * FROM unnest(%s::bigint[], %s::bigint[]))"
                " GROUP BY start_id, dest_id",
                (tid, [p[0] for p in pairs], [p[1] for p in pairs]),
            ).fetchall()
        }
        for key, (a, b) in todo.items():
            start, dest = ids.get(a), ids.get(b)
            if start is None or dest is None or start == dest:
                continue  # its error comes from the single route's code
            if start not in parts or dest not in parts or parts[start] != parts[dest]:
                continue  # not connected (or unknown components): alone, its NotConnected
            pos_a, pos_b = self.db.position(start), self.db.position(dest)
            self.known[key] = Ends(start, dest, configs.get((start, dest)), {}, pos_a, pos_b)

    def _components(self, ids: list[int]) -> dict[int, int]:
        rows = self.conn.execute(
            "SELECT navpoint_id, component FROM iia.navpoint_component"
            " WHERE terrain_id = %s AND navpoint_id = ANY(%s)",
            (self.db.frame.id, ids),
        ).fetchall()
        return {int(n): int(c) for n, c in rows}

    def __call__(self, req: RouteRequest) -> Ends:
        key = _key(req)
        if key not in self.known:
            try:
                with translate_errors():
                    self.known[key] = self._resolve(req)
            except DomainError as exc:
                self.conn.rollback()
                self.known[key] = exc
        found = self.known[key]
        if isinstance(found, DomainError):
            raise found
        return found

    def _resolve(self, req: RouteRequest) -> Ends:
        return Ends(*connected_ends(self.conn, self.db, req))
