"""Band shares of `iia reproduce ut2004` with the earlier follower (constant 440 uu/s along
the polyline) and with the `ut2004` locomotion model, on the same routes in the same run.

Terrains: generated navmesh grids at UT2004 scale (tests/navmesh_maps.py, cells of 750 uu;
15 × 15 has about the navpoints of DM-UnrealVille), the shipped UT2004-style example map
(data/examples/mini-mout.navgraph.json), and a generated village built as the dissertation
built its maps' graphs (§4.2.3): a hexagonal pathnode grid (`iia build hexgrid`, 450 uu
apart, 60 uu from every wall) around 16 buildings on a 16,000 uu square, about the size and
navpoint count of DM-UnrealVille; `village` keeps the buildings as sight obstacles,
`village-open` drops them, as a navgraph loaded from a game dump has none. Per terrain the experiment's pairs are drawn as
`iia reproduce ut2004 --starts uniform` draws them (service/reproduce_pairs.py; its section
was measured before the perimeter start rule), IIA* plans `--seeds` routes per pair
with the tuned parameters and A* one; each route is followed by both walkers (the plans are
cached, so both walk the same polylines) and measured in memory with the SQL's metrics.
Usage: .venv/bin/python bench/bench_ut2004_bands.py [--pairs 8] [--seeds 20] [--grids 15,30]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from collections import Counter
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import psycopg

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from bench.benchlib import machine, write_section  # noqa: E402
from loaders.hexgrid import build_hexgrid  # noqa: E402
from loaders.navgraph import load_navgraph  # noqa: E402
from loaders.navmesh import load_navmesh  # noqa: E402
from service.calibration.factory import RunFactory, RunSpec  # noqa: E402
from service.calibration.inmemory import Measurer, RouteWalker  # noqa: E402
from service.calibration.pairs import Pair, config_pairs  # noqa: E402
from service.locomotion import LocomotionParams  # noqa: E402
from service.planner.iia import Plan  # noqa: E402
from service.planner.params import IIAParams, ResolvedParams  # noqa: E402
from service.reproduce import (  # noqa: E402
    ALL_FOUR,
    BOT_SPEED_UU_S,
    BOT_YAW_RATE_DEG_S,
    LISTING_RULES,
    TUNED,
    ReproduceOptions,
    band_counts,
    largest_component,
    store_configs,
)
from service.reproduce_pairs import clip_window, draw_pairs, start_candidates  # noqa: E402
from service.stats.published import PUBLISHED_SHARES  # noqa: E402
from service.units import UT2004_UNIT_M  # noqa: E402
from tests.support.database import fresh_database  # noqa: E402
from tests.support.navmesh_maps import grid_mesh, write_pogamut  # noqa: E402
from tests.support.terrains import insert_terrain  # noqa: E402

MARK = "ut2004_bands"
KEYS = ("cd", "ccd", "nrd_r", "hrl", ALL_FOUR)
LABEL = {"cd": "CD", "ccd": "CCD", "nrd_r": "NRD R", "hrl": "HRL", ALL_FOUR: "all four"}
#: HRL ≤ 0.884 needs a path of at least 100 × 110 uu / 0.884 even when every sample starts a
#: heading run (110 uu: 440 uu/s × 250 ms), so shorter routes cannot fall inside the band.
HRL_MIN_PATH_UU = 100 * BOT_SPEED_UU_S * 0.25 / 0.884
CD_BAND = (1.3, 5.9)


def walkers() -> dict[str, RouteWalker]:
    speed, yaw = BOT_SPEED_UU_S * UT2004_UNIT_M, BOT_YAW_RATE_DEG_S
    return {
        model: RouteWalker(
            LocomotionParams(model=model, speed_m_s=speed, yaw_rate_deg_s=yaw), None, 250
        )
        for model in ("constant", "ut2004")
    }


def load_terrains(conn: psycopg.Connection, grids: list[int], tmp: Path) -> list[str]:
    names = []
    for n in grids:
        name = f"grid{n}"
        load_navmesh(conn, name, write_pogamut(tmp / f"{name}.navmesh", grid_mesh(n)))
        names.append(name)
    load_navgraph(conn, "mini-mout", ROOT / "data/examples/mini-mout.navgraph.json")
    names.append("mini-mout")
    for name, keep in (("village", True), ("village-open", False)):
        load_village(conn, name, keep_obstacles=keep)
        names.append(name)
    return names


#: The village: a square of this side (uu) in cells × cells blocks, one building each.
VILLAGE_SIZE_UU, VILLAGE_CELLS = 16_000.0, 4
VILLAGE_SPACING_UU, VILLAGE_CLEARANCE_UU = 450.0, 60.0


def load_village(conn: psycopg.Connection, name: str, *, keep_obstacles: bool) -> None:
    """A village of rectangular buildings (35–70 % of their block's side, placed at random
    in it, seed 5) and the hexagonal pathnode grid around them (§4.2.3)."""
    rng = np.random.default_rng(5)
    tid, _ = insert_terrain(conn, name)
    side = VILLAGE_SIZE_UU / VILLAGE_CELLS
    for i in range(VILLAGE_CELLS):
        for j in range(VILLAGE_CELLS):
            w, h = rng.uniform(0.35, 0.7, 2) * side
            x0 = i * side + rng.uniform(0.1 * side, 0.9 * side - w)
            y0 = j * side + rng.uniform(0.1 * side, 0.9 * side - h)
            conn.execute(
                "INSERT INTO iia.obstacle (terrain_id, ext_id, geom)"
                " VALUES (%s, %s, ST_Multi(ST_MakeEnvelope(%s, %s, %s, %s, 0)))",
                (tid, f"building/{i}/{j}", x0, y0, x0 + w, y0 + h),
            )
    # the grid's extent: two corner navpoints, replaced by the grid
    conn.execute(
        "INSERT INTO iia.navpoint (terrain_id, ext_id, kind, geom) VALUES"
        " (%s, 'corner/0', 'pathnode', ST_MakePoint(0, 0, 0)),"
        " (%s, 'corner/1', 'pathnode', ST_MakePoint(%s, %s, 0))",
        (tid, tid, VILLAGE_SIZE_UU, VILLAGE_SIZE_UU),
    )
    build_hexgrid(conn, name, VILLAGE_SPACING_UU, clearance=VILLAGE_CLEARANCE_UU)
    if not keep_obstacles:
        conn.execute("DELETE FROM iia.obstacle WHERE terrain_id = %s", (tid,))


class EndingFactory(RunFactory):
    """A run factory that notes how each IIA* plan ended, as it plans (so nothing is
    planned twice): the final segment's fallback (None: the destination in view within TD;
    `reached`: an exploring segment walked onto the destination), and of them how many at
    once (the final segment the route's first: the pair's A* route)."""

    def __init__(self, conn: psycopg.Connection, terrain: str) -> None:
        super().__init__(conn, terrain)
        self.endings: Counter[str] = Counter()
        self.at_once: Counter[str] = Counter()

    def plan(self, pair: Pair, params: ResolvedParams | None, seed: int) -> Plan:
        plan = super().plan(pair, params, seed)
        if params is not None:
            last = plan.segments[-1] if plan.segments else None
            ending = "reached" if last is None or last.kind != "final" else last.fallback
            self.endings[ending or "in_sight"] += 1
            self.at_once[ending or "in_sight"] += len(plan.segments) == 1
        return plan


def measure_terrain(
    conn: psycopg.Connection,
    terrain: str,
    pairs: int,
    seeds: int,
    starts: str = "uniform",
    overrides: Mapping[str, Any] | None = None,
) -> dict[Any, Any]:
    """The experiment on `terrain` (`starts`: the start rule; this benchmark's section was
    measured with uniform starts; `overrides`: IIA* parameters over the tuned ones), each
    route followed by both walkers; `endings` counts how the IIA* plans ended."""
    opts = ReproduceOptions(pairs=pairs, seeds=seeds, starts=starts)
    tid = int(conn.execute("SELECT id FROM iia.terrain WHERE name = %s", (terrain,)).fetchone()[0])  # type: ignore[index]
    ids, xy = largest_component(conn, tid)
    conn.commit()
    lo, hi = clip_window(xy, None, opts.max_distance)
    pool = start_candidates(xy, starts)
    configs, _ = store_configs(conn, tid, draw_pairs(ids, xy, pairs, 0, lo, hi, pool), opts)
    names = [c.name for c in configs]
    factory = EndingFactory(conn, terrain)
    iia = {**TUNED, **LISTING_RULES, **(overrides or {})}
    params = factory.resolve(IIAParams.model_validate(iia))
    out: dict[Any, Any] = {"navpoints": len(ids), "window": (lo, hi), "seconds": {}}
    out["starts"] = pool.describe()
    measurer = Measurer()
    for base, gen_params, runs in (("IIA", params, seeds), ("BOT", None, 1)):
        todo = config_pairs(conn, factory.db, runs, names)
        ends = [(p.start_xyz, p.dest_xyz) for p in todo]
        for label, walker in walkers().items():
            t0 = time.perf_counter()
            traces = factory.traces(RunSpec(base, gen_params, walker), todo, 0)
            rows = measurer.batch(traces, ends, factory.units.unit_m)
            out["seconds"][(base, label)] = time.perf_counter() - t0
            out[(base, label)] = band_counts(rows, base)
            if base == "IIA":
                long = [r for r in rows if float(r["path_length"]) >= HRL_MIN_PATH_UU]
                out[("IIA-long", label)] = band_counts(long, base)
                cd_in = [
                    r for r in rows if r["cd"] is not None and CD_BAND[0] <= r["cd"] <= CD_BAND[1]
                ]
                out[("IIA-cd", label)] = band_counts(cd_in, base)
                hrl = [float(r["hrl"]) for r in rows if r["hrl"] is not None]
                out[("hrl", label)] = [float(q) for q in np.percentile(hrl, [10, 50, 90])]
                out[("rows", label)], out[("traces", label)] = rows, traces
    out["planning_s"] = factory.seconds["planning"]
    out["routes"] = route_shapes(factory, conn, params, seeds, names)
    out["endings"], out["at_once"] = dict(factory.endings), dict(factory.at_once)
    factory.close()
    return out


def route_shapes(
    factory: RunFactory, conn: psycopg.Connection, params: Any, seeds: int, names: list[str]
) -> dict[str, Any]:
    """The IIA\\* routes' planned lengths (uu: 10th / 50th / 90th percentile) and how many of
    them are their pair's A\\* route (the final A\\* at once: the destination in view within TD
    at the start, or no candidate for the first segment), from the plans' cache."""
    iia = config_pairs(conn, factory.db, seeds, names)
    ends = config_pairs(conn, factory.db, 1, names)
    bot = dict(zip((p.config for p in ends), factory.polylines(ends, None, 0), strict=True))
    paths = factory.polylines(iia, params, 0)
    lengths = [float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum()) for path in paths]
    same = sum(
        bot[p.config].shape == path.shape and bool(np.allclose(bot[p.config], path))
        for p, path in zip(iia, paths, strict=True)
    )
    return {"length": [float(q) for q in np.percentile(lengths, [10, 50, 90])], "astar": same}


def cell(c: dict[str, Any]) -> str:
    total = c["inside"] + c["outside"]
    return f"{c['inside']}/{total} ({100 * c['inside'] / total:.0f} %)" if total else "—"


def share_cells(counts: dict[str, Any]) -> str:
    """The band shares of `band_counts` as table cells, in KEYS order."""
    return " | ".join(cell(counts[k]) for k in KEYS)


def published_cells() -> str:
    """The dissertation's IIA* shares (Tables 6.2–6.8) as table cells, in KEYS order."""
    pub = PUBLISHED_SHARES["IIA"]
    return " | ".join(
        f"{pub[k].inside}/{pub[k].total} ({100 * pub[k].share:.0f} %)" if k in pub else "—"
        for k in KEYS
    )


def report(results: dict[str, dict[Any, Any]], pairs: int, seeds: int) -> list[str]:
    lines = [
        "## UT2004 locomotion and the band shares (`bench/bench_ut2004_bands.py`)",
        "",
        f"Machine: {machine()}.",
        f"`iia reproduce ut2004`'s experiment ({pairs} pairs × {seeds} IIA\\* seeds, tuned "
        "parameters and the listing's rules: no candidate widens, the destination is in view "
        "within TD by its distance alone; A\\* once per pair, seed 0) on each terrain; every route followed by the "
        "earlier follower (`constant`, 440 uu/s along the polyline, instant velocity turns) "
        "and by the `ut2004` model, the same routes in the same run, measured with the "
        "SQL's metrics in memory. Published: IIA\\* Tables 6.2–6.8 (37 runs).",
        "",
        "| terrain | navpoints | runs | follower | " + " | ".join(LABEL[k] for k in KEYS) + " |",
        "|---|---|---|---|" + "---|" * len(KEYS),
        f"| dissertation | | 37 | the Pogamut bot | {published_cells()} |",
    ]
    for name, r in results.items():
        for label in ("constant", "ut2004"):
            c = r[("IIA", label)]
            lines.append(
                f"| {name} | {r['navpoints']:,} | {c['hrl']['runs']} | {label} | {share_cells(c)} |"
            )
    lines += [
        "",
        f"Routes whose path is at least {HRL_MIN_PATH_UU:,.0f} uu (HRL ≤ 0.884 needs that even "
        "when every 250 ms sample starts a heading run), HRL inside the band:",
        "",
        "| terrain | routes | constant | ut2004 |",
        "|---|---|---|---|",
    ]
    for name, r in results.items():
        a, b = r[("IIA-long", "constant")]["hrl"], r[("IIA-long", "ut2004")]["hrl"]
        lines.append(f"| {name} | {a['runs']} | {cell(a)} | {cell(b)} |")
    lines += ["", "Routes whose CD is inside its band (1.3–5.9), HRL inside the band:", ""]
    lines += ["| terrain | routes | constant | ut2004 |", "|---|---|---|---|"]
    for name, r in results.items():
        a, b = r[("IIA-cd", "constant")]["hrl"], r[("IIA-cd", "ut2004")]["hrl"]
        lines.append(f"| {name} | {a['runs']} | {cell(a)} | {cell(b)} |")
    lines += ["", "IIA\\* HRL, 10th / 50th / 90th percentile (band 0.271–0.884):", ""]
    for name, r in results.items():
        q = {k: " / ".join(f"{v:.3f}" for v in r[("hrl", k)]) for k in ("constant", "ut2004")}
        lines.append(f"- {name}: constant {q['constant']}; ut2004 {q['ut2004']}")
    lines += ["", "A\\* (BOT; published: HRL 0/6, CD 1/6, CCD 2/6, NRD R 1/6):", ""]
    lines += ["| terrain | follower | " + " | ".join(LABEL[k] for k in KEYS) + " |"]
    lines += ["|---|---|" + "---|" * len(KEYS)]
    for name, r in results.items():
        for label in ("constant", "ut2004"):
            c = r[("BOT", label)]
            lines.append(f"| {name} | {label} | {share_cells(c)} |")
    lines += ["", "Seconds (planning once, then following and measuring per follower):", ""]
    for name, r in results.items():
        s = r["seconds"]
        lines.append(
            f"- {name}: planning {r['planning_s']:.1f} s; IIA\\* constant "
            f"{s[('IIA', 'constant')]:.1f} s (includes planning), ut2004 "
            f"{s[('IIA', 'ut2004')]:.1f} s"
        )
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--pairs", type=int, default=8)
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--grids", default="15,30")
    args = parser.parse_args()
    grids = [int(g) for g in args.grids.split(",") if g]
    with fresh_database("iia_bench") as url, psycopg.connect(url, autocommit=True) as conn:
        with tempfile.TemporaryDirectory() as tmp:
            names = load_terrains(conn, grids, Path(tmp))
        conn.autocommit = False
        results = {n: measure_terrain(conn, n, args.pairs, args.seeds) for n in names}
    lines = report(results, args.pairs, args.seeds)
    write_section(MARK, lines)
    print("\n".join(lines))


if __name__ == "__main__":
    main()
