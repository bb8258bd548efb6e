"""The `iia` command starts fast because its modules import typer and the standard library
only: which modules an import of the CLI, and `iia --help`, leave out (values, not timings;
the times are in BENCHMARKS.md, bench/bench_cli_startup.py)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from service.db import make_pool, translate_errors
from service.errors import Unavailable
from service.settings import Settings

ROOT = Path(__file__).resolve().parent.parent

#: Imported by the commands that need them, never at start-up.
HEAVY = {
    "numpy", "scipy", "matplotlib", "sklearn", "statsmodels", "pandas", "networkx", "shapely",
    "pyproj", "osmium", "defusedxml", "fastapi", "starlette", "uvicorn", "httpx", "psycopg",
    "psycopg_pool", "pydantic", "pydantic_settings", "rich", "loaders",
}  # fmt: skip
#: Our own modules that pull the database driver or the settings in.
OWN = {"service.db", "service.settings", "service.localdb", "service.terrains",
       "service.metrics", "service.routing", "service.runs"}  # fmt: skip

PROBE = """
import json, sys
{setup}
print(json.dumps(sorted(sys.modules)), file=sys.__stderr__)
"""


def modules_after(setup: str, *args: str) -> set[str]:
    """The modules a fresh interpreter holds after running `setup`."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    done = subprocess.run(
        [sys.executable, "-c", PROBE.format(setup=setup), *args],
        env=env, cwd=ROOT, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-2000:]
    return set(json.loads(done.stderr.strip().splitlines()[-1]))


def test_importing_the_cli_imports_nothing_heavy() -> None:
    loaded = modules_after("import service.cli.main")
    assert "service.cli.main" in loaded and "typer" in loaded
    assert {m.split(".")[0] for m in loaded} & HEAVY == set()
    assert loaded & OWN == set()


def test_help_imports_nothing_heavy_either() -> None:
    """`iia --help` renders with rich, and needs nothing else."""
    setup = (
        "sys.argv = ['iia', '--help']\nfrom service.cli.main import app\n"
        "try:\n    app()\nexcept SystemExit:\n    pass"
    )
    loaded = modules_after(setup)
    assert {m.split(".")[0] for m in loaded} & (HEAVY - {"rich"}) == set()
    assert loaded & OWN == set()


def test_terrain_list_is_a_plain_aligned_table(database_url: str) -> None:
    """`iia terrain list` prints columns aligned by spaces (no rich table to import)."""
    from typer.testing import CliRunner

    from service.cli.main import app
    from tests.support.graphs import ensure_grid

    ensure_grid(database_url, "startup-grid", 4, 3)
    out = CliRunner().invoke(app, ["terrain", "list"]).stdout.splitlines()
    assert out[0].split() == ["name", "srid", "unit_m", "navpoints", "reachspecs", "obstacles",
                              "configs"]  # fmt: skip
    row = next(line for line in out if line.startswith("startup-grid "))
    assert row.split() == ["startup-grid", "0", "0.01905", "12", "17", "0", "0"]
    assert len({len(line) for line in out if line.strip()}) == 1  # right-aligned numbers


def test_a_database_command_imports_the_driver_and_no_more(database_url: str) -> None:
    """`iia terrain list` needs psycopg and the settings; not the service's pool, the web
    framework or the numeric stack."""
    setup = (
        "sys.argv = ['iia', 'terrain', 'list']\nfrom service.cli.main import app\n"
        "try:\n    app()\nexcept SystemExit:\n    pass"
    )
    loaded = modules_after(setup)
    assert {"psycopg", "pydantic_settings", "service.db"} <= loaded
    top = {m.split(".")[0] for m in loaded}
    assert top & {"psycopg_pool", "fastapi", "starlette", "uvicorn", "numpy", "scipy",
                  "matplotlib", "sklearn", "statsmodels", "shapely", "pyproj", "rich"} == set()  # fmt: skip


def test_the_pools_timeout_is_still_a_503_at_capacity(settings: Settings) -> None:
    """service.db imports psycopg_pool only to make a pool; its timeout still maps to 503."""
    busy = settings.model_copy(update={"pool_min_size": 1, "pool_max_size": 1,
                                       "pool_timeout_s": 0.2})  # fmt: skip
    pool = make_pool(busy)
    pool.open(wait=True)
    try:
        with pool.connection(), pytest.raises(Unavailable) as raised, translate_errors():
            with pool.connection():
                pass
        assert raised.value.message == "the service is at capacity; retry shortly"
        assert raised.value.details == {"retry_after": 2}
    finally:
        pool.close()
