"""Shared by the benchmarks: the machine line and BENCHMARKS.md sections. What tests use
too (a fresh database, a live `iia serve`, the fuzzer, the terrain factories) is in
tests/support/."""

from __future__ import annotations

import datetime as dt
import os
import platform
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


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
