"""The no-candidate rule: `widen` (fallback stages, at most `max_widenings` segments a route)
or `final` (A* to the destination as soon as the plain window has no candidate)."""

from __future__ import annotations

from typing import Any

import psycopg
import pytest

from service.routing import RouteRequest, plan_and_store
from tests.support.graphs import Grid, ensure_grid

WIDENED = ("widened_box", "relaxed_turn")
# The dissertation's listing: FOV 10, no increment.
NARROW = {"fov_deg": 10, "inc": 0}
BLOCK = "POLYGON((1500 1500, 4500 1500, 4500 4500, 1500 4500, 1500 1500))"


@pytest.fixture(scope="session")
def grid_nc(database_url: str) -> Grid:
    """A block across the diagonal: a narrow cone towards it sees nothing."""
    return ensure_grid(database_url, "grid_nc", 30, 30, neighbours=8, obstacles=[BLOCK])


def _segments(conn: psycopg.Connection, grid: Grid, seed: int, **params: Any) -> list[Any]:
    req = RouteRequest.model_validate(
        {"start": Grid.ext(0, 0), "destination": Grid.ext(29, 29), "seed": seed,
         "params": {**NARROW, **params}}
    )  # fmt: skip
    segments: list[Any] = plan_and_store(conn, grid.name, req)["segments"]
    return segments


def _widened(segments: list[Any]) -> int:
    return sum(1 for s in segments if any(w in (s["fallback"] or "") for w in WIDENED))


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_final_never_widens(seed: int, grid_nc: Grid, conn: psycopg.Connection) -> None:
    segments = _segments(conn, grid_nc, seed, no_candidate="final")
    assert _widened(segments) == 0
    assert segments[-1]["kind"] == "final"
    assert all(s["kind"] == "explore" for s in segments[:-1])


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_widen_is_capped(seed: int, grid_nc: Grid, conn: psycopg.Connection) -> None:
    free = _segments(conn, grid_nc, seed, max_widenings=500)
    capped = _segments(conn, grid_nc, seed, max_widenings=2)
    assert _widened(capped) <= 2
    if _widened(free) > 2:  # the cap bit: the route ended with the final A* at once
        assert capped[-1]["fallback"] == "widen_cap"
    # up to the cap both follow the same draws
    n = next(i for i, s in enumerate(capped) if s["kind"] == "final")
    assert [s["target"] for s in capped[: n - 1]] == [s["target"] for s in free[: n - 1]]


def test_the_cap_bites_on_the_listings_parameters(grid_nc: Grid, conn: psycopg.Connection) -> None:
    widened = [_widened(_segments(conn, grid_nc, seed, max_widenings=500)) for seed in (1, 2, 3)]
    assert max(widened) > 2, widened
