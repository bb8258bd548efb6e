"""JSON request bodies, checked before FastAPI and pydantic see them.

Every route whose endpoint takes a JSON body is wrapped (`install`). The wrapper reads the
body up to `Settings.max_json_bytes` (413 beyond), then:

- a `Content-Type` that is not JSON is 415 (`unsupported_media_type`), saying what to send;
- an empty body of an endpoint that needs one is 422 with `"field": "body"`, saying that
  the body is missing and what it should be;
- text that is not JSON is 400 (`invalid_json`) with the line, the column and the reason;
  so are invalid UTF-8, `NaN`/`Infinity`, numbers beyond a double or longer than 100
  characters;
- JSON nested deeper than 32 levels, an object with more than 1,000 keys, more than
  100,000 values or a lone surrogate in a string is 422 with the path of the value.

So the cost of validating a body is bounded before pydantic builds one error per unknown
key. Bodies above 64 KiB are parsed in a worker thread, not on the event loop.
"""

from __future__ import annotations

import email.message

import anyio
from fastapi import APIRouter, FastAPI
from fastapi.routing import APIRoute
from starlette.routing import Match
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from service.api.limits import send_error
from service.errors import (
    DomainError,
    InvalidInput,
    InvalidJson,
    PayloadTooLarge,
    UnsupportedMediaType,
)
from service.jsonsafe import JsonLimits, JsonProblem, loads

#: Bodies larger than this are parsed in a worker thread.
THREAD_BYTES = 64 * 1024
LIMITS = JsonLimits()


def header(scope: Scope, name: bytes) -> str | None:
    for key, value in scope.get("headers", []):
        if key == name:
            return str(value.decode("latin-1"))
    return None


def is_json_type(content_type: str) -> bool:
    msg = email.message.Message()
    msg["content-type"] = content_type
    sub = msg.get_content_subtype()
    return msg.get_content_maintype() == "application" and (sub == "json" or sub.endswith("+json"))


def problem_of(data: bytes, content_type: str | None, required: bool) -> DomainError | None:
    """Why a body is refused, or None."""
    if content_type and not is_json_type(content_type):
        return UnsupportedMediaType(
            "the body must be JSON sent with Content-Type: application/json"
            f" (this request says {content_type[:100]!r})",
            field="content-type",
        )
    if not data.strip():
        if not required:
            return None
        return InvalidInput(
            "the request body is missing: this endpoint takes a JSON object"
            " (Content-Type: application/json); /docs lists its fields",
            field="body",
        )
    try:
        loads(data, LIMITS)
    except JsonProblem as exc:
        if exc.line is not None:
            return InvalidJson(
                f"the body is not valid JSON: line {exc.line}, column {exc.column}: {exc.reason}",
                line=exc.line,
                column=exc.column,
            )
        return InvalidInput(f"{exc.path or 'body'}: {exc.reason}", field=exc.path or "body")
    return None


class JsonBodyGuard:
    """ASGI middleware: for a request to a route with a JSON body, read and check the body,
    then replay it to the app; other requests pass untouched."""

    def __init__(self, app: ASGIApp, *, routes: list[APIRoute], limit: int) -> None:
        self.app = app
        self.routes = [r for r in routes if r.body_field is not None]
        self.limit = limit

    def _route(self, scope: Scope) -> APIRoute | None:
        for route in self.routes:
            if route.matches(scope)[0] == Match.FULL:
                return route
        return None

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        route = self._route(scope) if scope["type"] == "http" else None
        if route is None:
            await self.app(scope, receive, send)
            return
        assert route.body_field is not None
        data = await self._read(receive, send)
        if data is None:
            return
        ctype = header(scope, b"content-type")
        required = bool(route.body_field.field_info.is_required())
        if len(data) > THREAD_BYTES:
            problem = await anyio.to_thread.run_sync(problem_of, data, ctype, required)
        else:
            problem = problem_of(data, ctype, required)
        if problem is not None:
            await send_error(send, problem)
            return
        if not data.strip():
            data = b""  # FastAPI reads an empty body as an absent one
        replayed = False

        async def replay() -> Message:
            nonlocal replayed
            if not replayed:
                replayed = True
                return {"type": "http.request", "body": data, "more_body": False}
            return await receive()

        await self.app(scope, replay, send)

    async def _read(self, receive: Receive, send: Send) -> bytes | None:
        """The whole body, or None when it was refused (413) or the client went away."""
        chunks: list[bytes] = []
        size = 0
        more = True
        while more:
            message = await receive()
            if message["type"] == "http.disconnect":
                return None
            part = message.get("body", b"")
            size += len(part)
            if size > self.limit:
                exc = PayloadTooLarge(
                    f"a JSON body is at most {self.limit} bytes", limit=self.limit
                )
                await send_error(send, exc, close=True)
                return None
            chunks.append(part)
            more = message.get("more_body", False)
        return b"".join(chunks)


def json_routes(routers: list[APIRouter]) -> list[APIRoute]:
    return [r for router in routers for r in router.routes if isinstance(r, APIRoute)]


def install(app: FastAPI, routers: list[APIRouter], limit: int) -> None:
    """Check the JSON bodies of the routes of `routers` (bounded by `limit` bytes)."""
    app.add_middleware(JsonBodyGuard, routes=json_routes(routers), limit=limit)
