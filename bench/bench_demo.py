"""`iia demo`: its wall time by stage, against the demo it replaced, in the same run.

A throwaway database; `run_demo` with its defaults (A*, 3 runs of the dissertation's IIA*
and 10 of the realistic profile per configuration on the 8 Altona configurations, the bots
sampled once a second, the comparison with the shipped walks), timed by stage, twice (the
second time on the same database, as a user runs it again). Baseline, same run: the
workload of the demo before (one A* and 30 dissertation IIA* runs per configuration,
sampled every 250 ms, no walks) on the same 8 configurations.

Usage: .venv/bin/python bench/bench_demo.py
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path

import psycopg

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench.benchlib import machine, write_section
from service.demo import DemoOptions, run_demo
from service.planner.params import IIAParams
from service.settings import Settings
from tests.support.database import fresh_database


def main() -> None:
    load = os.getloadavg()[0]
    with fresh_database("iia_bench") as url, tempfile.TemporaryDirectory() as tmp:
        settings = Settings(database_url=url)  # type: ignore[arg-type]
        with psycopg.connect(url) as conn:
            t0 = time.perf_counter()
            new = run_demo(conn, DemoOptions(out=Path(tmp) / "new", settings=settings))
            t_new = time.perf_counter() - t0
            again = run_demo(conn, DemoOptions(out=Path(tmp) / "again", settings=settings))
            t_again = sum(again.seconds.values())
            old_opts = DemoOptions(
                out=Path(tmp) / "old",
                terrain="demo-old",
                seeds=0,
                dissertation_seeds=30,
                walks=False,
                bot_dt_ms=250,
                params=IIAParams(patience_mode="off"),
                settings=settings,
            )
            t0 = time.perf_counter()
            old = run_demo(conn, old_opts)
            t_old = time.perf_counter() - t0
            samples = conn.execute(
                "SELECT t.name, count(*) FROM iia.observation o JOIN iia.run r ON r.id = o.run_id"
                " JOIN iia.terrain t ON t.id = r.terrain_id GROUP BY t.name"
            ).fetchall()
    per: dict[str, int] = {str(k): int(v) for k, v in samples}
    stages = ", ".join(f"{k} {v:.0f} s" for k, v in new.seconds.items())
    lines = [
        "## The demo (bench/bench_demo.py)",
        "",
        f"Machine: {machine()}; load average {load:.1f} at the start (the machine is shared).",
        f"`iia demo` with its defaults ({sum(new.runs.values())} runs: {new.runs}; the walks'"
        f" comparison): **{t_new:.0f} s** ({stages}); run again on the same database"
        f" (the terrain reloaded, the walks kept) {t_again:.0f} s;"
        f" {per.get('demo-altona', 0):,} observations stored.",
        f"Baseline, same run: the demo before (one A* and 30 dissertation IIA* runs per"
        f" configuration at 250 ms, {sum(old.runs.values())} runs) **{t_old:.0f} s**"
        f" ({', '.join(f'{k} {v:.0f} s' for k, v in old.seconds.items())};"
        f" {per.get('demo-old', 0):,} observations). Ratio {t_old / t_new:.1f}x. Where the old"
        " time went: planning the wandering IIA* (about 2 s a route) and storing, measuring"
        " and drawing its millions of samples.",
    ]
    write_section("demo", lines)
    print("\n".join(lines))


if __name__ == "__main__":
    main()
