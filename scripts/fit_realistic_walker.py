"""Refit the shipped realistic walker (data/profiles/realistic-walker.json) from scratch.

Reproducible: a throwaway database (IIA_TEST_ADMIN_URL, else the local cluster) gets the
Altona terrain and the three shipped GPS walks (data/gpx: Hamburg, Lübeck, Stockholm), each
on its trace-only terrain, cut into legs of 400 m (`service.demo_data.ensure_demo_walks`).
A seeded third of the legs is held out. Then, on the other legs only:

1. the walker and the sensor are fitted to their traces (`service.locomotion_fit`, what
   `iia fit locomotion` does);
2. `calibrate` searches IIA*'s parameters (with patience) on Altona, legs matched by
   straight line, measured with `gps`, starting from that walker, and then the walker;
3. the realism report compares A*, the dissertation's IIA* and the fitted profile with the
   held-out legs, walks the fit has never seen.

The profile (IIA* parameters in metres, locomotion, sensor), with the walks it was fitted
on and the held-out numbers, is written to --out (default the shipped file), and the
numbers are printed as Markdown for docs/calibration.md.

Usage: .venv/bin/python scripts/fit_realistic_walker.py [--budget 100] [--seed 1] [--out PATH]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from datetime import date
from pathlib import Path
from typing import Any

import psycopg

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench.benchlib import machine, throwaway_database
from service.calibrate import CalibrationOptions, calibrate
from service.calibration.inmemory import RouteWalker, measurer
from service.calibration.walks import load_walks, split_walks
from service.demo_data import (
    DEMO_TERRAINS,
    DEMO_WALKS,
    LEG_CATEGORY,
    LEG_M,
    REALISTIC_PROFILE,
    ensure_demo_walks,
)
from service.planner.params import IIAParams
from service.profiles import ProfileBody, save_profile
from service.realism import realism_markdown

ROOT = Path(__file__).resolve().parent.parent
TERRAIN = "altona"
MEASUREMENT = "gps"
HOLDOUT = 1.0 / 3.0


def load(conn: psycopg.Connection) -> list[str]:
    """Altona with its configurations and the walks; the walks' terrains."""
    from loaders.configs import load_configs
    from loaders.osm import load_osm

    altona = next(d for d in DEMO_TERRAINS if d.name == TERRAIN)
    assert altona.configs is not None
    load_osm(conn, TERRAIN, altona.osm)
    load_configs(conn, TERRAIN, altona.configs)
    conn.commit()
    return ensure_demo_walks(conn)


def fit_walker(
    conn: psycopg.Connection, run_ids: list[int], seed: int
) -> tuple[Any, dict[str, Any]]:
    """The walker and sensor fitted to the traces of `run_ids` (all in metres)."""
    from service.locomotion_fit import fit_locomotion

    from service.measure.trace import load_traces

    traces = load_traces(conn, run_ids)
    fit = fit_locomotion([traces[i] for i in run_ids if i in traces], 1.0, seed=seed)
    return RouteWalker(fit.locomotion, fit.sensor), fit.report


def realism(
    conn: psycopg.Connection, walks: list[str], held: list[int], seed: int
) -> dict[str, Any]:
    from service.realism import realism_report

    return realism_report(
        conn,
        TERRAIN,
        LEG_CATEGORY,
        [REALISTIC_PROFILE],
        human_terrains=walks,
        walks=held,
        runs_per_walk=2,
        seed=seed,
        measurer=measurer(conn, MEASUREMENT),
    )


def table(found: dict[str, Any]) -> list[str]:
    """The held-out comparison as Markdown, with the legs' own ceiling."""
    ceiling = found["tolerance"]["leave_one_out_all"]
    return [
        *realism_markdown(found),
        "",
        "The held-out legs' own share inside all tolerance bands (leave-one-out):"
        f" {100 * ceiling:.0f} %.",
    ]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--budget", type=int, default=100)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument(
        "--out", type=Path, default=ROOT / "data" / "profiles" / "realistic-walker.json"
    )
    args = ap.parse_args()
    t0 = time.perf_counter()
    with throwaway_database() as url, psycopg.connect(url) as conn:
        walks = load(conn)
        gps = measurer(conn, MEASUREMENT)
        legs = [w for t in walks for w in load_walks(conn, t, LEG_CATEGORY, gps)]
        train, held = split_walks(legs, args.seed, HOLDOUT, "run")
        walker, walk_fit = fit_walker(conn, [w.run_id for w in train], args.seed)
        opts = CalibrationOptions(
            LEG_CATEGORY,
            human_terrains=tuple(walks),
            budget=args.budget,
            seed=args.seed,
            runs_per_walk=2,
            heldout_runs=[w.run_id for w in held],
            start=IIAParams(patience_mode="astar"),
            max_segments=60,
            walker=walker,
            measurer=gps,
            workers=2,
        )
        result = calibrate(conn, TERRAIN, opts, connect=lambda: psycopg.connect(url))
        assert isinstance(result.walker, RouteWalker)
        params = IIAParams.model_validate({**result.params, "patience_mode": "astar"})
        body = ProfileBody(
            params=params,
            description="The realistic walker: IIA* with patience, the human walker and a GPS"
            " sensor, fitted to the legs of the shipped GPS walks (data/gpx) on Altona;"
            " distances in metres, for real-world terrains (docs/calibration.md).",
            locomotion=result.walker.locomotion,
            sensor=result.walker.sensor,
        )
        save_profile(conn, REALISTIC_PROFILE, body)
        conn.commit()
        found = realism(conn, walks, [w.run_id for w in held], args.seed)
    minutes = (time.perf_counter() - t0) / 60
    commit = subprocess.run(
        ["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True, text=True
    ).stdout.strip()
    fit = result.fit
    spec = {
        "name": REALISTIC_PROFILE,
        "description": body.description,
        "params": params.model_dump(exclude_none=True),
        "locomotion": result.walker.locomotion.model_dump(),
        "sensor": None if result.walker.sensor is None else result.walker.sensor.model_dump(),
        "fit": {
            "fitted_on": [w.gpx.name for w in DEMO_WALKS],
            "legs_m": LEG_M,
            "legs_train": len(train),
            "legs_heldout": len(held),
            "terrain": "the Altona extract (data/osm), pairs matched by straight line",
            "measurement": MEASUREMENT,
            "budget": args.budget,
            "seed": args.seed,
            "objective_train": fit["objective_train"],
            "objective_heldout": fit["objective_heldout"],
            "ks_heldout": fit["ks_heldout"],
            "walker_fit": {k: walk_fit[k] for k in ("runs", "km", "stops", "fitted")},
            "heldout": {
                g["generator"]: {
                    "auc": g["auc"]["auc"],
                    "auc_ci": [g["auc"]["lower"], g["auc"]["upper"]],
                    "ks": {m: v["ks"] for m, v in g["metrics"].items()},
                    "giveaway": g["giveaway"],
                    "in_all_tolerance_bands": g["in_all_tolerance_bands"],
                }
                for g in found["generators"]
            },
            "heldout_ceiling": found["tolerance"]["leave_one_out_all"],
            "script": "scripts/fit_realistic_walker.py",
            "fitted": f"{date.today().isoformat()} (commit {commit}, {minutes:.0f} min; {machine()})",
        },
    }
    args.out.write_text(json.dumps(spec, indent=2) + "\n", encoding="utf-8")
    print(f"wrote {args.out} in {minutes:.1f} min")
    print(json.dumps(spec["params"]), json.dumps(spec["locomotion"]), json.dumps(spec["sensor"]))
    print("\n".join(table(found)))


if __name__ == "__main__":
    main()
