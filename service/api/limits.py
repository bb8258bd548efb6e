"""Request body size limit: a pure ASGI middleware that answers 413 with the error body.

A declared `Content-Length` above the limit is refused before the body is read. A body
without a length (chunked, streamed) is counted while it arrives: the request is cut off
as soon as the count passes the limit, so an endpoint never sees more than
`Settings.max_body_bytes` bytes and nothing is read to the end first.
"""

from __future__ import annotations

import json
from typing import Any

from starlette.types import ASGIApp, Message, Receive, Scope, Send

from service.errors import DomainError, PayloadTooLarge


def too_large(limit: int) -> PayloadTooLarge:
    return PayloadTooLarge(f"the request body exceeds {limit} bytes", limit=limit)


async def send_error(send: Send, exc: DomainError, *, close: bool = False) -> None:
    """Answer `exc` as the service's error body from ASGI middleware (outside FastAPI's
    exception handlers); `close`: ask the client to close the connection."""
    body = json.dumps(exc.body()).encode()
    headers = [
        (b"content-type", b"application/json"),
        (b"content-length", str(len(body)).encode()),
    ]
    if close:
        headers.append((b"connection", b"close"))
    if exc.status == 503:
        headers.append((b"retry-after", str(exc.details.get("retry_after", 5)).encode()))
    await send({"type": "http.response.start", "status": exc.status, "headers": headers})
    await send({"type": "http.response.body", "body": body})


class BodyLimit:
    """Refuse request bodies above `limit` bytes with 413 (`payload_too_large`)."""

    def __init__(self, app: ASGIApp, limit: int) -> None:
        self.app = app
        self.limit = limit

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        declared = _content_length(scope)
        if declared is not None and declared > self.limit:
            await send_error(send, too_large(self.limit), close=True)
            return
        received = 0
        exceeded = False
        started = False

        async def counted_receive() -> Message:
            nonlocal received, exceeded
            if exceeded:
                return {"type": "http.disconnect"}
            message = await receive()
            if message["type"] == "http.request":
                received += len(message.get("body", b""))
                if received > self.limit:
                    # Cut the stream off: the app sees a disconnect and reads no further.
                    exceeded = True
                    return {"type": "http.disconnect"}
            return message

        async def guarded_send(message: Message) -> None:
            nonlocal started
            if exceeded:
                if not started:
                    started = True
                    await send_error(send, too_large(self.limit), close=True)
                return
            if message["type"] == "http.response.start":
                started = True
            await send(message)

        try:
            await self.app(scope, counted_receive, guarded_send)
        except Exception:
            if not exceeded or started:
                raise
            started = True
            await send_error(send, too_large(self.limit), close=True)


def _content_length(scope: Scope) -> int | None:
    headers: list[tuple[bytes, bytes]] = scope.get("headers", [])
    for name, value in headers:
        if name == b"content-length":
            try:
                return int(value)
            except ValueError:
                return None
    return None


def install(app: Any, limit: int) -> None:
    """Add the middleware to a FastAPI/Starlette app (outermost, before routing)."""
    app.add_middleware(BodyLimit, limit=limit)
