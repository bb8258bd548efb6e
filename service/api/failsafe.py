"""The outermost guards of every request: URLs that are valid UTF-8, and the last-resort 500.

- `Utf8Url`: Starlette decodes percent-escapes with replacement characters, so
  `PUT /profiles/%FF` would create a profile named "\\ufffd". A path or query string that is
  not UTF-8 once percent-decoded is a 400 naming the byte instead.
- `LastResort`: an exception that no handler took becomes the service's 500 error body
  (the details go to the log only), and the connection stays open for the next request
  of a keep-alive client; Starlette's own handler re-raises, and the server then drops the
  connection. After the response has started nothing can be answered: the error is
  re-raised and the server closes the connection, as it must.
"""

from __future__ import annotations

import logging
from urllib.parse import unquote_to_bytes

from starlette.types import ASGIApp, Message, Receive, Scope, Send

from service.api.limits import send_error
from service.errors import DomainError

log = logging.getLogger("iia")


class InternalError(DomainError):
    status = 500
    code = "internal"


def utf8_problem(raw: bytes, what: str) -> DomainError | None:
    """Why percent-decoded `raw` is not UTF-8, or None."""
    decoded = unquote_to_bytes(raw.replace(b"+", b" ") if what == "query string" else raw)
    try:
        decoded.decode("utf-8")
    except UnicodeDecodeError as exc:
        return DomainError(
            f"the {what} is not UTF-8 once percent-decoded (byte 0x{decoded[exc.start]:02x}"
            f" at position {exc.start})",
            field="path" if what == "path" else "query",
        )
    return None


class Utf8Url:
    """400 for a path or query string that is not UTF-8 after percent-decoding."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] == "http":
            raw_path = scope.get("raw_path") or scope.get("path", "").encode()
            problem = utf8_problem(raw_path, "path") or utf8_problem(
                scope.get("query_string", b""), "query string"
            )
            if problem is not None:
                await send_error(send, problem)
                return
        await self.app(scope, receive, send)


class LastResort:
    """Turn an unhandled exception into a 500 error body without dropping the connection."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        started = False

        async def tracked(message: Message) -> None:
            nonlocal started
            if message["type"] == "http.response.start":
                started = True
            await send(message)

        try:
            await self.app(scope, receive, tracked)
        except Exception as exc:
            if started:
                raise
            log.exception("unexpected error", exc_info=exc)
            await send_error(send, InternalError("internal error; see the service log"))
