"""The read-ahead thread of the loaders: order, errors in place, and an early stop."""

from __future__ import annotations

import threading
from collections.abc import Iterator

import pytest

from loaders.readahead import readahead


def test_items_come_in_order_across_chunks() -> None:
    assert list(readahead(iter(range(10_007)), chunk=100, depth=2)) == list(range(10_007))


def test_an_error_is_raised_after_the_items_before_it() -> None:
    def items() -> Iterator[int]:
        yield from range(250)
        raise ValueError("line 251 is bad")

    got: list[int] = []
    with pytest.raises(ValueError, match="line 251"):
        for x in readahead(items(), chunk=100):
            got.append(x)
    assert got == list(range(250))


def test_closing_early_stops_the_producer() -> None:
    produced = 0

    def endless() -> Iterator[int]:
        nonlocal produced
        while True:
            produced += 1
            yield produced

    gen = readahead(endless(), chunk=10, depth=2)
    assert next(gen) == 1
    gen.close()
    assert not any(t.name == "readahead" and t.is_alive() for t in threading.enumerate())
    assert produced <= 10 * 4  # bounded: the queue holds at most `depth` chunks
