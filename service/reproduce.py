"""The dissertation's chapter 6 experiment on a loaded UT2004 map, without human runs
(docs/algorithm.md, "Reproducing chapter 6").

Route pairs (start, destination) are drawn from the largest strongly connected component, a
distance window apart, the start on the component's perimeter as the dissertation's subjects
started (or anywhere; service/reproduce_pairs.py); IIA* with the tuned parameters of §6.2.2 plans `seeds` routes per pair and A* one;
the routes are stored as runs (categories IIA and BOT), followed by the UT2004 bot (the
`ut2004` locomotion model: the engine's acceleration, friction and 440 uu/s, the pawn's yaw
rate, Pogamut's corner switching, a sample every 250 ms; `constant` is the earlier follower
at a constant 440 uu/s) and every run is assessed against the published bands. The result sets the reproduced band shares next to
the published ones (service/stats/published.py).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import psycopg

from service.calibration.factory import RunFactory, RunSpec
from service.calibration.inmemory import RouteWalker
from service.calibration.pairs import config_pairs
from service.db import atomic, end_read
from service.errors import Conflict, InvalidInput
from service.locomotion import YAW_UNITS_PER_DEG, LocomotionParams
from service.planner.params import IIAParams
from service.reproduce_pairs import (
    DEFAULT_WINDOW_UU,
    START_RULES,
    choose_pairs,
    clip_window,
)
from service.stats.assess import assess_values
from service.stats.bands import BAND_METRICS, VALIDATED_METRICS, published_profile
from service.stats.published import PUBLISHED_SHARES
from service.terrains import UT2004_UNIT_M, find_terrain
from service.units import is_ut2004_unit

#: The UT2004 bot's walking speed (uu/s) and the pawn's default yaw rotation rate
#: (RotationRate.Yaw, rotation units per second; 65536 units per turn).
BOT_SPEED_UU_S = 440.0
BOT_YAW_RATE_DEG_S = 20000.0 / YAW_UNITS_PER_DEG
#: The tuned parameters of §6.2.2 (uu and degrees).
TUNED = {"td": 4500.0, "fov_deg": 105.0, "rl": 1500.0, "inc": 400.0}
#: The listing's rules where the service's defaults differ (Appendix B): a segment without a
#: candidate widens (`PathManager2.getTargetPointOfPath`), and the destination counts as
#: visible by its distance alone (`checkDestination`: `distanceInSpace < minDistanceToTargetVis`).
LISTING_RULES = {"no_candidate": "widen", "td_check": "distance"}
MAX_PAIRS = 50
MAX_SEEDS = 100
#: The most IIA* runs (pairs × seeds) one experiment plans.
MAX_RUNS = 1000
#: The all-four verdict's key (CD, CCD, NRD R and HRL all inside their bands).
ALL_FOUR = "all_four"


@dataclass(frozen=True)
class ReproduceOptions:
    """The experiment's size and set-up; distances in uu."""

    pairs: int = 8
    seeds: int = 20
    seed: int = 0
    #: None: the default (5,000 uu), lowered to half the map's span on smaller maps
    min_distance: float | None = None
    max_distance: float = DEFAULT_WINDOW_UU[1]
    category_prefix: str = ""
    no_candidate: str = LISTING_RULES["no_candidate"]
    td_check: str = LISTING_RULES["td_check"]
    yaw_rate_deg_s: float | None = BOT_YAW_RATE_DEG_S
    keep: bool = True
    #: ut2004: the engine-and-Pogamut bot; constant: constant speed along the polyline
    locomotion: str = "ut2004"
    #: perimeter: starts near the component's outer boundary (the dissertation's briefing,
    #: Appendix D.1); uniform: any navpoint of the component
    starts: str = "perimeter"

    def check(self) -> None:
        """Refuse sizes beyond the bounds and an empty or reversed window."""
        if not 1 <= self.pairs <= MAX_PAIRS:
            raise InvalidInput(f"pairs must be 1 to {MAX_PAIRS}", field="pairs")
        if not 1 <= self.seeds <= MAX_SEEDS:
            raise InvalidInput(f"seeds must be 1 to {MAX_SEEDS}", field="seeds")
        if self.pairs * self.seeds > MAX_RUNS:
            raise InvalidInput(
                f"pairs × seeds = {self.pairs * self.seeds} IIA* runs; at most {MAX_RUNS}",
                field="seeds",
            )
        lo = DEFAULT_WINDOW_UU[0] if self.min_distance is None else self.min_distance
        hi = self.max_distance
        if not (math.isfinite(lo) and math.isfinite(hi) and 0 <= lo < hi):
            raise InvalidInput(
                "the distance window needs 0 <= min_distance < max_distance", field="min_distance"
            )
        if self.locomotion not in ("ut2004", "constant"):
            raise InvalidInput("locomotion is ut2004 or constant", field="locomotion")
        if self.starts not in START_RULES:
            raise InvalidInput("starts is perimeter or uniform", field="starts")
        if self.no_candidate not in ("widen", "final"):
            raise InvalidInput("no_candidate is widen or final", field="no_candidate")
        if self.td_check not in ("distance", "sight"):
            raise InvalidInput("td_check is distance or sight", field="td_check")
        if len(self.category_prefix) > 50:
            raise InvalidInput("the category prefix has at most 50 characters", field="prefix")

    def category(self, base: str) -> str:
        return f"{self.category_prefix}{base}"


@dataclass(frozen=True)
class Pair:
    name: str
    start: int
    dest: int
    start_ext: str
    dest_ext: str
    distance: float


def ut2004_terrain(conn: psycopg.Connection, terrain: str) -> tuple[int, float]:
    """The terrain's id and unit_m; an error unless it is in UT2004 units."""
    found = find_terrain(conn, terrain)
    tid, unit_m = found.id, found.unit_m
    if not is_ut2004_unit(unit_m):
        raise InvalidInput(
            f"terrain {terrain!r} is not a UT2004 map: its unit is {unit_m:g} m, a UT2004 unit"
            f" is {UT2004_UNIT_M} m",
            field="terrain",
        )
    return tid, unit_m


def largest_component(conn: psycopg.Connection, tid: int) -> tuple[np.ndarray, np.ndarray]:
    """Ids and x, y of the navpoints of the terrain's largest strongly connected component
    (ties: lowest id): every start reaches every destination, whatever one-way drops the
    map has."""
    rows = conn.execute(
        "WITH c AS (SELECT * FROM iia_api.terrain_strong_components(%s)),"
        " big AS (SELECT component FROM c GROUP BY component"
        "         ORDER BY count(*) DESC, component LIMIT 1)"
        " SELECT n.id, ST_X(n.geom), ST_Y(n.geom) FROM c JOIN big USING (component)"
        " JOIN iia.navpoint n ON n.id = c.navpoint_id ORDER BY n.id",
        (tid,),
    ).fetchall()
    ids = np.array([int(r[0]) for r in rows], dtype=np.int64)
    xy = np.array([(float(r[1]), float(r[2])) for r in rows], dtype=float).reshape(-1, 2)
    return ids, xy


def store_configs(
    conn: psycopg.Connection,
    tid: int,
    drawn: Sequence[tuple[int, int, float]],
    opts: ReproduceOptions,
) -> tuple[list[Pair], list[int]]:
    """The pairs as route configurations `<prefix>ut2004-<seed>-<i>` (uniform starts) or
    `<prefix>ut2004-perimeter-<seed>-<i>` (reused when they exist with the same ends); also
    the ids of those created now. The name seeds the runs' planning and walking."""
    pairs: list[Pair] = []
    created: list[int] = []
    rule = "" if opts.starts == "uniform" else f"{opts.starts}-"
    with atomic(conn):  # all the configurations or none
        for i, (s, d, dist) in enumerate(drawn, start=1):
            name = f"{opts.category_prefix}ut2004-{rule}{opts.seed}-{i:02d}"
            row = conn.execute(
                "INSERT INTO iia.route_config (terrain_id, name, start_id, dest_id)"
                " VALUES (%s, %s, %s, %s) ON CONFLICT (terrain_id, name) DO NOTHING RETURNING id",
                (tid, name, s, d),
            ).fetchone()
            if row is not None:
                created.append(int(row[0]))
            same = conn.execute(
                "SELECT c.start_id = %s AND c.dest_id = %s, a.ext_id, b.ext_id FROM iia.route_config c"
                " JOIN iia.navpoint a ON a.id = c.start_id JOIN iia.navpoint b ON b.id = c.dest_id"
                " WHERE c.terrain_id = %s AND c.name = %s",
                (s, d, tid, name),
            ).fetchone()
            assert same is not None
            if not same[0]:
                raise Conflict(
                    f"route configuration {name!r} exists with other ends; use another"
                    " --seed or --category-prefix",
                    field="seed",
                )
            pairs.append(Pair(name, s, d, str(same[1]), str(same[2]), dist))
    return pairs, created


def clean(v: Any) -> float | None:
    """A metric value, None for SQL NULL or NaN."""
    if v is None:
        return None
    f = float(v)
    return None if math.isnan(f) else f


def band_counts(rows: Sequence[Mapping[str, Any]], category: str) -> dict[str, Any]:
    """Per band metric and for all four: runs inside, outside and unassessed, the share
    inside (of the assessed runs), and the published count of `category`."""
    profile = published_profile()
    keys = (*BAND_METRICS, ALL_FOUR)
    counts = {k: {"inside": 0, "outside": 0, "unassessed": 0} for k in keys}
    for row in rows:
        res = assess_values({m: clean(row.get(m)) for m in BAND_METRICS}, profile)
        for m in res["metrics"]:
            key = {True: "inside", False: "outside", None: "unassessed"}[m["inside"]]
            counts[m["metric"]][key] += 1
        verdict = {"human": "inside", "not human": "outside", "unknown": "unassessed"}
        counts[ALL_FOUR][verdict[res["verdict"]]] += 1
    published = PUBLISHED_SHARES.get(category, {})
    out: dict[str, Any] = {}
    for k, c in counts.items():
        assessed = c["inside"] + c["outside"]
        pub = published.get(k)
        out[k] = {
            **c,
            "runs": len(rows),
            "share": c["inside"] / assessed if assessed else None,
            "published": None
            if pub is None
            else {"inside": pub.inside, "total": pub.total, "share": pub.share, "table": pub.table},
        }
    return out


def reproduce_ut2004(
    conn: psycopg.Connection, terrain: str, opts: ReproduceOptions | None = None
) -> dict[str, Any]:
    """Run the experiment on `terrain`; the pairs, parameters and band shares as JSON-ready values."""
    opts = opts or ReproduceOptions()
    opts.check()
    tid, unit_m = ut2004_terrain(conn, terrain)
    ids, xy = largest_component(conn, tid)
    end_read(conn)
    lo, hi = clip_window(xy, opts.min_distance, opts.max_distance)
    drawn, starts = choose_pairs(terrain, ids, xy, (lo, hi), opts.pairs, opts.seed, opts.starts)
    pairs, created = store_configs(conn, tid, drawn, opts)
    loco = LocomotionParams(
        model="ut2004" if opts.locomotion == "ut2004" else "constant",
        speed_m_s=BOT_SPEED_UU_S * unit_m,
        yaw_rate_deg_s=opts.yaw_rate_deg_s,
    )
    walker = RouteWalker(loco, None, dt_ms=250)
    factory = RunFactory(conn, terrain)
    names = [p.name for p in pairs]
    params = factory.resolve(
        IIAParams.model_validate(
            {**TUNED, "no_candidate": opts.no_candidate, "td_check": opts.td_check}
        )
    )
    extra = {"experiment": "reproduce ut2004", "experiment_seed": opts.seed}
    stored: dict[str, list[int]] = {"IIA": [], "BOT": []}
    try:
        stored["IIA"] = factory.store(
            RunSpec("IIA", params, walker),
            config_pairs(conn, factory.db, opts.seeds, names),
            opts.seed,
            category=opts.category("IIA"),
            extra=extra,
        )
        stored["BOT"] = factory.store(
            RunSpec("BOT", None, walker),
            config_pairs(conn, factory.db, 1, names),
            opts.seed,
            category=opts.category("BOT"),
            extra=extra,
        )
        rows_of = _metric_rows(conn, [i for ids in stored.values() for i in ids])
        endings = route_endings(conn, stored["IIA"])
    finally:
        factory.close()
        if not opts.keep:
            every = [i for ids in stored.values() for i in ids]
            with atomic(conn):  # after rolling back an aborted transaction
                if every:
                    conn.execute("DELETE FROM iia.run WHERE id = ANY(%s)", (every,))
                if created:
                    conn.execute("DELETE FROM iia.route_config WHERE id = ANY(%s)", (created,))
    results: dict[str, Any] = {}
    for base in ("IIA", "BOT"):
        rows = [rows_of[i] for i in stored[base] if i in rows_of]
        results[base] = {
            "category": opts.category(base),
            "runs": len(rows),
            "run_ids": stored[base] if opts.keep else [],
            "bands": band_counts(rows, base),
        }
    results["IIA"]["endings"] = endings
    profile = published_profile()
    return {
        "terrain": terrain,
        "unit_m": unit_m,
        "component_navpoints": len(ids),
        "window_uu": {
            "requested": [opts.min_distance, opts.max_distance],  # min None: the default
            "used": [lo, hi],
        },
        "starts": starts.describe(),
        "pairs": [
            {
                "config": p.name,
                "start": p.start_ext,
                "destination": p.dest_ext,
                "distance_uu": p.distance,
            }
            for p in pairs
        ],  # fmt: skip
        "seeds_per_pair": opts.seeds,
        "seed": opts.seed,
        "kept": opts.keep,
        "params": params.as_dict(),
        "follow": walker.describe(),
        "bands": [
            {"metric": b.metric, "lower": b.lower, "upper": b.upper, "source": b.source}
            for b in profile.bands.values()
        ],
        "validated_metrics": list(VALIDATED_METRICS),
        "categories": results,
        "seconds": {k: round(v, 3) for k, v in factory.seconds.items()},
    }


#: How an IIA* route can end (docs/algorithm.md): its final A* ran because the destination
#: was in view within TD, or for a fallback; or an exploring segment walked onto it.
ENDINGS = ("in_sight", "reached", "no_candidate", "widen_cap", "segment_cap", "patience")
# The last segment of each run: a final A* (its fallback; none: in view) or an exploring one.
_ENDINGS = """
SELECT CASE WHEN s.kind = 'final' THEN coalesce(s.fallback, 'in_sight') ELSE 'reached' END,
       count(*), count(*) FILTER (WHERE s.k = 0)
FROM iia.run_segment s
WHERE s.run_id = ANY(%(ids)s)
  AND s.k = (SELECT max(m.k) FROM iia.run_segment m WHERE m.run_id = s.run_id)
GROUP BY 1
"""


def route_endings(conn: psycopg.Connection, run_ids: Sequence[int]) -> dict[str, dict[str, int]]:
    """Per way of ending (`ENDINGS`), how many of the runs ended so, and how many of those at
    once (their first segment the final A*: the pair's A* route)."""
    got = {e: {"runs": 0, "at_once": 0} for e in ENDINGS}
    for ending, runs, at_once in conn.execute(_ENDINGS, {"ids": list(run_ids)}).fetchall():
        got[str(ending)] = {"runs": int(runs), "at_once": int(at_once)}
    end_read(conn)
    return got


def _metric_rows(conn: psycopg.Connection, run_ids: Sequence[int]) -> dict[int, dict[str, Any]]:
    """The stored metric rows of `run_ids` (iia_api.run_metrics), by run id."""
    from psycopg.rows import dict_row

    with conn.cursor(row_factory=dict_row) as cur:
        rows = cur.execute(
            "SELECT * FROM iia_api.run_metrics WHERE run_id = ANY(%s)", (list(run_ids),)
        ).fetchall()
    end_read(conn)
    return {int(r["run_id"]): r for r in rows}
