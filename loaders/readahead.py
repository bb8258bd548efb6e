"""Read-ahead: parse a log in a background thread while the loading thread waits on the server.

A load alternates between Python work (parsing lines, formatting COPY rows) and waiting for
PostgreSQL (COPY, and the stored metrics computed at each COMMIT). The wait releases the GIL,
so a thread that parses the next rows in the meantime uses the second core. Memory stays
bounded: at most `depth` chunks of `chunk` items are queued.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Generator, Iterable
from typing import TypeVar

T = TypeVar("T")

_DONE = object()


class _Failure:
    def __init__(self, exc: BaseException) -> None:
        self.exc = exc


def readahead(
    items: Iterable[T], *, chunk: int = 2_000, depth: int = 8
) -> Generator[T, None, None]:
    """Yield the items of `items` in order, produced by a background thread.

    An exception raised by `items` is re-raised here, at the same position in the stream.
    Closing the generator early (or an error in the consumer) stops the producer.
    """
    q: queue.Queue[object] = queue.Queue(maxsize=depth)
    stop = threading.Event()

    def put(obj: object) -> bool:
        while not stop.is_set():
            try:
                q.put(obj, timeout=0.1)
                return True
            except queue.Full:
                continue
        return False

    def produce() -> None:
        buf: list[T] = []
        try:
            for item in items:
                buf.append(item)
                if len(buf) >= chunk:
                    if not put(buf):
                        return
                    buf = []
            if buf and not put(buf):
                return
            put(_DONE)
        except BaseException as exc:  # handed to the consumer, raised there
            if buf and not put(buf):
                return
            put(_Failure(exc))

    worker = threading.Thread(target=produce, name="readahead", daemon=True)
    worker.start()
    try:
        while True:
            got = q.get()
            if got is _DONE:
                return
            if isinstance(got, _Failure):
                raise got.exc
            yield from got  # type: ignore[misc]
    finally:
        stop.set()
        worker.join(timeout=5)
