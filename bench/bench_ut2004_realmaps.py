"""`iia reproduce ut2004` on real UT2004 maps: the band shares of IIA\\* and A\\* routes on
Pogamut's navigation meshes of the game's own maps, next to the dissertation's.

The meshes are not shipped and never fetched (they are GPL-3.0; `kefik/Pogamut3`,
`Addons/UT2004/Map/UT2004NavMeshTools/04-NavMeshes/`): give a directory of `.navmesh`
files with `--dir` or the environment variable IIA_UT2004_NAVMESHES; without one the
benchmark says so and stops. Each map is loaded as `iia load navmesh` loads it with
plain-jump links and the largest strongly connected component (`--jump-gap 315 --max-drop
758 --max-climb 60.8 --largest-component`, docs/navmesh.md), then measured as
bench_ut2004_bands.py measures its generated maps (the experiment's pairs, IIA\\* with the
tuned parameters and A\\*, every route followed by `constant` and by `ut2004`, the SQL's
metrics in memory). Beyond the shares it reports what HRL depends on: the routes' lengths,
HRL's percentiles, what ends the heading runs, how blind the walkable area leaves the
navpoints (the sight model, `--sight-gap`, docs/navmesh.md) and how the IIA\\* routes ended.
Usage: .venv/bin/python bench/bench_ut2004_realmaps.py --dir DIR [--maps A,B] [--pairs 8]
[--seeds 20] [--starts perimeter,uniform] [--sight-gap W] [--params JSON]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import random
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import psycopg

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from bench.bench_ut2004_bands import (  # noqa: E402
    HRL_MIN_PATH_UU,
    KEYS,
    LABEL,
    cell,
    measure_terrain,
    published_cells,
    share_cells,
)
from bench.benchlib import machine, write_section  # noqa: E402
from loaders.navmesh import NavmeshOptions, load_navmesh  # noqa: E402
from service.measure.trace import Trace  # noqa: E402
from service.metric_catalogue import HRL_JITTER_DEG  # noqa: E402
from service.planner.params import IIAParams  # noqa: E402
from service.planner.queries import PlannerDb  # noqa: E402
from service.reproduce import ENDINGS, LISTING_RULES, TUNED, largest_component  # noqa: E402
from service.reproduce_pairs import START_RULES  # noqa: E402
from tests.support.database import fresh_database  # noqa: E402

MARK = "ut2004_realmaps"
ENV = "IIA_UT2004_NAVMESHES"
#: Plain-jump links and the largest strongly connected component (docs/navmesh.md).
OPTIONS = NavmeshOptions(jump_gap=315.0, max_drop=758.0, max_climb=60.8, largest_only=True)
HRL_BAND = (0.271, 0.884)
#: A heading change between consecutive samples above this is a corner (degrees).
TURN_DEG = 1.0
FOLLOWERS = ("constant", "ut2004")
#: The blind-navpoint share: sampled navpoints, targets per navpoint, their distances (uu:
#: the first segment's window at its widest, RL to TD), the sample's seed.
BLIND_SAMPLE, BLIND_TARGETS, BLIND_WINDOW, BLIND_SEED = 150, 100, (1500.0, 4500.0), 1


def navmesh_files(directory: Path, names: list[str]) -> list[Path]:
    """The maps to measure: `names` (file stems) in `directory`, else all its .navmesh."""
    if names:
        files = [directory / f"{n}.navmesh" for n in names]
        missing = [f.name for f in files if not f.is_file()]
        if missing:
            raise SystemExit(f"not in {directory}: {', '.join(missing)}")
        return files
    return sorted(directory.glob("*.navmesh"))


def load_map(
    conn: psycopg.Connection, path: Path, options: NavmeshOptions = OPTIONS
) -> dict[str, Any]:
    """Load one map; the loader's figures."""
    report = load_navmesh(conn, path.stem, path, options)
    c = report.counts
    return {
        "chars": path.stat().st_size,
        "polygons": c["polygons"],
        "components": c["components_before_links"],
        "links": c["links_generated"],
        "after": c["components_after_links"],
        "kept": c["polygons"] - report.dropped["polygons_outside_largest_strong_component"],
        "navpoints": c["navpoints"],
        "obstacles": c["obstacles"],
    }


def blind_share(conn: psycopg.Connection, terrain: str) -> dict[str, float]:
    """How blind the walkable area leaves a walker: of a seeded sample of the largest
    component's navpoints, the share from which none of a sample of the component's
    navpoints BLIND_WINDOW away (any direction) is in sight (`PlannerDb.visible`, the
    planner's own test; a navpoint with no navpoint at that distance, `alone`, counts as
    blind), and the median share of them in sight."""
    rng = random.Random(BLIND_SEED)
    tid = int(conn.execute("SELECT id FROM iia.terrain WHERE name = %s", (terrain,)).fetchone()[0])  # type: ignore[index]
    ids, xy = largest_component(conn, tid)
    z: dict[int, float] = dict(
        conn.execute(
            "SELECT id, ST_Z(geom) FROM iia.navpoint WHERE id = ANY(%s)", ([int(i) for i in ids],)
        ).fetchall()
    )
    db = PlannerDb(conn, tid)
    blind, alone, shares = 0, 0, []
    sample = rng.sample(range(len(ids)), min(BLIND_SAMPLE, len(ids)))
    for k in sample:
        d = np.hypot(xy[:, 0] - xy[k, 0], xy[:, 1] - xy[k, 1])
        ring = [int(j) for j in np.flatnonzero((d > BLIND_WINDOW[0]) & (d < BLIND_WINDOW[1]))]
        pick = rng.sample(ring, min(BLIND_TARGETS, len(ring)))
        points = [(int(ids[j]), (float(xy[j, 0]), float(xy[j, 1]), float(z[ids[j]]))) for j in pick]
        seen = db.visible((float(xy[k, 0]), float(xy[k, 1]), float(z[ids[k]])), points)
        shares.append(len(seen) / len(points) if points else 0.0)
        blind += not seen
        alone += not points
    conn.commit()
    return {
        "sampled": len(sample),
        "blind": blind / max(len(sample), 1),
        "alone": alone / max(len(sample), 1),
        "median_in_sight": float(np.median(shares)) if shares else math.nan,
    }


def heading_breaks(trace: Trace, jitter_deg: float, v_min: float) -> tuple[np.ndarray, np.ndarray]:
    """The turn (degrees) from the previous moving sample at every sample that starts a new
    heading run (docs/metrics.md, HRL: a run ends at the first sample whose velocity heading
    differs from the run's first by more than the jitter), and the runs' lengths S (from a
    run's first sample to the next run's, the last to the last moving sample), computed here
    on their own."""
    v = trace.v
    moving = np.linalg.norm(v, axis=1) >= v_min  # the speed in 3-D, as the metrics take it
    h = np.degrees(np.arctan2(v[moving, 1], v[moving, 0]))
    xy = trace.xyz[moving, :2]
    turns, starts = [], [0]
    if len(h):
        first = h[0]
        for i in range(1, len(h)):
            if abs((h[i] - first + 180.0) % 360.0 - 180.0) > jitter_deg:
                turns.append(abs((h[i] - h[i - 1] + 180.0) % 360.0 - 180.0))
                starts.append(i)
                first = h[i]
    ends = [*starts[1:], len(h) - 1]
    runs = [
        float(np.linalg.norm(xy[e] - xy[b])) for b, e in zip(starts, ends, strict=True) if e > b
    ]
    return np.array(turns), np.array(runs)


def break_causes(
    traces: list[Trace], rows: list[dict[str, Any]], unit_m: float
) -> dict[str, float]:
    """What starts the heading runs of `traces`: shares of corners (a turn above TURN_DEG
    from the previous sample), settling (above the jitter, up to TURN_DEG) and drift (a turn
    within the jitter from the previous sample, more than it from the run's first); the
    median number of runs per route and of samples per run; and the largest difference
    between HRL from these runs and the metrics' HRL (`rows`, the same traces in order)."""
    v_min = 0.01905 / unit_m  # 1 uu/s, as the metrics' v_min
    per_route, samples, turns, gap = [], [], [], [0.0]
    off = 0  # routes whose HRL from these runs is off the metrics' by more than 1e-9
    for tr, row in zip(traces, rows, strict=True):
        t, runs = heading_breaks(tr, HRL_JITTER_DEG, v_min)
        per_route.append(len(t) + 1)
        samples.append(len(tr.t_ms) / (len(t) + 1))
        turns.append(t)
        if len(runs) and row["hrl"] is not None and not math.isnan(row["hrl"]):
            gap.append(abs(100 * float(runs.mean()) / float(row["path_length"]) - row["hrl"]))
            off += gap[-1] > 1e-9
    every = np.concatenate(turns) if turns else np.zeros(0)
    n = max(len(every), 1)
    return {
        "corner": float((every > TURN_DEG).sum()) / n,
        "settle": float(((every > HRL_JITTER_DEG) & (every <= TURN_DEG)).sum()) / n,
        "drift": float((every <= HRL_JITTER_DEG).sum()) / n,
        "runs": float(np.median(per_route)),
        "samples_per_run": float(np.median(samples)),
        "hrl_gap": max(gap),
        "hrl_off": float(off),
    }


def hrl_sides(rows: list[dict[str, Any]]) -> tuple[int, int, int]:
    """IIA\\* routes with HRL below, inside and above the band."""
    hrl = [float(r["hrl"]) for r in rows if r["hrl"] is not None and not math.isnan(r["hrl"])]
    lo, hi = HRL_BAND
    return (sum(h < lo for h in hrl), sum(lo <= h <= hi for h in hrl), sum(h > hi for h in hrl))


def mean_run(rows: list[dict[str, Any]]) -> float:
    """The median over the routes of the mean heading run (uu): HRL × path length / 100."""
    runs = [
        float(r["hrl"]) * float(r["path_length"]) / 100
        for r in rows
        if r["hrl"] is not None and not math.isnan(r["hrl"])
    ]
    return float(np.median(runs)) if runs else math.nan


def load_flags(options: NavmeshOptions) -> str:
    """The `iia load navmesh` options the maps were loaded with."""
    o = options
    flags = "" if o.jump_gap is None else f"--jump-gap {o.jump_gap:g} "
    flags += f"--max-drop {o.max_drop:g} --max-climb {o.max_climb:g}"
    flags += " --largest-component" if o.largest_only else ""
    return flags + (f" --sight-gap {o.sight_gap:g}" if o.sight_gap else "")


def report(
    maps: dict[str, dict[str, Any]],
    by_rule: dict[str, dict[str, dict[Any, Any]]],
    pairs: int,
    seeds: int,
    n_maps: int,
    options: NavmeshOptions = OPTIONS,
    overrides: dict[str, Any] | None = None,
) -> list[str]:
    """The section: per start rule (`by_rule[rule][map]`) the maps' shares and HRL's causes."""
    rules = list(by_rule)
    sight = (
        f"with a sight gap of {options.sight_gap:g} uu (unwalkable space narrower than that "
        "does not block sight lines)"
        if options.sight_gap
        else "with no sight gap (all unwalkable space blocks sight lines)"
    )
    params = {**TUNED, **LISTING_RULES, **(overrides or {})}
    shown = ", ".join(f"{k} {v}" for k, v in params.items())
    results = by_rule[rules[0]]
    lines = [
        "## UT2004 band shares on real UT2004 maps (`bench/bench_ut2004_realmaps.py`)",
        "",
        f"Machine: {machine()}.",
        "Pogamut's navigation meshes of UT2004's own maps (`kefik/Pogamut3`, "
        "`Addons/UT2004/Map/UT2004NavMeshTools/04-NavMeshes/`, GPL-3.0, not shipped: the "
        f"benchmark reads a directory given by the user, `--dir` or {ENV}), loaded with "
        "plain-jump links and the largest strongly connected component, "
        f"{sight}: `iia load navmesh {load_flags(options)}` (docs/navmesh.md). The "
        f"experiment of `iia reproduce ut2004` ({pairs} pairs × {seeds} IIA\\* seeds, "
        f"IIA\\* parameters {shown}{'' if overrides else ' (the tuned ones and the listing rules)'}, "
        "A\\* once per pair, seed 0, the default window clipped to the map) with "
        f"each start rule ({', '.join(f'`{r}`' for r in rules)}; `perimeter`, the default, "
        "draws the start among the navpoints within 5 % of the bounding-box diagonal of the "
        "convex hull's boundary, as the dissertation's subjects started on the terrain's "
        "perimeter, Appendix D.1; `uniform` among all); every route followed by `constant` "
        "and by `ut2004`, the same routes in the same run. "
        "The dissertation's map (DM-UnrealVille, about 1,300 navpoints) is not among "
        "Pogamut's meshes.",
        "",
        "| map | file chars | polygons | pieces | links | pieces after | polygons kept "
        "| navpoints | obstacles | window (uu) | perimeter starts (farthest from the hull, uu) "
        "| blind navpoints (none that far) | median in sight |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, m in maps.items():
        lo, hi = results[name]["window"]
        per = by_rule.get("perimeter", results)[name]["starts"]
        band = "" if per["band_uu"] is None else f" ({per['farthest_from_hull_uu']:,.0f})"
        lines.append(
            f"| {name} | {m['chars']:,} | {m['polygons']:,} | {m['components']} | {m['links']} "
            f"| {m['after']} | {m['kept']:,} | {m['navpoints']:,} | {m['obstacles']:,} "
            f"| {lo:,.0f}–{hi:,.0f} | {per['navpoints']:,}{band} "
            f"| {100 * m['blind']['blind']:.0f} % ({100 * m['blind']['alone']:.0f} %) "
            f"| {100 * m['blind']['median_in_sight']:.0f} % |"
        )
    lines += [
        "",
        f"Blind navpoints: of {BLIND_SAMPLE} navpoints sampled from the largest component "
        f"(seed {BLIND_SEED}), the share from which none of {BLIND_TARGETS} sampled navpoints "
        f"{BLIND_WINDOW[0]:,.0f}–{BLIND_WINDOW[1]:,.0f} uu away (the first segment's window at "
        "its widest, any direction) is in sight (the planner's occlusion test); median in "
        "sight: the median share of them in sight; none that far: the share with no navpoint "
        "at that distance at all (counted as blind). From a blind navpoint IIA\\* has no "
        "candidate.",
    ]
    lines += [
        "",
        "IIA\\* routes inside the published bands (published: Tables 6.2–6.8, 37 runs):",
        "",
        "| map | starts | follower | runs | " + " | ".join(LABEL[k] for k in KEYS) + " |",
        "|---|---|---|---|" + "---|" * len(KEYS),
        f"| dissertation | perimeter | the Pogamut bot | 37 | {published_cells()} |",
    ]
    for rule, name, r in each(by_rule):
        for label in FOLLOWERS:
            c = r[("IIA", label)]
            lines.append(f"| {name} | {rule} | {label} | {c['hrl']['runs']} | {share_cells(c)} |")
    for rule, label, c in pooled(by_rule, "IIA"):
        lines.append(
            f"| all {n_maps} maps | {rule} | {label} | {c['hrl']['runs']} | {share_cells(c)} |"
        )
    lines += [
        "",
        f"What HRL depends on (IIA\\*): the routes at least {HRL_MIN_PATH_UU:,.0f} uu long "
        "(with `constant`, 110 uu a 250 ms sample, a shorter one cannot get below 0.884 even "
        "when every sample starts a heading run; the `ut2004` bot is slower where it "
        "accelerates and brakes, so some of its shorter routes can) and their HRL inside the "
        "band; HRL inside the band among the routes whose CD is "
        "inside its band (1.3–5.9); HRL below / inside / above the band "
        "(0.271–0.884); its 10th / 50th / 90th percentile; the planned routes' length "
        "(10th / 50th / 90th percentile) and how many of them are their pair's A\\* route "
        "(the final A\\* ran at once: the destination was in view within TD at the start, or "
        "the first segment found no candidate in sight); the "
        "mean heading run (median over the routes, HRL × path length / 100) and the route "
        "lengths for which that run puts HRL inside the band (100 × run / 0.884 to 100 × run "
        "/ 0.271); what starts the heading runs "
        f"(corner: a turn of more than {TURN_DEG:g}° from the previous sample; settling: "
        f"{HRL_JITTER_DEG}°–{TURN_DEG:g}°; drift: within {HRL_JITTER_DEG}° of the previous "
        "sample); the median heading runs per route and samples per run:",
        "",
        "| map | starts | follower | long routes | HRL inside (long) | HRL inside (CD inside) "
        "| below / inside / above | HRL p10 / p50 / p90 | length p10 / p50 / p90 (uu) "
        "| = A\\* | mean run (uu) | band's lengths (uu) | corner / settling / drift "
        "| runs per route | samples per run |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for rule, name, r in each(by_rule):
        for label in FOLLOWERS:
            long = r[("IIA-long", label)]["hrl"]
            b, i, a = hrl_sides(r[("rows", label)])
            q = " / ".join(f"{v:.3f}" for v in r[("hrl", label)])
            k = r[("causes", label)]
            shape = r["routes"]
            lengths = " / ".join(f"{v:,.0f}" for v in shape["length"])
            run = mean_run(r[("rows", label)])
            lines.append(
                f"| {name} | {rule} | {label} | {long['runs']} of {r[('IIA', label)]['hrl']['runs']} "
                f"| {cell(long)} | {cell(r[('IIA-cd', label)]['hrl'])} | {b} / {i} / {a} | {q} "
                f"| {lengths} | {shape['astar']} | {run:.0f} "
                f"| {100 * run / HRL_BAND[1]:,.0f}–{100 * run / HRL_BAND[0]:,.0f} "
                f"| {100 * k['corner']:.0f} / "
                f"{100 * k['settle']:.0f} / {100 * k['drift']:.0f} % | {k['runs']:.0f} "
                f"| {k['samples_per_run']:.1f} |"
            )
    every = [r[("causes", label)] for _, _, r in each(by_rule) for label in FOLLOWERS]
    gap, off = max(k["hrl_gap"] for k in every), sum(k["hrl_off"] for k in every)
    lines += [
        "",
        "The runs are found here on their own (`heading_breaks`); HRL computed from them "
        f"differs from the metrics' HRL by more than 1e-9 on {off:.0f} of the routes, by at "
        f"most {gap:.1e}.",
    ]
    lines += [
        "",
        "How the IIA\\* routes ended (the final segment's fallback: in sight, the destination "
        "in view within TD; reached, an exploring segment walked onto it; `no_candidate`, "
        "`widen_cap`, `segment_cap`, `patience`, docs/algorithm.md; in brackets how many of "
        "them at once, the final segment the route's first), and how many routes are their "
        "pair's A\\* route (= A\\*):",
        "",
        "| map | starts | routes | "
        + " | ".join(e.replace("_", " ") if e == "in_sight" else e for e in ENDINGS)
        + " | = A\\* |",
        "|---|---|---|" + "---|" * (len(ENDINGS) + 1),
    ]
    for rule, name, r in each(by_rule):
        ends, once = r["endings"], r["at_once"]
        cells = " | ".join(
            f"{ends.get(e, 0)}" + (f" ({once[e]})" if once.get(e) else "") for e in ENDINGS
        )
        lines.append(
            f"| {name} | {rule} | {sum(ends.values())} | {cells} | {r['routes']['astar']} |"
        )
    lines += ["", "A\\* (BOT; published: HRL 0/6, CD 1/6, CCD 2/6, NRD R 1/6):", ""]
    lines += ["| map | starts | follower | " + " | ".join(LABEL[k] for k in KEYS) + " |"]
    lines += ["|---|---|---|" + "---|" * len(KEYS)]
    for rule, name, r in each(by_rule):
        for label in FOLLOWERS:
            c = r[("BOT", label)]
            lines.append(f"| {name} | {rule} | {label} | {share_cells(c)} |")
    for rule, label, c in pooled(by_rule, "BOT"):
        lines.append(f"| all {n_maps} maps | {rule} | {label} | {share_cells(c)} |")
    lines += ["", "Seconds (planning once, then following and measuring per follower):", ""]
    for rule, name, r in each(by_rule):
        s = r["seconds"]
        lines.append(
            f"- {name}, {rule} starts: load {r['load_s']:.1f} s, planning {r['planning_s']:.1f} s;"
            f" IIA\\* ut2004 following and measuring {s[('IIA', 'ut2004')]:.1f} s"
        )
    return lines


def pooled(
    by_rule: dict[str, dict[str, dict[Any, Any]]], base: str
) -> list[tuple[str, str, dict[str, dict[str, int]]]]:
    """Per rule and follower the counts of `base`'s routes summed over the maps."""
    out = []
    for rule, maps in by_rule.items():
        for label in FOLLOWERS:
            c = {k: {"inside": 0, "outside": 0, "runs": 0} for k in KEYS}
            for r in maps.values():
                for k in KEYS:
                    for f in ("inside", "outside", "runs"):
                        c[k][f] += r[(base, label)][k][f]
            out.append((rule, label, c))
    return out


def each(by_rule: dict[str, dict[str, dict[Any, Any]]]) -> list[tuple[str, str, dict[Any, Any]]]:
    """(rule, map, result) in map order, the rules of a map together."""
    maps = next(iter(by_rule.values()))
    return [(rule, name, by_rule[rule][name]) for name in maps for rule in by_rule]


def iia_overrides(text: str) -> dict[str, Any]:
    """`--params`: a JSON object of IIA\\* parameters, checked by IIAParams over the tuned ones."""
    try:
        given = json.loads(text)
    except json.JSONDecodeError as exc:
        raise SystemExit(f"--params is not JSON: {exc}") from exc
    if not isinstance(given, dict):
        raise SystemExit("--params must be a JSON object of IIA* parameters")
    try:
        IIAParams.model_validate({**TUNED, **LISTING_RULES, **given})
    except ValueError as exc:
        raise SystemExit(f"--params: {exc}") from exc
    return given


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--dir", default=os.environ.get(ENV), help=f"default: ${ENV}")
    parser.add_argument("--maps", default="", help="file stems, comma-separated; default all")
    parser.add_argument("--pairs", type=int, default=8)
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument(
        "--starts", default="perimeter,uniform", help="start rules, comma-separated"
    )
    parser.add_argument(
        "--sight-gap", type=float, default=0.0, help="iia load navmesh --sight-gap (uu)"
    )
    parser.add_argument("--params", default="{}", help="IIA* parameters (JSON) over the tuned ones")
    args = parser.parse_args()
    options = dataclasses.replace(OPTIONS, sight_gap=args.sight_gap)
    overrides = iia_overrides(args.params)
    rules = [r for r in args.starts.split(",") if r]
    if not rules or any(r not in START_RULES for r in rules):
        raise SystemExit(f"--starts takes {', '.join(START_RULES)} (comma-separated)")
    if not args.dir or not Path(args.dir).is_dir():
        print(f"no directory of UT2004 navmeshes (--dir or {ENV}): skipped")
        return
    files = navmesh_files(Path(args.dir), [m for m in args.maps.split(",") if m])
    maps: dict[str, dict[str, Any]] = {}
    by_rule: dict[str, dict[str, dict[Any, Any]]] = {rule: {} for rule in rules}
    with fresh_database("iia_bench") as url, psycopg.connect(url) as conn:
        for path in files:
            conn.autocommit = True
            t0 = time.perf_counter()
            maps[path.stem] = load_map(conn, path, options)
            load_s = time.perf_counter() - t0
            conn.autocommit = False
            maps[path.stem]["blind"] = blind_share(conn, path.stem)
            for rule in rules:
                r = measure_terrain(conn, path.stem, args.pairs, args.seeds, rule, overrides)
                r["load_s"] = load_s
                for label in FOLLOWERS:
                    r[("causes", label)] = break_causes(
                        r[("traces", label)], r[("rows", label)], 0.01905
                    )
                    del r[("traces", label)]  # the traces of one rule at a time in memory
                by_rule[rule][path.stem] = r
                conn.rollback()
    lines = report(maps, by_rule, args.pairs, args.seeds, len(files), options, overrides)
    write_section(MARK, lines)
    print("\n".join(lines))


if __name__ == "__main__":
    main()
