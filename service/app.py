"""The FastAPI application factory: settings, pool lifespan, error map, routers."""

from __future__ import annotations

from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.middleware.cors import CORSMiddleware
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException

from service import __version__
from service.errors import DomainError, InvalidJson
from service.replicas import ReadRouter, RetryOnPrimary
from service.settings import Settings


def _error_response(exc: DomainError) -> JSONResponse:
    headers = {}
    if exc.status == 503:
        headers["Retry-After"] = str(exc.details.get("retry_after", 5))
    return JSONResponse(exc.body(), status_code=exc.status, headers=headers)


async def _domain_error(_: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, DomainError)
    return _error_response(exc)


#: Problems listed in a 422 body; the rest are counted (`problem_count`).
MAX_PROBLEMS = 20


def _problem(e: Any) -> dict[str, Any]:
    loc = [str(p) for p in e.get("loc", ()) if p not in ("body", "query", "path")]
    if e.get("type") == "missing" and tuple(e.get("loc", ())) == ("body",):
        message = "the request body is missing: this endpoint takes a JSON object"
        return {"field": "body", "message": message}
    return {"field": ".".join(loc) or None, "message": str(e.get("msg", "invalid"))}


async def _validation_error(_: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, RequestValidationError)
    errors = exc.errors()
    invalid_json = [e for e in errors if e.get("type") == "json_invalid"]
    if invalid_json:  # only without the JSON body guard (service/api/jsonbody.py)
        reason = (invalid_json[0].get("ctx") or {}).get("error", "not JSON")
        err = InvalidJson(f"the body is not valid JSON: {reason}")
        return JSONResponse(err.body(), status_code=err.status)
    problems = [_problem(e) for e in errors[:MAX_PROBLEMS]]
    first = problems[0] if problems else {"field": None, "message": "invalid request"}
    message = f"{first['field']}: {first['message']}" if first["field"] else str(first["message"])
    if len(errors) > 1:
        message += f" (and {len(errors) - 1} more problem{'s' if len(errors) > 2 else ''})"
    body = {
        "error": {
            "code": "invalid_input",
            "message": message,
            "field": first["field"],
            "problems": problems,
            "problem_count": len(errors),
        }
    }
    return JSONResponse(body, status_code=422)


async def _http_error(_: Request, exc: Exception) -> JSONResponse:
    """Framework errors (unknown path, wrong method, unparsable body) in the error body too."""
    assert isinstance(exc, StarletteHTTPException)
    code = {404: "not_found", 405: "method_not_allowed", 413: "payload_too_large"}.get(
        exc.status_code, "bad_request" if exc.status_code < 500 else "internal"
    )
    message = exc.detail if isinstance(exc.detail, str) and exc.detail else code
    body = {"error": {"code": code, "message": message}}
    return JSONResponse(body, status_code=exc.status_code, headers=exc.headers)


async def _unexpected_error(_: Request, exc: Exception) -> JSONResponse:
    # Never leak internals (database text, paths) to the client.
    import logging

    logging.getLogger("iia").exception("unexpected error", exc_info=exc)
    body = {"error": {"code": "internal", "message": "internal error; see the service log"}}
    return JSONResponse(body, status_code=500)


def create_app(settings: Settings | None = None) -> FastAPI:
    """Build the service. Settings are read here, not at import; the pool opens in the lifespan."""
    settings = settings or Settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        router = ReadRouter(settings)  # the primary's pool and one per read replica
        router.open()
        app.state.read_router = router
        app.state.pool = router.primary
        try:
            yield
        finally:
            router.close()

    app = FastAPI(
        title="Route realism service",
        version=__version__,
        description="Human-like walking routes (IIA*) and route realism metrics on PostGIS + pgRouting.",
        lifespan=lifespan,
        docs_url=None,  # served by service.api.pages with local assets (no CDN)
        redoc_url=None,
    )
    app.state.settings = settings
    app.add_exception_handler(DomainError, _domain_error)
    app.add_exception_handler(RequestValidationError, _validation_error)
    app.add_exception_handler(StarletteHTTPException, _http_error)
    app.add_exception_handler(Exception, _unexpected_error)
    if settings.cors_origins:
        app.add_middleware(
            CORSMiddleware,
            allow_origins=settings.cors_origins,
            allow_methods=["*"],
            allow_headers=["*"],
        )

    from service.api import failsafe, jsonbody, limits, pages, routers

    jsonbody.install(app, routers(), settings.max_json_bytes)
    limits.install(app, settings.max_body_bytes)
    app.add_middleware(RetryOnPrimary)  # a read whose replica failed runs again on the primary
    app.add_middleware(failsafe.LastResort)
    app.add_middleware(failsafe.Utf8Url)

    for router in routers():
        app.include_router(router)
    from service.api import viewer

    viewer.install(app)  # the route viewer at /viewer/, its tiles, Turing sheets
    pages.install(app)
    return app
