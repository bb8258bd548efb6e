"""A pytest plugin that fails the session when a test opens a file beside the repository.

The suite must run on a plain clone: everything a test reads is in the repository (`data/`,
`tests/fixtures/`). An audit hook (`sys.addaudithook`, events `open`, `os.listdir`,
`os.scandir`) records every path under the repository's parent directory that lies outside
the repository itself, i.e. in a sibling such as `../shared` or another checkout. Siblings
are the entries of the parent that exist when the session starts, except hidden ones
(`.cache`, `.config`, a `.venv` …). Inside a sibling, the temporary directory, pytest's
temporary directories and the interpreter's prefixes and site-packages are allowed, unless
they contain the repository (a clone in /tmp must not allow all of /tmp); paths elsewhere
are not checked. At the end the session fails, naming the test (or "collection or
session") and the path of each such open.

Loaded by `tests/conftest.py` (`pytest_plugins`); the xdist workers load the conftest too,
send their records to the controller in `workeroutput`, and the controller reports them all.
Only opens in the pytest processes are seen, not those of subprocesses a test starts.
"""

from __future__ import annotations

import getpass
import os
import site
import sys
import sysconfig
import tempfile
from collections.abc import Generator, Iterable
from pathlib import Path
from typing import Any

import pytest

EVENTS = frozenset({"open", "os.listdir", "os.scandir"})
WORKER_KEY = "iia_outside_opens"
OUTSIDE_A_TEST = "collection or session"
MAX_REPORTED = 50


class OpenGuard:
    """Records opens of paths beside the repository; see the module docstring."""

    def __init__(self, root: Path, allowed: Iterable[str]) -> None:
        self.root = os.path.realpath(root)
        self.parent = os.path.dirname(self.root)
        self.siblings = tuple(
            os.path.join(self.parent, name)
            for name in sorted(os.listdir(self.parent))
            if not name.startswith(".") and os.path.join(self.parent, name) != self.root
        )
        self.allowed = tuple(
            a
            for a in sorted({os.path.realpath(p) for p in allowed if p})
            if not _within(self.root, a)  # a root above the repository would allow everything
        )
        self.test = OUTSIDE_A_TEST
        self.seen: dict[tuple[str, str], None] = {}  # an ordered set of (test, path)

    def offending(self, path: str) -> bool:
        """Whether `path` (absolute, resolved) lies in a sibling of the repository."""
        return any(_within(path, s) for s in self.siblings) and not any(
            _within(path, a) for a in self.allowed
        )

    def audit(self, event: str, args: tuple[Any, ...]) -> None:
        """The audit hook: must be cheap for the many other events, and must never raise."""
        if event not in EVENTS or not args or not isinstance(args[0], str | bytes | os.PathLike):
            return  # also skips opens of a file descriptor
        try:
            path = os.path.abspath(os.fsdecode(args[0]))
            if not _within(path, self.parent):  # resolving links costs system calls: only here
                return
            path = os.path.realpath(path)
        except (TypeError, ValueError, OSError):
            return
        if self.offending(path):
            self.seen[(self.test, path)] = None


def _within(path: str, root: str) -> bool:
    return path == root or path.startswith(root.rstrip(os.sep) + os.sep)


def _allowed_roots() -> list[str]:
    temp = os.environ.get("PYTEST_DEBUG_TEMPROOT") or tempfile.gettempdir()
    try:
        user = getpass.getuser()
    except (ImportError, KeyError, OSError):
        user = "unknown"
    roots = [temp, os.path.join(temp, f"pytest-of-{user}")]  # the second as pytest names it
    roots += [sys.prefix, sys.base_prefix, sys.exec_prefix, *sysconfig.get_paths().values()]
    return roots + [*site.getsitepackages(), site.getusersitepackages()]


_guard: OpenGuard | None = None
_records: list[tuple[str, str]] = []  # the controller's: its own and its workers'


def pytest_configure(config: pytest.Config) -> None:
    """Install the audit hook, once per process (an audit hook cannot be removed)."""
    global _guard
    if _guard is None:
        _guard = OpenGuard(config.rootpath, _allowed_roots())
        sys.addaudithook(_guard.audit)


@pytest.hookimpl(wrapper=True)
def pytest_runtest_protocol(item: pytest.Item) -> Generator[None, object, object]:
    """Attribute the opens during a test (setup, call, teardown) to its node id."""
    assert _guard is not None
    _guard.test = item.nodeid
    try:
        return (yield)
    finally:
        _guard.test = OUTSIDE_A_TEST


@pytest.hookimpl(optionalhook=True)
def pytest_testnodedown(node: Any, error: object) -> None:
    """xdist controller: collect what a worker recorded."""
    output = getattr(node, "workeroutput", None) or {}
    _records.extend((test, path) for test, path in output.get(WORKER_KEY, []))


def pytest_sessionfinish(session: pytest.Session) -> None:
    """Fail the session when anything beside the repository was opened."""
    assert _guard is not None
    if hasattr(session.config, "workeroutput"):  # an xdist worker: the controller reports
        session.config.workeroutput[WORKER_KEY] = [list(r) for r in _guard.seen]
        return
    _records.extend(_guard.seen)
    if _records and session.exitstatus == pytest.ExitCode.OK:
        session.exitstatus = pytest.ExitCode.TESTS_FAILED


def pytest_terminal_summary(terminalreporter: Any, config: pytest.Config) -> None:
    """Name each test and the path it opened beside the repository."""
    records = list(dict.fromkeys(_records))
    if not records or _guard is None:
        return
    terminalreporter.write_sep("=", "files opened outside the repository", red=True)
    terminalreporter.write_line(
        f"Tests may read only the repository ({_guard.root}); opened beside it:"
    )
    for test, path in records[:MAX_REPORTED]:
        terminalreporter.write_line(f"{test}: {path}")
    if len(records) > MAX_REPORTED:
        terminalreporter.write_line(f"... and {len(records) - MAX_REPORTED} more")
