"""Start-up of the `iia` command: wall and CPU time of `iia --help` and `iia terrain list`,
against `python -c pass` (the interpreter alone) measured in the same run, and against the
CLI as it started before its imports were made lazy (the modules its command modules
imported eagerly, imported first). The forms take turns, so that a busy machine weighs on
all alike. Runs `iia` from this checkout on a throwaway database with one small terrain;
writes its section of BENCHMARKS.md.

Usage: .venv/bin/python bench/bench_cli_startup.py [--runs 15]
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import psycopg

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from bench.benchlib import machine, write_section  # noqa: E402
from loaders.navgraph import load_navgraph  # noqa: E402
from tests.support.database import fresh_database  # noqa: E402

MARK = "cli_startup"
PY = sys.executable
IIA = str(Path(PY).parent / "iia")
# What the command modules imported at start-up before (service/cli/* at the parent commit).
EAGER = (
    "import psycopg, rich.console, rich.progress, rich.table, pydantic, service.settings,"
    " service.db, service.metrics, service.terrains, loaders.bulk, loaders.observation_files;"
    " from service.cli.main import app; app()"
)
FORMS: dict[str, list[str]] = {
    "`python -c pass` (baseline)": [PY, "-c", "pass"],
    "`iia --help`": [IIA, "--help"],
    "`iia terrain list`": [IIA, "terrain", "list"],
    "`iia --help`, the previous eager imports": [PY, "-c", EAGER, "--help"],
}


def timed(cmd: list[str], env: dict[str, str]) -> tuple[float, float]:
    """Wall and CPU (user + system) seconds of one run of `cmd`."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    done = subprocess.run(cmd, env=env, cwd=ROOT, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    assert done.returncode == 0, (cmd, done.stderr[-2000:])
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--runs", type=int, default=15)
    args = parser.parse_args()
    r: dict[str, Any] = {"load": os.getloadavg()}
    with fresh_database("iia_bench") as url:
        with psycopg.connect(url) as conn:
            load_navgraph(conn, "mini-mout", ROOT / "data" / "examples" / "mini-mout.navgraph.json")
        env = dict(os.environ, IIA_DATABASE_URL=url, PYTHONPATH=str(ROOT))
        env.pop("PYTHONDONTWRITEBYTECODE", None)  # bytecode caches on, as by default
        for cmd in FORMS.values():  # warm the page cache and the bytecode caches
            timed(cmd, env)
        samples: dict[str, list[tuple[float, float]]] = {k: [] for k in FORMS}
        for _ in range(args.runs):
            for name, cmd in FORMS.items():
                samples[name].append(timed(cmd, env))
    r["rows"] = {
        name: {
            "wall": statistics.median(w for w, _ in got),
            "wall_p90": sorted(w for w, _ in got)[int(0.9 * len(got))],
            "cpu": statistics.median(c for _, c in got),
        }
        for name, got in samples.items()
    }
    write(r, args.runs)


def write(r: dict[str, Any], runs: int) -> None:
    rows = r["rows"]
    base = rows["`python -c pass` (baseline)"]
    lines = [
        "## CLI start-up (bench/bench_cli_startup.py)",
        "",
        f"{machine()}; `iia` of this checkout (bytecode caches on), on a throwaway database "
        f"with one small terrain; {runs} runs of each command, the commands taking turns. "
        "Baseline: the "
        "interpreter alone, and `iia --help` with the modules the command modules imported "
        "eagerly before (psycopg, pydantic, pydantic-settings, rich, the loaders, the "
        "metrics), both measured in the same run.",
        "",
        "| command | wall s (median / p90) | CPU s (median) | wall / `python -c pass` |",
        "|---|---|---|---|",
    ]
    for name, row in rows.items():
        lines.append(
            f"| {name} | {row['wall']:.3f} / {row['wall_p90']:.3f} | {row['cpu']:.3f} | "
            f"{row['wall'] / base['wall']:.1f}× |"
        )
    lines += [
        "",
        "Load average at the start (1, 5, 15 min): "
        f"{', '.join(f'{x:.2f}' for x in r['load'])}. The command modules import typer and "
        "the standard library only; everything else is imported inside the command that "
        "uses it (tests/test_cli_startup.py asserts which modules `import service.cli.main` "
        "leaves out).",
        "",
    ]
    write_section(MARK, lines)


if __name__ == "__main__":
    main()
