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


def load_sentence(start: tuple[float, ...], end: tuple[float, ...]) -> str:
    """The load averages around a benchmark and what they say about its timings: another
    job was already running when the 1-minute average was above half a core at the start."""

    def fmt(xs: tuple[float, ...]) -> str:
        return ", ".join(f"{x:.2f}" for x in xs)

    busy = start[0] > 0.5
    return f"Load average (1, 5, 15 min) at the start {fmt(start)}, at the end {fmt(end)}: " + (
        "other work shared the cores, so only the ratios of this run compare."
        if busy
        else "the machine was quiet at the start; the ratios, each against its own"
        " baseline of this run, are still what compares."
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
