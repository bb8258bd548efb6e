"""A live `iia serve` for tests and benchmarks: spawned on a free loopback port against a
database, waited for, stopped (its workers with it)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager, suppress
from pathlib import Path
from typing import Any

import httpx

ROOT = Path(__file__).resolve().parent.parent.parent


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
