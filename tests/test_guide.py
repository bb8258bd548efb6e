"""The user's guide works as written: every `sh` block of docs/guide.md runs, in order and in
one shell (run ids go from command to command in shell variables), against a live
`iia serve` — on a fresh database, and on a used one: after `iia up` and runs of its own,
whose observations the guide must leave alone (a hard-coded run id once re-followed one)."""

from __future__ import annotations

import json
import os
import re
import shlex
import subprocess
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import psycopg
import pytest

from tests.support.database import fresh_database
from tests.support.service import live_service

ROOT = Path(__file__).resolve().parent.parent
GUIDE = ROOT / "docs" / "guide.md"
DOC_URL = "http://127.0.0.1:8000"
ASSIGN = re.compile(r"^([A-Z_][A-Z0-9_]*)=\$\(")
#: Observation count and the sum of sample times, per run: what following would change.
SAMPLES = """SELECT r.id, count(o.seq), coalesce(sum(o.t_ms), 0) FROM iia.run r
LEFT JOIN iia.observation o ON o.run_id = r.id GROUP BY r.id ORDER BY r.id"""


def guide_commands(text: str) -> list[str]:
    """The commands of the `sh` blocks, in order (comments and blank lines dropped)."""
    commands = []
    for block in re.findall(r"^```sh\n(.*?)^```", text, flags=re.S | re.M):
        for line in block.splitlines():
            if line.strip() and not line.lstrip().startswith("#"):
                commands.append(line.strip())
    return commands


@dataclass
class Step:
    command: str
    out: str
    value: str | None  # what an assignment `VAR=$(…)` stored


def run_guide(base: str, env: dict[str, str], tmp: Path) -> list[Step]:
    """All commands in one bash, each one's output in its own file; stops at the first
    command that fails, naming it."""
    commands = guide_commands(GUIDE.read_text())
    lines = ["set -euo pipefail"]
    for i, command in enumerate(commands):
        run = command.replace(DOC_URL, base)
        # `&&`: the group's status is the assignment's, not the printf's
        show = f' && printf "%s\\n" "${m.group(1)}"' if (m := ASSIGN.match(command)) else ""
        lines.append(
            f"{{ {run}{show}\n}} > {tmp}/{i}.out 2> {tmp}/{i}.err"
            f" || {{ echo {shlex.quote(command)} >&2; cat {tmp}/{i}.err >&2; exit 1; }}"
        )
    done = subprocess.run(
        ["bash", "-c", "\n".join(lines)],
        env=env, cwd=ROOT, capture_output=True, text=True, timeout=1200,
    )  # fmt: skip
    assert done.returncode == 0, f"a guide command failed:\n{done.stderr[-3000:]}"
    steps = []
    for i, command in enumerate(commands):
        out = (tmp / f"{i}.out").read_text()
        value = out.strip() if ASSIGN.match(command) else None
        steps.append(Step(command, out, value))
    return steps


def _env(url: str) -> dict[str, str]:
    env = dict(os.environ, IIA_DATABASE_URL=url)
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    return env


def _use(url: str) -> None:
    """What a user's database holds after `iia up` and some work: the demo terrains, and
    planned, followed runs on them (so the guide's runs get other ids than on a fresh one)."""
    env = _env(url)
    up = subprocess.run(["iia", "up", "--no-serve"], env=env, capture_output=True, text=True,
                        timeout=600, cwd=ROOT)  # fmt: skip
    assert up.returncode == 0, up.stderr[-2000:]
    for seed in (1, 2, 3):
        routed = subprocess.run(
            ["iia", "route", "--terrain", "altona", "--config", "altona-1", "--seed", str(seed),
             "--json"], env=env, capture_output=True, text=True, timeout=300,
        )  # fmt: skip
        assert routed.returncode == 0, routed.stderr[-2000:]
        rid = str(json.loads(routed.stdout)["run_id"])
        followed = subprocess.run(["iia", "follow", "--run", rid], env=env, capture_output=True,
                                  text=True, timeout=300)  # fmt: skip
        assert followed.returncode == 0, followed.stderr[-2000:]


@pytest.fixture(scope="module", params=["fresh", "used"])
def live(request: pytest.FixtureRequest) -> Iterator[tuple[str, str, dict[str, str]]]:
    """A database (fresh, or used as above) and `iia serve` on a free port; yields (kind,
    base URL, environment)."""
    with fresh_database("iia_guide") as url:
        if request.param == "used":
            _use(url)
        with live_service(url, timeout_s=30) as base:
            yield request.param, base, _env(url)


def test_guide_has_the_documented_examples() -> None:
    commands = guide_commands(GUIDE.read_text())
    assert any(c.startswith("curl") for c in commands)
    assert any(c.startswith("iia route") for c in commands)
    assert any(c.startswith("psql") for c in commands)
    # every CLI command the guide uses exists
    tops = {c.split()[1] for c in commands if c.startswith("iia ")}
    assert {"load", "build", "route", "follow", "metrics", "stats", "assess", "report"} <= tops
    # no run id written into the guide: they come from the commands that create the runs
    for c in commands:
        assert not re.search(r"--run \d|/runs/\d", c), c


@pytest.mark.slow
def test_every_guide_example_runs(live: tuple[str, str, dict[str, str]],
                                  tmp_path: Path) -> None:  # fmt: skip
    kind, base, env = live
    url = env["IIA_DATABASE_URL"]
    with psycopg.connect(url) as conn:
        before = conn.execute(SAMPLES).fetchall()
    # the used database holds iia up's runs (the shipped walks' legs) and three followed ones
    assert (len(before) >= 3) == (kind == "used")
    steps = run_guide(base, env, tmp_path)
    for step in steps:
        if step.command.startswith("curl") and step.value is None:
            json.loads(step.out.splitlines()[0])  # every API answer is JSON
    values = {ASSIGN.match(s.command).group(1): int(s.value)  # type: ignore[union-attr]
              for s in steps if s.value is not None}  # fmt: skip
    assert set(values) == {"ASTAR", "IIA", "ROUTE", "HUMAN", "WALK", "NAMED"}
    # the guide's runs are new, never one that was there before it
    assert min(values.values()) > max((r[0] for r in before), default=0)
    with psycopg.connect(url) as conn:
        after = {r[0]: r[1:] for r in conn.execute(SAMPLES).fetchall()}
        kinds: dict[int, str] = dict(conn.execute("SELECT id, category FROM iia.run").fetchall())
    assert {r[0]: r[1:] for r in before}.items() <= after.items()  # untouched
    assert kinds[values["IIA"]] == "IIA" and kinds[values["HUMAN"]] == "H1"
    assert values["ASTAR"] not in after and values["ROUTE"] not in after  # deleted at the end
    upload = next(s for s in steps if "/observations\" -H 'Content-Type: text/csv'" in s.command)
    assert json.loads(upload.out)["run_id"] == values["HUMAN"]
    metrics = next(s for s in steps if s.command.startswith("iia metrics --run"))
    assert json.loads(metrics.out)["run_id"] == values["IIA"]
    assert json.loads(metrics.out)["cd"] >= 1.0
    route_text = next(
        s for s in steps if s.command.startswith("iia route --terrain mini-mout --from")
    )
    assert re.match(r"run \d+ \(IIA, seed 1\): ", route_text.out), route_text.out
    # the walkers' section follows the runs it planned: a pedestrian on Altona, then the
    # profile's walk and sensor
    walked = next(s for s in steps if s.command == 'iia follow --run "$WALK" --seed 1')
    assert json.loads(walked.out)["model"] == "human"
    named = next(s for s in steps if "$NAMED/follow" in s.command and '{"seed": 1}' in s.command)
    assert json.loads(named.out)["profile"] == "altona-walker" and json.loads(named.out)["sensor"]
