"""IIA* (§6.2; Appendix B `Main.doLogic`, `PathManager2.getTargetPointOfPath`) and A*.

The walker sees only the visible box around it: it picks a random navpoint in the distance
window and the turn limit (seeded, so a seed fixes the route), walks the A* path to it over
the box's reachspecs until it has walked the segment's reach, and re-plans; once the
destination is within `td` (and in sight) it walks the shortest path there.

Fallbacks, in order, when a segment has no candidate with a path inside the box:
`widened_box` (the reach grows by max(inc, rl/2), twice), then `relaxed_turn` (any turn, at
the widest box), then `no_candidate` (the shortest path to the destination on the whole
graph ends the route); with `no_candidate="final"`, or once `max_widenings` segments of the
route needed a fallback stage, no fallback stage is tried and `no_candidate` (or
`widen_cap`) ends the route at once (docs/algorithm.md). A candidate without a path inside the box is dropped and another one
picked (`no_path_in_box`, counted in `rejected`; at most 8 per stage). `segment_cap`: after
`max_segments` exploring segments the route ends with the shortest path. A walk that reaches
the destination stops there.

Patience (beyond the dissertation; docs/locomotion.md#patience): with `patience_mode`
``astar`` a walker who has walked `patience` × SL (SL: the straight-line distance start →
destination) without the destination in view stops exploring at the navpoint where that
happens and walks the shortest path (`patience`); with ``goal`` it keeps exploring with the
reference heading on the destination (goal_weight 1, `impatient`) and walks the shortest
path once it has walked twice that. Either way the exploring part is at most the limit plus
one reachspec, which bounds the route's length.

Route noise (beyond the dissertation; `service.planner.noise`): with `route_noise` > 0
every pgr_aStar of the route (segments and final A*) minimises the run's perceived edge
costs, seeded by the route's seed; the route's length and cost are the true ones.
"""

from __future__ import annotations

import math
import random
import time
from dataclasses import dataclass, field

from service.errors import DeadlineExceeded, NotConnected
from service.planner.astar import shortest_path
from service.planner.draw import drawn_order
from service.planner.geometry import distance, reference_heading
from service.planner.noise import RouteNoise, run_noise
from service.planner.params import ResolvedParams, astar_margin
from service.planner.queries import XYZ, Box, Candidate, PathRows, PlannerDb, square

MAX_REJECTED_PER_STAGE = 8


@dataclass
class Segment:
    """One leg of a route: what the walker saw, chose, planned and walked."""

    k: int
    kind: str  # "explore" | "final"
    from_id: int
    target_id: int
    path: list[int]
    walked: list[int]
    box: Box | None = None
    reach: float | None = None
    heading_deg: float | None = None
    candidate_count: int | None = None
    window: tuple[float, float] | None = None
    turn_limits: tuple[float, float] | None = None
    target_distance: float | None = None
    target_turn_deg: float | None = None
    rejected: int = 0
    fallback: str | None = None


@dataclass
class Plan:
    """A planned route: the walked navpoints with their positions, and its segments."""

    navpoints: list[int]
    positions: list[XYZ]
    length: float = 0.0
    cost: float = 0.0
    segments: list[Segment] = field(default_factory=list)

    def walk(self, rows: PathRows, steps: int) -> None:
        """Append the first `steps` steps of a path that starts at the route's last navpoint."""
        self.navpoints.extend(rows.nodes[1 : steps + 1])
        self.positions.extend(rows.xyz[1 : steps + 1])
        self.length += sum(rows.step_lengths[:steps])
        self.cost += rows.true_cost(steps)


@dataclass(frozen=True)
class _Choice:
    target: Candidate
    rows: PathRows
    box: Box
    window: tuple[float, float]
    turn_limits: tuple[float, float]
    candidate_count: int
    rejected: int
    labels: tuple[str, ...]


def _final(
    db: PlannerDb,
    plan: Plan,
    dest: int,
    dest_xyz: XYZ,
    k: int,
    fallback: str | None,
    noise: RouteNoise | None = None,
) -> None:
    cur, cur_xyz = plan.navpoints[-1], plan.positions[-1]
    margin = astar_margin(db.frame.unit_m)
    found = shortest_path(db, cur, dest, cur_xyz, dest_xyz, margin, noise)
    if found is None:
        raise NotConnected(
            "there is no path from the start to the destination", field="destination"
        )
    rows = found.rows
    plan.walk(rows, len(rows.nodes) - 1)
    plan.segments.append(
        Segment(
            k=k,
            kind="final",
            from_id=cur,
            target_id=dest,
            path=rows.nodes,
            walked=rows.nodes,
            box=found.box,
            target_distance=distance(cur_xyz, dest_xyz),
            fallback=fallback,
        )
    )


def plan_astar(
    db: PlannerDb,
    start: int,
    dest: int,
    start_xyz: XYZ,
    dest_xyz: XYZ,
    noise: RouteNoise | None = None,
) -> Plan:
    """The shortest path as a one-segment plan (category BOT); with `noise`, the least
    perceived-cost path."""
    plan = Plan([start], [start_xyz])
    _final(db, plan, dest, dest_xyz, 0, None, noise)
    return plan


def _choose(
    db: PlannerDb,
    rng: random.Random,
    cur: int,
    cur_xyz: XYZ,
    heading: float,
    reach: float,
    p: ResolvedParams,
    widen: bool = True,
    noise: RouteNoise | None = None,
) -> _Choice | None:
    step = max(p.inc, 0.5 * p.rl)
    stages: list[tuple[float, float, float, tuple[str, ...]]] = [
        (reach, p.min_turn_deg, p.max_turn_deg, ())
    ]
    if step > 0 and widen:
        stages += [
            (reach + step, p.min_turn_deg, p.max_turn_deg, ("widened_box",)),
            (reach + 2 * step, p.min_turn_deg, p.max_turn_deg, ("widened_box",)),
        ]
    if widen and (p.min_turn_deg > 0 or p.max_turn_deg < 180):
        stages.append((stages[-1][0], 0.0, 180.0, stages[-1][3] + ("relaxed_turn",)))
    rejected = 0
    for window_reach, tmin, tmax, labels in stages:
        outer = p.rl + window_reach
        box = square(cur_xyz, outer)
        pool = db.candidate_pool(cur, cur_xyz, box, (p.rl, outer), heading, (tmin, tmax))
        count = len(pool)  # before the sight-line test, which only drawn candidates get
        stage_rejected = 0
        for target in drawn_order(db, rng, pool, cur_xyz):
            rows = db.astar(cur, target.id, box, noise)
            if rows is not None:
                more = ("no_path_in_box",) if rejected + stage_rejected else ()
                return _Choice(
                    target,
                    rows,
                    box,
                    (p.rl, outer),
                    (tmin, tmax),
                    count,
                    rejected + stage_rejected,
                    labels + more,
                )
            stage_rejected += 1
            if stage_rejected >= MAX_REJECTED_PER_STAGE:
                break
        rejected += stage_rejected
    return None


def _steps_to_walk(rows: PathRows, reach: float, dest: int, budget: float = math.inf) -> int:
    """Walk until the distance walked reaches `reach` or `budget` (patience), the target, or
    the destination."""
    walked = 0.0
    for i, length in enumerate(rows.step_lengths, start=1):
        walked += length
        if walked >= reach or walked >= budget or rows.nodes[i] == dest:
            return i
    return len(rows.step_lengths)


def patience_limits(p: ResolvedParams, sl: float) -> tuple[float, float]:
    """(length walked after which the heading turns to the destination, length after which the
    final A* runs); inf: never."""
    limit = p.patience * sl
    if p.patience_mode == "astar":
        return math.inf, limit
    if p.patience_mode == "goal":
        return limit, 2 * limit
    return math.inf, math.inf


def plan_iia(
    db: PlannerDb,
    start: int,
    dest: int,
    start_xyz: XYZ,
    dest_xyz: XYZ,
    p: ResolvedParams,
    seed: int,
    *,
    deadline: float | None = None,
) -> Plan:
    """The IIA* route from start to dest (§6.2, Fig. 6.4); deterministic given the seed.

    `deadline` (a `time.monotonic()` instant): DeadlineExceeded when a segment would start
    after it."""
    rng = random.Random(seed)
    noise = run_noise(p.route_noise, p.route_noise_length, seed)
    plan = Plan([start], [start_xyz])
    prev_xyz = start_xyz  # no last move yet: the reference heading is the bearing to dest
    reach = p.rl
    explored = widened = 0
    impatient_at, give_up_at = patience_limits(p, distance(start_xyz, dest_xyz))
    while plan.navpoints[-1] != dest:
        cur, cur_xyz = plan.navpoints[-1], plan.positions[-1]
        k = len(plan.segments)
        if deadline is not None and time.monotonic() > deadline:
            raise DeadlineExceeded("the planning deadline passed", segments=k)
        if distance(cur_xyz, dest_xyz) <= p.td and (
            p.td_check == "distance" or db.visible(cur_xyz, [(dest, dest_xyz)])
        ):
            _final(db, plan, dest, dest_xyz, k, None, noise)
            break
        if explored >= p.max_segments:
            _final(db, plan, dest, dest_xyz, k, "segment_cap", noise)
            break
        if plan.length >= give_up_at:
            _final(db, plan, dest, dest_xyz, k, "patience", noise)
            break
        impatient = plan.length >= impatient_at
        weight = 1.0 if impatient else p.goal_weight
        heading = reference_heading(prev_xyz, cur_xyz, dest_xyz, weight)
        widen = p.no_candidate == "widen" and widened < p.max_widenings
        choice = _choose(db, rng, cur, cur_xyz, heading, reach, p, widen, noise)
        if choice is None:
            capped = p.no_candidate == "widen" and not widen
            fallback = "widen_cap" if capped else "no_candidate"
            _final(db, plan, dest, dest_xyz, k, fallback, noise)
            break
        widened += any(label in choice.labels for label in ("widened_box", "relaxed_turn"))
        steps = _steps_to_walk(choice.rows, reach, dest, give_up_at - plan.length)
        plan.walk(choice.rows, steps)
        plan.segments.append(
            Segment(
                k=k,
                kind="explore",
                from_id=cur,
                target_id=choice.target.id,
                path=choice.rows.nodes,
                walked=choice.rows.nodes[: steps + 1],
                box=choice.box,
                reach=reach,
                heading_deg=heading,
                candidate_count=choice.candidate_count,
                window=choice.window,
                turn_limits=choice.turn_limits,
                target_distance=choice.target.distance,
                target_turn_deg=choice.target.turn_deg,
                rejected=choice.rejected,
                fallback="+".join(choice.labels + (("impatient",) if impatient else ())) or None,
            )
        )
        prev_xyz = plan.positions[-2]
        reach += p.inc
        explored += 1
    return plan
