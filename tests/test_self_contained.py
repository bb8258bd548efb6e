"""The repository stands on its own: no tracked file cites a SPEC the repository does not
contain, or reads data from a directory beside the checkout (`../shared`)."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SPEC = re.compile(r"\bSPEC\b")
BESIDE = re.compile(
    r"\.\./shared|\bparent\s*/\s*[\"']shared[\"']|IIA_SHARED_DIR|shared/(data|reference)\b"
)
#: Applied migrations are checksummed (service/migrate.py): their comments cannot change.
FROZEN_MIGRATIONS = {
    "migrations/0001_core.sql",
    "migrations/0002_planner.sql",
    "migrations/0003_observation.sql",
    "migrations/0005_run_metric.sql",
    "migrations/0007_param_profile.sql",
}
#: The guard against reading beside the checkout, and its test, name what they guard against.
GUARD = {"tests/open_guard.py", "tests/test_open_guard.py", "tests/test_self_contained.py"}


def _tracked_text_files() -> dict[str, str]:
    try:
        out = subprocess.run(
            ["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True, timeout=60
        ).stdout
    except (OSError, subprocess.CalledProcessError) as exc:
        pytest.skip(f"not a git checkout: {exc}")
    files = {}
    for name in out.decode().split("\0"):
        path = ROOT / name
        if not name or not path.is_file():
            continue
        data = path.read_bytes()
        if b"\0" in data[:8192]:  # binary (OSM PBF, figures)
            continue
        files[name] = data.decode("utf-8", "replace")
    return files


def _hits(pattern: re.Pattern[str], skip: set[str]) -> list[str]:
    return [
        f"{name}:{n}: {line.strip()}"
        for name, text in _tracked_text_files().items()
        if name not in skip
        for n, line in enumerate(text.splitlines(), start=1)
        if pattern.search(line)
    ]


def test_no_file_cites_a_spec_the_repository_does_not_have() -> None:
    assert _hits(SPEC, FROZEN_MIGRATIONS | {"tests/test_self_contained.py"}) == []


def test_nothing_reads_beside_the_checkout() -> None:
    assert _hits(BESIDE, GUARD) == []


def test_the_patterns_find_what_they_are_for() -> None:
    assert SPEC.search("see SPEC §8") and not SPEC.search("REACHSPEC_STAGE, _NAVPOINT_SPEC")
    for text in ('ROOT.parent / "shared" / "data"', "../shared/reference", "IIA_SHARED_DIR"):
        assert BESIDE.search(text), text
    assert not BESIDE.search("shared = load_jobs(...)") and not BESIDE.search("shared_buffers")
