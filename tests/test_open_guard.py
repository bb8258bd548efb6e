"""The guard of tests/open_guard.py: a pytest run in a made-up checkout with a sibling directory
fails when a test reads the sibling, and names the test and the path."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

PEEKS = """
import os
from pathlib import Path

HERE = Path(__file__).resolve().parent
COLLECTED = (HERE.parent / "shared" / "at-import.txt").read_text()


def test_reads_the_sibling():
    assert (HERE / ".." / "shared" / "table.csv").read_text() == "a,b\\n"


def test_lists_the_sibling():
    assert os.listdir(HERE.parent / "shared")


def test_reads_only_allowed_places(tmp_path):
    (tmp_path / "x.txt").write_text("x")
    assert (tmp_path / "x.txt").read_text() == "x"
    assert (HERE / "inside.txt").read_text() == "in"
    assert (HERE.parent / ".cache" / "c").read_text() == "c"
"""


def _checkout(base: Path, tests: str) -> Path:
    """parent/{repo, shared, .cache}: a checkout with a sibling and a hidden cache beside it."""
    repo = base / "parent" / "repo"
    repo.mkdir(parents=True)
    (repo / "pyproject.toml").write_text("[tool.pytest.ini_options]\naddopts = ''\n")
    (repo / "inside.txt").write_text("in")
    (repo / "test_peeks.py").write_text(tests)
    shared = base / "parent" / "shared"
    shared.mkdir()
    (shared / "table.csv").write_text("a,b\n")
    (shared / "at-import.txt").write_text("t")
    (base / "parent" / ".cache").mkdir()
    (base / "parent" / ".cache" / "c").write_text("c")
    return repo


def _pytest(repo: Path, *args: str) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTEST_")}
    env["PYTHONPATH"] = str(ROOT)
    return subprocess.run(
        [sys.executable, "-m", "pytest", "-p", "tests.open_guard", "-p", "no:cacheprovider"]
        + ["-q", f"--basetemp={repo.parent.parent / 'basetemp'}", *args],
        cwd=repo,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )


@pytest.mark.parametrize("workers", ["0", "2"])
def test_reading_a_sibling_fails_the_session(tmp_path: Path, workers: str) -> None:
    repo = _checkout(tmp_path, PEEKS)
    shared = (tmp_path / "parent" / "shared").resolve()
    run = _pytest(repo, "-n", workers)
    out = run.stdout
    assert run.returncode == 1, out + run.stderr
    assert "3 passed" in out  # the tests themselves pass: the guard fails the session
    assert "files opened outside the repository" in out
    assert f"test_peeks.py::test_reads_the_sibling: {shared / 'table.csv'}" in out
    assert f"test_peeks.py::test_lists_the_sibling: {shared}" in out
    assert f"collection or session: {shared / 'at-import.txt'}" in out
    assert "inside.txt" not in out and ".cache" not in out
    assert "test_reads_only_allowed_places" not in out  # the whole suite passing shows more
