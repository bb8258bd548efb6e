"""The target draw: testing the sight line of the drawn candidates only gives the same
distribution as drawing among the visible candidates (the previous order of work)."""

from __future__ import annotations

import random
from collections import Counter
from collections.abc import Iterator, Sequence
from pathlib import Path

import psycopg
import pytest

from loaders.navmesh import load_navmesh
from service.planner.draw import drawn_order
from service.planner.queries import XYZ, Candidate, PlannerDb, square
from tests.support.navmesh_maps import write_pogamut

SEEDS = 3000


@pytest.fixture(autouse=True)
def _rolled_back(conn: psycopg.Connection) -> None:
    conn.execute("SELECT 1")


def filter_first(
    db: PlannerDb, rng: random.Random, pool: Sequence[Candidate], xyz: XYZ
) -> Iterator[Candidate]:
    seen = db.visible(xyz, [(c.id, c.xyz) for c in pool])
    left = [c for c in pool if c.id in seen]
    while left:
        yield left.pop(rng.randrange(len(left)))


def test_drawn_first_then_checked_is_uniform_over_the_visible(
    tmp_path: Path, conn: psycopg.Connection
) -> None:
    # 5 × 5 cells of 100, the middle three of the middle column missing: a wall of holes.
    cells = [(i, j) for i in range(5) for j in range(5) if not (i == 2 and 1 <= j <= 3)]
    polys = [[(i * 100.0, j * 100.0, 0.0), ((i + 1) * 100.0, j * 100.0, 0.0),
              ((i + 1) * 100.0, (j + 1) * 100.0, 0.0), (i * 100.0, (j + 1) * 100.0, 0.0)]
             for i, j in cells]  # fmt: skip
    load_navmesh(conn, "drawn", write_pogamut(tmp_path / "m.navmesh", polys))
    tid = int(conn.execute("SELECT id FROM iia.terrain WHERE name = 'drawn'").fetchone()[0])  # type: ignore[index]
    db = PlannerDb(conn, tid)
    cur = int(conn.execute("SELECT id FROM iia.navpoint WHERE terrain_id = %s AND ext_id = %s",
                           (tid, f"poly/{cells.index((0, 2))}")).fetchone()[0])  # type: ignore[index]  # fmt: skip
    xyz = db.position(cur)
    pool = db.candidates(cur, xyz, square(xyz, 450), (150.0, 450.0), 0.0, (0.0, 180.0))
    visible = db.visible(xyz, [(c.id, c.xyz) for c in pool])
    assert 0 < len(visible) < len(pool)  # the holes hide part of the pool
    for draw in (drawn_order, filter_first):
        first: Counter[int] = Counter()
        second: Counter[int] = Counter()
        for seed in range(SEEDS):
            order = draw(db, random.Random(seed), pool, xyz)
            first[next(order).id] += 1
            second[next(order).id] += 1
        assert set(first) == set(second) == visible  # hidden ones are never drawn
        for counts in (first, second):
            # each visible candidate ~ SEEDS / |V|; 5 binomial standard deviations
            p = 1 / len(visible)
            sd = (SEEDS * p * (1 - p)) ** 0.5
            assert all(abs(n - SEEDS * p) < 5 * sd for n in counts.values()), (draw, counts)


def test_without_obstacles_the_stream_is_the_plain_draw(conn: psycopg.Connection) -> None:
    """On a terrain without obstacles the draw is `pop(randrange(len))`, draw by draw: the
    routes of such terrains are the ones the previous planner gave for the same seed."""
    tid = int(conn.execute("INSERT INTO iia.terrain (name, unit_m, walk_speed)"
                           " VALUES ('plain', 1, 1.4)"
                           " RETURNING id").fetchone()[0])  # type: ignore[index]  # fmt: skip
    conn.execute("INSERT INTO iia.navpoint (terrain_id, ext_id, geom) SELECT %s, 'n' || i,"
                 " ST_MakePoint(i, 0, 0) FROM generate_series(0, 9) i", (tid,))  # fmt: skip
    db = PlannerDb(conn, tid)
    pool = [Candidate(i, (float(i), 0.0, 0.0), float(i), 0.0) for i in range(10)]
    rng_a, rng_b = random.Random(5), random.Random(5)
    left = list(pool)
    expected = [left.pop(rng_b.randrange(len(left))) for _ in range(10)]
    assert list(drawn_order(db, rng_a, pool, (0.0, 0.0, 0.0))) == expected
