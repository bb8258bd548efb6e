"""Shared by the benchmarks (and the tests that run a live service): a throwaway database,
a live `iia serve`, the machine line, and BENCHMARKS.md sections."""

from __future__ import annotations

import datetime as dt
import os
import platform
import re
import signal
import subprocess
import sys
import tempfile
import time
import uuid
from collections.abc import Iterator
from contextlib import contextmanager, suppress
from pathlib import Path
from typing import Any

import httpx
import psycopg
from psycopg import sql
from psycopg.conninfo import make_conninfo

ROOT = Path(__file__).resolve().parent.parent


@contextmanager
def throwaway_database(migrated: bool = True) -> Iterator[str]:
    """URL of a fresh database on the test server (IIA_TEST_ADMIN_URL or the local cluster),
    migrated unless told otherwise; dropped on exit."""
    from service.localdb import LocalCluster
    from service.migrate import migrate
    from service.settings import Settings

    admin = os.environ.get("IIA_TEST_ADMIN_URL") or LocalCluster(Settings().state_dir).url(
        "postgres"
    )
    name = f"iia_bench_{uuid.uuid4().hex[:10]}"
    with psycopg.connect(admin, autocommit=True) as conn:
        conn.execute(sql.SQL("CREATE DATABASE {}").format(sql.Identifier(name)))
    url = make_conninfo(admin, dbname=name)
    try:
        if migrated:
            migrate(url)
        yield url
    finally:
        with psycopg.connect(admin, autocommit=True) as conn:
            conn.execute(
                sql.SQL("DROP DATABASE IF EXISTS {} WITH (FORCE)").format(sql.Identifier(name))
            )


def machine() -> str:
    """Date, cores, memory and OS, for the head of a benchmark section."""
    mem = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**30
    return (
        f"{dt.date.today().isoformat()}, {os.cpu_count()} cores, {mem:.0f} GiB, "
        f"{platform.platform()}"
    )


def write_section(mark: str, lines: list[str]) -> None:
    """Replace (or append) the section between `<!-- bench:mark -->` markers of BENCHMARKS.md."""
    block = "\n".join([f"<!-- bench:{mark} -->", *lines, f"<!-- /bench:{mark} -->"])
    path = ROOT / "BENCHMARKS.md"
    text = path.read_text() if path.exists() else "# Benchmarks\n"
    pattern = re.compile(rf"<!-- bench:{re.escape(mark)} -->.*?<!-- /bench:{re.escape(mark)} -->",
                         re.S)  # fmt: skip
    if pattern.search(text):
        text = pattern.sub(lambda _: block, text)
    else:
        text = text.rstrip("\n") + "\n\n" + block + "\n"
    path.write_text(text)


def spawn_service(
    url: str, *, ready: str = "/health", timeout_s: float = 60, workers: int = 1, **env: str
) -> tuple[subprocess.Popen[bytes], str]:
    """Start `iia serve --workers N` (uvicorn) on the database `url` in a subprocess on a free
    loopback port, with `env` added to the environment; wait until `ready` answers 200 (from
    any worker). Returns the process and its base URL; a service that does not come up is a
    RuntimeError with the end of its stderr."""
    from service.localdb import free_port

    port = free_port()
    errors = tempfile.TemporaryFile()  # a file, not a pipe: it never fills
    proc = subprocess.Popen(
        [sys.executable, "-m", "service.cli.main", "serve", "--host", "127.0.0.1",
         "--port", str(port), "--workers", str(workers)],
        env=dict(os.environ, IIA_DATABASE_URL=url, **env),
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=errors,
        start_new_session=True,  # its own process group: workers go with it on a kill
    )  # fmt: skip
    base = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + timeout_s
    while True:
        with suppress(httpx.TransportError):  # not listening yet
            if httpx.get(base + ready, timeout=2).status_code == 200:
                return proc, base
        if proc.poll() is not None or time.monotonic() > deadline:
            stop_service(proc)
            errors.seek(0)
            tail = errors.read()[-2000:].decode("utf-8", "replace")
            raise RuntimeError(f"the service did not start:\n{tail}")
        time.sleep(0.2)


def stop_service(proc: subprocess.Popen[bytes]) -> None:
    """Terminate a spawned service (its supervisor stops the workers), killing it if it does
    not stop within 10 s."""
    proc.terminate()
    try:
        proc.wait(timeout=10)
    except subprocess.TimeoutExpired:
        with suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)


@contextmanager
def live_service(url: str, **kwargs: Any) -> Iterator[str]:
    """`spawn_service(url, **kwargs)`, stopped on exit; its base URL."""
    proc, base = spawn_service(url, **kwargs)
    try:
        yield base
    finally:
        stop_service(proc)
