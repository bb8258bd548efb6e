"""The user's guide works as written: every `sh` block of docs/guide.md runs, in order,
against a live `iia serve` on a fresh database (its own, so run ids start at 1)."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from bench.benchlib import live_service
from service import PROJECT_DIR
from tests.conftest import fresh_database

GUIDE = PROJECT_DIR / "docs" / "guide.md"
DOC_URL = "http://127.0.0.1:8000"


def guide_commands(text: str) -> list[str]:
    """The commands of the `sh` blocks, in order (comments and blank lines dropped)."""
    commands = []
    for block in re.findall(r"^```sh\n(.*?)^```", text, flags=re.S | re.M):
        for line in block.splitlines():
            if line.strip() and not line.lstrip().startswith("#"):
                commands.append(line.strip())
    return commands


@pytest.fixture(scope="module")
def live() -> Iterator[tuple[str, dict[str, str]]]:
    """A fresh database and `iia serve` on a free port; yields (base URL, environment)."""
    with fresh_database("iia_guide") as url:
        env = dict(os.environ, IIA_DATABASE_URL=url)
        env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
        with live_service(url, timeout_s=30) as base:
            yield base, env


def test_guide_has_the_documented_examples() -> None:
    commands = guide_commands(GUIDE.read_text())
    assert any(c.startswith("curl") for c in commands)
    assert any(c.startswith("iia route") for c in commands)
    assert any(c.startswith("psql") for c in commands)
    # every CLI command the guide uses exists
    tops = {c.split()[1] for c in commands if c.startswith("iia ")}
    assert {"load", "build", "route", "follow", "metrics", "stats", "assess", "report"} <= tops


def test_every_guide_example_runs(live: tuple[str, dict[str, str]]) -> None:
    base, env = live
    outputs: dict[str, str] = {}
    for command in guide_commands(GUIDE.read_text()):
        run = command.replace(DOC_URL, base)
        done = subprocess.run(
            ["bash", "-c", run],
            env=env,
            cwd=PROJECT_DIR,
            capture_output=True,
            text=True,
            timeout=600,
        )
        assert done.returncode == 0, f"{command}\n{done.stdout[-2000:]}\n{done.stderr[-2000:]}"
        outputs[command] = done.stdout
        if command.startswith("curl"):
            json.loads(done.stdout)  # every API answer is JSON
    # the run ids the guide refers to are the runs it created
    first = next(o for c, o in outputs.items() if "--algorithm astar --json" in c)
    assert json.loads(first)["run_id"] == 1
    upload = next(o for c, o in outputs.items() if "runs/8/observations" in c)
    assert "8" in upload
    metrics = next(o for c, o in outputs.items() if c.endswith("/runs/6/metrics"))
    assert json.loads(metrics)["cd"] >= 1.0
    # the walkers' section follows the runs it planned: a pedestrian on Altona, then the
    # profile's walk and sensor
    assert json.loads(outputs["iia follow --run 10 --seed 1"])["model"] == "human"
    named = next(o for c, o in outputs.items() if "runs/12/follow" in c and '{"seed": 1}' in c)
    assert json.loads(named)["profile"] == "altona-walker" and json.loads(named)["sensor"]
