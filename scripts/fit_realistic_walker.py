"""Refit the shipped realistic walker (data/profiles/realistic-walker.json) from scratch.

Reproducible: a throwaway database (IIA_TEST_ADMIN_URL, else the local cluster) gets the
Altona terrain and the three shipped GPS walks (data/gpx: Hamburg, Lübeck, Stockholm), each
on its trace-only terrain, cut into legs of 400 m (`service.demo_data.ensure_demo_walks`).
A fit, on a set of legs:

1. the walker and the sensor are fitted to their traces (`service.locomotion_fit`, what
   `iia fit locomotion` does);
2. `calibrate` searches IIA*'s parameters (with patience and route noise) on Altona, legs matched by
   straight line, measured with `gps`, starting from that walker, and then the walker.

How well it generalises is measured by cross-validation: the legs in --folds seeded folds;
per fold a fit on the other folds, and the realism report of A*, the dissertation's IIA*
and that fit beside the fold's legs, walks it has never seen; the folds pooled, every leg
judged once. The shipped profile is then fitted to every leg. It (IIA* parameters in
metres, locomotion, sensor), with the walks it was fitted on and the cross-validated
numbers, is written to --out (default the shipped file), and the numbers are printed as
Markdown for docs/calibration.md.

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

from bench.benchlib import machine
from service.calibrate import CalibrationOptions, calibrate
from service.calibration.inmemory import RouteWalker, measurer
from service.calibration.walks import Walk, load_walks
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
from tests.support.database import fresh_database

ROOT = Path(__file__).resolve().parent.parent
TERRAIN = "altona"
MEASUREMENT = "gps"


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
) -> tuple[RouteWalker, dict[str, Any]]:
    """The walker and sensor fitted to the traces of `run_ids` (all in metres)."""
    from service.locomotion_fit import fit_locomotion
    from service.measure.trace import load_traces

    traces = load_traces(conn, run_ids)
    fit = fit_locomotion([traces[i] for i in run_ids if i in traces], 1.0, seed=seed)
    return RouteWalker(fit.locomotion, fit.sensor), fit.report


def fit_profile(
    conn: psycopg.Connection,
    url: str,
    walks: list[str],
    train: list[Walk],
    held: list[Walk],
    budget: int,
    seed: int,
) -> tuple[ProfileBody, dict[str, Any], dict[str, Any]]:
    """Fit the walker to the `train` legs, calibrate on them (`held` held out), and store
    the result as REALISTIC_PROFILE; the profile, the calibration's fit, the walker's fit."""
    gps = measurer(conn, MEASUREMENT)
    walker, walk_fit = fit_walker(conn, [w.run_id for w in train], seed)
    opts = CalibrationOptions(
        LEG_CATEGORY,
        human_terrains=tuple(walks),
        budget=budget,
        seed=seed,
        runs_per_walk=2,
        holdout=0.0,
        heldout_runs=[w.run_id for w in held],
        start=IIAParams(patience_mode="astar"),
        max_segments=60,
        walker=walker,
        measurer=gps,
        workers=2,
    )
    result = calibrate(conn, TERRAIN, opts, connect=lambda: psycopg.connect(url))
    assert isinstance(result.walker, RouteWalker)
    body = ProfileBody(
        params=IIAParams.model_validate(result.params),
        description="The realistic walker: IIA* with patience, the human walker and a GPS"
        " sensor, fitted to the legs of the shipped GPS walks (data/gpx) on Altona;"
        " distances in metres, for real-world terrains (docs/calibration.md).",
        locomotion=result.walker.locomotion,
        sensor=result.walker.sensor,
    )
    save_profile(conn, REALISTIC_PROFILE, body)
    conn.commit()
    return body, result.fit, walk_fit


def folds_of(legs: list[Walk], k: int, seed: int) -> list[list[Walk]]:
    """`legs` in k folds of (nearly) equal size, by a seeded shuffle."""
    import random

    order = sorted(legs, key=lambda w: w.run_id)
    random.Random(seed).shuffle(order)
    return [sorted(order[i::k], key=lambda w: w.run_id) for i in range(k)]


def cross_validated(
    conn: psycopg.Connection, url: str, walks: list[str], legs: list[Walk], args: Any
) -> dict[str, Any]:
    """Every leg judged by a profile fitted without it: per fold, fit on the other folds and
    generate beside the fold's legs (A*, the dissertation's IIA*, the fold's profile); all
    folds pooled into one comparison over every leg."""
    from service.realism import compare_generators, realism_report

    humans: list[dict[str, float]] = []
    generated: dict[str, list[dict[str, float]]] = {}
    folds = folds_of(legs, args.folds, args.seed)
    for k, held in enumerate(folds):
        train = [w for w in legs if w not in held]
        fit_profile(conn, url, walks, train, held, args.budget, args.seed + k)
        found = realism_report(
            conn,
            TERRAIN,
            LEG_CATEGORY,
            [REALISTIC_PROFILE],
            human_terrains=walks,
            walks=[w.run_id for w in held],
            runs_per_walk=2,
            seed=args.seed,
            measurer=measurer(conn, MEASUREMENT),
            repeats=2,
        )
        humans += found["samples"]["humans"]
        for label, rows in found["samples"]["generated"].items():
            generated.setdefault(label, []).extend(rows)
    return compare_generators(
        LEG_CATEGORY, humans, [(g, rows, {}) for g, rows in generated.items()], seed=args.seed
    )


def table(found: dict[str, Any]) -> list[str]:
    """The comparison as Markdown, with the legs' own ceiling."""
    ceiling = found["tolerance"]["leave_one_out_all"]
    return [
        *realism_markdown(found),
        "",
        "The legs' own share inside all tolerance bands (each against the others):"
        f" {100 * ceiling:.0f} %.",
    ]


def summary(found: dict[str, Any]) -> dict[str, Any]:
    """The numbers of a comparison worth keeping with the profile."""
    return {
        "ceiling": found["tolerance"]["leave_one_out_all"],
        "generators": {
            g["generator"]: {
                "runs": g["runs"],
                "auc": g["auc"]["auc"],
                "auc_ci": [g["auc"]["lower"], g["auc"]["upper"]],
                "ks": {m: v["ks"] for m, v in g["metrics"].items()},
                "giveaway": g["giveaway"],
                "in_all_tolerance_bands": g["in_all_tolerance_bands"],
            }
            for g in found["generators"]
        },
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    ap.add_argument("--budget", type=int, default=100)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--folds", type=int, default=3, help="Cross-validation folds of the legs.")
    ap.add_argument(
        "--out", type=Path, default=ROOT / "data" / "profiles" / "realistic-walker.json"
    )
    args = ap.parse_args()
    t0 = time.perf_counter()
    with fresh_database("iia_bench") as url, psycopg.connect(url) as conn:
        walks = load(conn)
        legs = [
            w for t in walks for w in load_walks(conn, t, LEG_CATEGORY, measurer(conn, MEASUREMENT))
        ]
        cv = cross_validated(conn, url, walks, legs, args)
        # the shipped profile: fitted to every leg
        body, fit, walk_fit = fit_profile(conn, url, walks, legs, [], args.budget, args.seed)
    minutes = (time.perf_counter() - t0) / 60
    commit = subprocess.run(
        ["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True, text=True
    ).stdout.strip()
    assert body.locomotion is not None
    spec = {
        "name": REALISTIC_PROFILE,
        "description": body.description,
        "params": body.params.model_dump(exclude_none=True),
        "locomotion": body.locomotion.model_dump(),
        "sensor": None if body.sensor is None else body.sensor.model_dump(),
        "fit": {
            "fitted_on": [w.gpx.name for w in DEMO_WALKS],
            "legs": len(legs),
            "legs_m": LEG_M,
            "terrain": "the Altona extract (data/osm), pairs matched by straight line",
            "measurement": MEASUREMENT,
            "budget": args.budget,
            "seed": args.seed,
            "objective": fit["objective_train"],
            "ks": fit["ks_train"],
            "walker_fit": {k: walk_fit[k] for k in ("runs", "km", "stops", "fitted")},
            "cross_validated": {"folds": args.folds, **summary(cv)},
            "script": "scripts/fit_realistic_walker.py",
            "fitted": f"{date.today().isoformat()} (commit {commit}, {minutes:.0f} min;"
            f" {machine()})",
        },
    }
    args.out.write_text(json.dumps(spec, indent=2) + "\n", encoding="utf-8")
    print(f"wrote {args.out} in {minutes:.1f} min")
    print(json.dumps(spec["params"]), json.dumps(spec["locomotion"]), json.dumps(spec["sensor"]))
    print(f"cross-validated over {len(legs)} legs in {args.folds} folds:")
    print("\n".join(table(cv)))


if __name__ == "__main__":
    main()
