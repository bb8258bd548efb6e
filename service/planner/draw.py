"""The random draw of a segment's target (Appendix B, `getTargetPointOfPath`): candidates in
the order the seeded generator draws them, the sight-line test applied to the drawn ones only.

The dissertation's bot draws random navpoints until one passes the tests; drawing uniformly
without replacement and skipping the hidden ones yields the visible candidates in a uniformly
random order, the same distribution as drawing from the visible ones alone (which needs a
sight line to every candidate of the box: thousands on a navmesh). The hidden ones are tested
in batches that grow (1, 4, 16, … 256 sight lines a query), so an open terrain costs one query
a segment and a cluttered one a few (docs/algorithm.md §3).
"""

from __future__ import annotations

import random
from collections.abc import Iterator, Sequence

from service.planner.queries import XYZ, Candidate, CandidatePool, PlannerDb

FIRST_BATCH = 1
BATCH_GROWTH = 4
MAX_BATCH = 256


def drawn_order(
    db: PlannerDb, rng: random.Random, pool: CandidatePool | Sequence[Candidate], xyz: XYZ
) -> Iterator[Candidate]:
    """The visible candidates of `pool`, seen from xyz, in the order `rng` draws them.

    Each draw is `pool.pop(rng.randrange(len(pool)))`; on a terrain without obstacles that is
    the whole stream, draw by draw. With obstacles a batch is drawn before its sight lines are
    tested, so a route's random stream depends on the batch sizes (fixed here) as well. The
    draws are of ids; a pool's rows are read for the drawn ids only.
    """
    if not isinstance(pool, CandidatePool):
        pool = CandidatePool.of(pool)
    left = list(pool.ids)
    if not db.frame.has_obstacles:
        while left:
            yield from pool.details([left.pop(rng.randrange(len(left)))])
        return
    batch = FIRST_BATCH
    while left:
        picked = [left.pop(rng.randrange(len(left))) for _ in range(min(batch, len(left)))]
        drawn = pool.details(picked)
        seen = db.visible(xyz, [(c.id, c.xyz) for c in drawn])
        yield from (c for c in drawn if c.id in seen)
        batch = min(batch * BATCH_GROWTH, MAX_BATCH)
