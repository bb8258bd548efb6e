"""A streamed response with a write deadline, for exports that may meet slow clients.

`StreamingResponse` waits for as long as a client takes to accept each chunk. Here every
chunk must be taken within `write_timeout_s` (IIA_EXPORT_WRITE_TIMEOUT_S); a client that
stalls longer, or an error while the body is produced (the run changed, the database went
away), ends the response without its final chunk: the server closes the connection and the
client sees a truncated transfer, never a body that looks complete. What a slow client
holds meanwhile is its socket and the one chunk being written (the body iterator produces
the next only when that one is taken).
"""

from __future__ import annotations

import logging

import anyio
import psycopg
from starlette.responses import StreamingResponse
from starlette.types import Send

from service.errors import DomainError

log = logging.getLogger("iia")


class DeadlineStreamingResponse(StreamingResponse):
    """StreamingResponse whose every chunk must be sent within `write_timeout_s`."""

    def __init__(self, *args: object, write_timeout_s: float, what: str, **kwargs: object) -> None:
        super().__init__(*args, **kwargs)  # type: ignore[arg-type]
        self.write_timeout_s = write_timeout_s
        self.what = what
        self.outcome = "open"

    async def stream_response(self, send: Send) -> None:
        await send({"type": "http.response.start", "status": self.status_code,
                    "headers": self.raw_headers})  # fmt: skip
        try:
            async for chunk in self.body_iterator:
                data = chunk.encode(self.charset) if isinstance(chunk, str) else bytes(chunk)
                with anyio.fail_after(self.write_timeout_s):
                    await send({"type": "http.response.body", "body": data, "more_body": True})
        except TimeoutError:
            self.outcome = "stalled"
            log.warning("%s stopped: the client took no data for %g s", self.what,
                        self.write_timeout_s)  # fmt: skip
            return
        except (DomainError, psycopg.Error) as exc:
            self.outcome = "failed"
            log.warning("%s stopped: %s", self.what, exc)
            return
        await send({"type": "http.response.body", "body": b"", "more_body": False})
        self.outcome = "complete"
