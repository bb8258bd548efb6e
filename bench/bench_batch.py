"""Batch route planning against single requests: IIA* routes/s on Altona over HTTP (a real
`iia serve`), single POST /routes against POST /routes/batch, with 1 and 4 clients, and the
per-route floor (the route's stored segment searches, pgr_aStar alone, re-run).

Runs on a throwaway database with the Altona OSM terrain; the same start, destination and
seeds for every variant; writes its section of BENCHMARKS.md.
Usage: .venv/bin/python bench/bench_batch.py
"""

from __future__ import annotations

import json
import math
import os
import statistics
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import httpx
import psycopg

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from bench.batch_breakdown import breakdown, seen  # noqa: E402
from bench.benchlib import load_sentence, machine, write_section  # noqa: E402
from loaders.osm import load_osm  # noqa: E402
from service.batch import BatchRequest, plan_batch  # noqa: E402
from service.batch_answers import ASTAR_MANY  # noqa: E402
from service.batch_db import CachedPlannerDb  # noqa: E402
from service.batch_lockstep import Lockstep  # noqa: E402
from service.planner.queries import PlannerDb  # noqa: E402
from service.routing import RouteRequest  # noqa: E402
from tests.support.database import fresh_database  # noqa: E402
from tests.support.graphs import ensure_grid  # noqa: E402
from tests.support.service import live_service  # noqa: E402

ALTONA = ROOT / "data" / "osm" / "altona-walkable.overpass.json"
ROUTES = 64  # per client (one lockstep group of the batch)
CLIENTS = (1, 4)
ROUNDS = 3  # of every variant, interleaved; the table shows each variant's best
NOISE = {"route_noise": 0.5}  # the noisy variant (1 client): a perceived-cost model per run


def ends(conn: psycopg.Connection, tid: int) -> tuple[str, str]:
    """bench_planner's Altona pair: the south-west-most navpoint and one ~250 m from it."""
    a = conn.execute(
        "SELECT ext_id FROM iia.navpoint WHERE terrain_id = %s ORDER BY ST_X(geom) + ST_Y(geom),"
        " id LIMIT 1",
        (tid,),
    ).fetchone()
    assert a is not None
    b = conn.execute(
        "SELECT n.ext_id FROM iia.navpoint n, iia.navpoint s WHERE n.terrain_id = %s"
        " AND s.ext_id = %s AND s.terrain_id = n.terrain_id"
        " ORDER BY abs(ST_Distance(n.geom, s.geom) - 250), n.id LIMIT 1",
        (tid, a[0]),
    ).fetchone()
    assert b is not None
    return str(a[0]), str(b[0])


TIMINGS: list[tuple[float, float, float, int]] = []  # single: client ms, total, planning, queries


def single(base: str, bodies: list[dict[str, Any]]) -> list[int]:
    out = []
    with httpx.Client(timeout=300) as c:
        for body in bodies:
            t0 = time.perf_counter()
            r = c.post(f"{base}/terrains/altona/routes", json=body)
            client_ms = (time.perf_counter() - t0) * 1000
            r.raise_for_status()
            t = r.json()["timings"]
            TIMINGS.append((client_ms, t["total_ms"], t["planning_ms"], t["planning_queries"]))
            out.append(int(r.json()["run_id"]))
    return out


def load(
    base: str,
    fn: Any,
    pairs: list[tuple[str, str]],
    clients: int,
    params: dict[str, Any] | None = None,
) -> tuple[float, list[int]]:
    """routes/s of `clients` concurrent clients, each sending ROUTES routes (the i-th between
    `pairs[i % len(pairs)]`; seeds disjoint), with the IIA* `params` when given."""
    extra = {"params": params} if params else {}
    work = [
        [
            {"start": a, "destination": b, "seed": 1000 * k + s, **extra}
            for s, (a, b) in enumerate(pairs[i % len(pairs)] for i in range(ROUTES))
        ]
        for k in range(clients)
    ]
    t0 = time.perf_counter()
    with ThreadPoolExecutor(max_workers=clients) as pool:
        ids = [i for part in pool.map(lambda w: fn(base, w), work) for i in part]
    return clients * ROUTES / (time.perf_counter() - t0), ids


def distinct_pairs(conn: psycopg.Connection, tid: int, n: int) -> list[tuple[str, str]]:
    """`n` pairs of ends ~250 m apart from `n` different starts (a fixed pseudo-random pick)."""
    rows = conn.execute(
        "SELECT s.ext_id, (SELECT n.ext_id FROM iia.navpoint n WHERE n.terrain_id = s.terrain_id"
        "  ORDER BY abs(ST_Distance(n.geom, s.geom) - 250), n.id LIMIT 1)"
        " FROM iia.navpoint s WHERE s.terrain_id = %s ORDER BY md5(s.id::text) LIMIT %s",
        (tid, n),
    ).fetchall()
    return [(str(a), str(b)) for a, b in rows]


def same_routes(conn: psycopg.Connection, x: list[int], y: list[int]) -> bool:
    q = (
        "SELECT navpoints, (SELECT array_agg(s.walked::text ORDER BY s.k) FROM iia.run_segment s"
        " WHERE s.run_id = r.id) FROM iia.run r WHERE r.id = ANY(%s)"
        " ORDER BY array_position(%s, r.id)"
    )
    return conn.execute(q, (x, x)).fetchall() == conn.execute(q, (y, y)).fetchall()


def floor_ms(conn: psycopg.Connection, tid: int, run_ids: list[int]) -> dict[str, float]:
    """Per route (ms): the stored segment searches re-run one after another (`PlannerDb.astar`,
    a round trip each), and the same searches in one set-based statement (the batch's);
    and the stored segments per route."""
    db = CachedPlannerDb(conn, tid)
    segs = [
        (int(f), int(t), None if box[0] is None else tuple(box))
        for rid in run_ids
        for f, t, *box in conn.execute(
            "SELECT from_id, target_id, ST_XMin(box), ST_YMin(box), ST_XMax(box), ST_YMax(box)"
            " FROM iia.run_segment WHERE run_id = %s ORDER BY k",
            (rid,),
        ).fetchall()
    ]
    best_one, best_set = math.inf, math.inf
    for _ in range(3):
        t0 = time.perf_counter()
        for f, t, box in segs:
            PlannerDb.astar(db, f, t, box)
        best_one = min(best_one, time.perf_counter() - t0)
        t0 = time.perf_counter()
        conn.execute(
            ASTAR_MANY,
            {"q": [db.edges_sql(b) for _, _, b in segs],
             "s": [f for f, _, _ in segs], "t": [t for _, t, _ in segs]},
        ).fetchall()  # fmt: skip
        best_set = min(best_set, time.perf_counter() - t0)
    n = len(run_ids)
    return {"one": best_one * 1000 / n, "set": best_set * 1000 / n, "segments": len(segs) / n}


WALL = "POLYGON((1500 300, 1700 300, 1700 2900, 1500 2900, 1500 300))"


def round_trips(url: str, noise: float) -> dict[str, int]:
    """The statements of one lockstep group of ROUTES routes across a walled 16 × 16 grid
    (the sight lines matter), the walkers' searches (answered from the memo, or asked of
    the lockstep: `searches`, of which `sent` distinct ones ran) and sight-line tests they
    answered: a walker alone sends one statement for each."""
    ensure_grid(url, "walled", 16, 16, obstacles=[WALL])
    made: list[Lockstep] = []
    caches: list[CachedPlannerDb] = []
    routes = [
        RouteRequest.model_validate(
            {
                "start": f"g0_{k % 16}",
                "destination": f"g15_{k * 7 % 16}",
                "seed": k,
                "params": {"route_noise": noise},
            }
        )  # fmt: skip
        for k in range(ROUTES)
    ]
    with seen(Lockstep, made), seen(CachedPlannerDb, caches), psycopg.connect(url) as conn:
        list(plan_batch(conn, "walled", BatchRequest(routes=routes)))
    return dict(vars(made[0].counts)) | {"memo": caches[0].memo.hits}


BATCH_TIMINGS: list[tuple[float, float, int]] = []  # batch: total (share), planning, queries


def batch(base: str, bodies: list[dict[str, Any]]) -> list[int]:
    with httpx.Client(timeout=300) as c:
        r = c.post(f"{base}/terrains/altona/routes/batch", json={"routes": bodies})
        r.raise_for_status()
        lines = [json.loads(line) for line in r.text.splitlines()]
    for line in lines:
        t = line["timings"]
        BATCH_TIMINGS.append((t["total_ms"], t["planning_ms"], t["planning_queries"]))
    return [int(line["run_id"]) for line in lines]


# The variants: (key, label, clients, ends, IIA* params); "same": every route between the
# one pair of ends, "distinct": each route of a client between its own pair.
VARIANTS = [
    ("1", "1", 1, "same", None),
    ("4", "4", 4, "same", None),
    ("noise", "1, `route_noise` 0.5", 1, "same", NOISE),
    ("distinct", "1, 64 distinct pairs of ends", 1, "distinct", None),
]


def _fmt(ms: dict[str, float]) -> str:
    return (
        f"set statements in the database {ms['db_astar'] + ms['db_sight']:.2f} ms (segment"
        f" A* {ms['db_astar']:.2f}, sight lines {ms['db_sight']:.2f}), the Python around them"
        f" {ms['answer_py']:.2f}, the walkers' Python (planner, candidate pools, reachable"
        f" sets, hand-overs) {ms['walkers']:.2f}, storing (INSERT, COPY, external ids,"
        f" answers) {ms['store']:.2f}, COMMIT with the metric flush {ms['commit']:.2f},"
        f" NDJSON {ms['encode']:.2f}, the rest (ends, terrain cache, chunks) {ms['rest']:.2f}"
        f" = **{ms['wall']:.2f} ms** a route on one connection ({ms['halves']:.2f} ms in two"
        f" half-groups on two, `IIA_BATCH_OVERLAP`); segment searches a route: {ms['memo_hits']:.1f} answered from"
        f" the memo, {ms['asked']:.1f} asked of the lockstep, {ms['sent']:.1f} run by"
        " pgr_aStar"
    )


def _change(ms: dict[str, float]) -> str:
    """The two half-groups' time against one connection's, as a signed percentage."""
    return f"{(ms['halves'] / ms['wall'] - 1) * 100:+.0f} %"


def main() -> None:
    load_start = os.getloadavg()
    with fresh_database("iia_bench") as url:
        with psycopg.connect(url) as conn:
            load_osm(conn, "altona", ALTONA)
            conn.commit()
            row = conn.execute("SELECT id FROM iia.terrain WHERE name = 'altona'").fetchone()
            assert row is not None
            tid = int(row[0])
            a, b = ends(conn, tid)
            spread = distinct_pairs(conn, tid, 4 * ROUTES)
            row = conn.execute(
                "SELECT count(*) FROM iia.obstacle WHERE terrain_id = %s", (tid,)
            ).fetchone()
            obstacles = int(row[0]) if row else 0
        pairs = {"same": [(a, b)], "distinct": spread[:ROUTES]}
        rounds: list[dict[tuple[str, str], tuple[float, list[int]]]] = []
        with live_service(url, ready="/ready", IIA_POOL_MAX_SIZE="16") as base:
            single(base, [{"start": a, "destination": b, "seed": 0}] * 2)  # warm up
            batch(base, [{"start": a, "destination": b, "seed": 0}] * 2)
            for _ in range(ROUNDS):  # interleaved, so a burst of load hits every variant
                TIMINGS.clear()
                BATCH_TIMINGS.clear()
                res: dict[tuple[str, str], tuple[float, list[int]]] = {}
                for key, _, clients, which, params in VARIANTS:
                    res["single", key] = load(base, single, pairs[which], clients, params)
                    res["batch", key] = load(base, batch, pairs[which], clients, params)
                    if key == "1" and not rounds:
                        one = [statistics.mean(col) for col in zip(*TIMINGS, strict=True)]
                        one_batch = [
                            statistics.mean(col) for col in zip(*BATCH_TIMINGS, strict=True)
                        ]
                rounds.append(res)
        # the best round of each variant: the one least disturbed by the other work
        res = {k: (max(r[k][0] for r in rounds), rounds[0][k][1]) for k in rounds[0]}
        with psycopg.connect(url) as conn:
            identical = all(
                same_routes(conn, r["single", key][1], r["batch", key][1])
                for r in rounds
                for key, *_ in VARIANTS
            )
            floor = floor_ms(conn, tid, res["batch", "1"][1])
            floor_spread = floor_ms(conn, tid, res["batch", "distinct"][1])
        same_bodies = [{"start": a, "destination": b, "seed": s} for s in range(4 * ROUTES)]
        spread_bodies = [
            {"start": x, "destination": y, "seed": s} for s, (x, y) in enumerate(spread)
        ]
        same = breakdown(url, "altona", same_bodies)
        spread_ms = breakdown(url, "altona", spread_bodies)
        trips = {noise: round_trips(url, noise) for noise in (0.0, NOISE["route_noise"])}
    load_end = os.getloadavg()
    single_1 = res["single", "1"][0]
    lines = [
        "## Batch route planning (bench/bench_batch.py)",
        "",
        f"{machine()}; PostgreSQL 15, pgRouting; throwaway database; a real `iia serve` on"
        " 127.0.0.1, httpx clients. IIA* with the default parameters on Altona OSM (routes"
        f" ~250 m straight), {ROUTES} routes a client: single POST /terrains/altona/routes"
        " one after another, or one POST /terrains/altona/routes/batch of them (planned in"
        " lockstep on one connection, `IIA_BATCH_OVERLAP` off as by default: every walker's"
        " segment A* of a planning step in one statement, its sight lines in one more: the"
        " terrain has"
        f" {obstacles} obstacles, so {'no' if not obstacles else 'its'} sight-line"
        " statements). Rows 1-3: every route between one pair of ends (bench_planner's), as"
        " before; row 3 with route noise (perceived costs); row 4: each route between its own"
        " pair of ends (64 starts, ends ~250 m apart), where the routes share little. "
        + load_sentence(load_start, load_end),
        "",
        f"Each variant ran {ROUNDS} times, interleaved; the table shows each one's best round"
        " and the ratio of the bests, then every round's ratio.",
        "",
        "| clients | single routes/s | batch routes/s | batch / single | rounds' ratios |",
        "|---|---|---|---|---|",
    ]
    for key, label, *_ in VARIANTS:
        s, bt = res["single", key][0], res["batch", key][0]
        each = ", ".join(f"{r['batch', key][0] / r['single', key][0]:.2f}" for r in rounds)
        lines.append(f"| {label} | {s:.1f} | {bt:.1f} | **{bt / s:.2f}×** | {each} |")
    client, total, planning, queries = one  # first round's means
    b_total, _, b_queries = one_batch
    per_batch_route = 1000 / res["batch", "1"][0]
    per_spread_route = 1000 / res["batch", "distinct"][0]
    lines += [
        "",
        "Where a single route's time goes (1 client, the first round's means): client latency"
        f" {client:.1f} ms = the service's `total_ms` {total:.1f} ms (of which planning queries"
        f" {planning:.1f} ms in {queries:.1f} round trips; the rest is the ends, the stored run,"
        f" its COMMIT with the metric flush and reading it back) + {client - total:.1f} ms of"
        " HTTP, pool checkout, validation and JSON.",
        "",
        f"A batch route over HTTP (1 client, best round): {per_batch_route:.2f} ms of the"
        f" client's wall time with one pair of ends, {per_spread_route:.2f} ms with distinct"
        f" ends (first round: its share of the lockstep planning {b_total:.2f} ms,"
        f" {b_queries:.1f} planning reads a route). Where it goes, timed in-process"
        f" ({4 * ROUTES} routes, `plan_batch` on one connection so the phases can be told"
        " apart, bench/batch_breakdown.py; best of 3):",
        "",
        f"* one pair of ends: {_fmt(same)};",
        f"* distinct ends: {_fmt(spread_ms)}.",
        "",
        "The HTTP request (validation of the items, the streamed answer, the client reading"
        f" it) adds {per_batch_route - same['wall']:.2f} ms a route to the"
        " in-process time.",
        "",
        "Batch routes identical to the single routes for the same seeds (every row, the"
        f" noisy and the distinct-ends ones included): **{identical}**.",
        "",
        f"Per-route floor (the stored segments' searches, pgr_aStar on each visible box with the"
        f" batch's edge query, {floor['segments']:.1f} a route"
        f" with one pair of ends, {floor_spread['segments']:.1f} with distinct ends): one"
        f" after another (a round trip each, as a single request runs them) {floor['one']:.2f}"
        f" / {floor_spread['one']:.2f} ms a route; in one set-based statement"
        f" **{floor['set']:.2f} / {floor_spread['set']:.2f} ms a route**"
        f" ({1000 / floor['set']:.0f} / {1000 / floor_spread['set']:.0f} routes/s). The"
        f" whole batch route over HTTP is {per_batch_route / floor['set']:.1f}× /"
        f" {per_spread_route / floor_spread['set']:.1f}× that floor; with one pair of ends it"
        " can be below 1×: the walkers share searches (the memo), so the batch runs fewer"
        " than the stored segments' count.",
        "",
        f"10× the single routes/s would be {10 * single_1:.0f} routes/s, i.e."
        f" {100 / single_1:.2f} ms a batch route (1 client); the batch is"
        f" {res['batch', '1'][0] / single_1:.1f}× with one pair of ends,"
        f" {res['batch', '4'][0] / res['single', '4'][0]:.1f}× with 4 clients,"
        f" {res['batch', 'noise'][0] / res['single', 'noise'][0]:.1f}× with route noise and"
        f" {res['batch', 'distinct'][0] / res['single', 'distinct'][0]:.1f}× with distinct"
        " ends. Why not 10× everywhere: with one pair of ends the walkers ask the same"
        f" searches ({same['memo_hits']:.1f} of {same['memo_hits'] + same['asked']:.1f} a"
        " route answered from the memo), so the database does little and the batch route is"
        " its Python and its storing; with distinct ends nothing is shared and the"
        f" database's set statements take {spread_ms['db_astar']:.2f} ms of the"
        f" {spread_ms['wall']:.2f} ms of a batch route (one connection), where 10× of the"
        f" single route would leave {100 / res['single', 'distinct'][0]:.2f} ms for all of"
        f" it: the segment searches alone, set-based, are {floor_spread['set']:.2f} ms (the"
        " floor above), each pgr_aStar call running its edge query and building the box's"
        " graph anew; with route noise no search is shared either (each run perceives its"
        " own costs) and each noisy edge query computes the run's noise per edge. The"
        " rest of a batch route is the walkers' Python"
        f" ({spread_ms['walkers']:.2f} ms), storing ({spread_ms['store']:.2f} ms: the runs' INSERT"
        " with its per-row metric triggers and GeoJSON paths, the segments' COPY with its"
        " foreign-key checks) and HTTP. On one connection the database and the Python run"
        " one after the other; overlapping them in two half-groups (`IIA_BATCH_OVERLAP`)"
        f" changed the in-process time by {_change(same)} with one pair of ends and"
        f" {_change(spread_ms)} with distinct ends in this run (on these 2 cores shared with"
        " other work the change has ranged from about 30 % slower to 30 % faster between"
        " runs).",
    ]
    lines += [
        "",
        f"Round trips of one lockstep group of {ROUTES} routes across a walled 16 × 16 grid"
        " (sight lines tested; one wall with a gap at either end), against what the same"
        " walkers send alone (a statement for each segment search and each sight-line test):",
        "",
        "| route_noise | searches: from the memo, asked, run (statements) | sight-line tests"
        " (statements) | statements | alone |",
        "|---|---|---|---|---|",
    ]
    for noise, t in trips.items():
        alone = t["memo"] + t["searches"] + t["sights"]
        lines.append(
            f"| {noise:g} | {t['memo']}, {t['searches']}, {t['sent']} ({t['search_statements']})"
            f" | {t['sights']} ({t['sight_statements']}) | {t['statements']} | {alone} |"
        )
    write_section("batch", lines)
    print("\n".join(lines))


if __name__ == "__main__":
    main()
