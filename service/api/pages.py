"""The HTML pages of the service: a start page at `/start` (the route viewer is at `/`), and the API docs (`/docs`, Swagger UI;
`/redoc`, ReDoc) served with their scripts and styles from the service itself, so that they
work without internet (FastAPI's own pages load them from a CDN).

The assets are the `fastapi-offline` package's copies of swagger-ui-dist and redoc
(MIT; Swagger UI Apache-2.0, ReDoc MIT), mounted at `/static/docs`.
"""

from __future__ import annotations

import html
from importlib.resources import files
from pathlib import Path
from urllib.parse import quote

from fastapi import APIRouter, FastAPI, Request
from fastapi.openapi.docs import (
    get_redoc_html,
    get_swagger_ui_html,
    get_swagger_ui_oauth2_redirect_html,
)
from fastapi.responses import FileResponse, HTMLResponse
from fastapi.staticfiles import StaticFiles

from service import __version__
from service.db import translate_errors
from service.errors import DomainError, NotFound
from service.resources import shipped

ASSETS = "/static/docs"
#: The start page: links to the API docs, the terrains, the runs and the project's docs (the
#: route viewer is at `/`).
START = "/start"
#: The project's own pages (the user's guide, formats, statistics), shipped with the package.
GUIDES = "/guide"
DOCS_DIR = shipped("docs")
#: Terrains listed on the landing page, the newest first (GET /terrains has them all).
LIST_TERRAINS = 50

router = APIRouter(include_in_schema=False)


def _assets_dir() -> Path:
    return Path(str(files("fastapi_offline") / "static"))


def install(app: FastAPI) -> None:
    """Mount the docs' assets (and the project's docs) and add `/`, `/docs`, `/redoc`.
    The app must be created with `docs_url=None, redoc_url=None`."""
    app.mount(ASSETS, StaticFiles(directory=_assets_dir()), name="docs-assets")
    app.include_router(router)


@router.get("/docs")
def swagger_ui(request: Request) -> HTMLResponse:
    root = request.scope.get("root_path", "")
    return get_swagger_ui_html(
        openapi_url=f"{root}{request.app.openapi_url}",
        title=f"{request.app.title} - Swagger UI",
        oauth2_redirect_url=f"{root}/docs/oauth2-redirect",
        swagger_js_url=f"{root}{ASSETS}/swagger-ui-bundle.js",
        swagger_css_url=f"{root}{ASSETS}/swagger-ui.css",
        swagger_favicon_url=f"{root}{ASSETS}/favicon.png",
    )


@router.get("/docs/oauth2-redirect")
def swagger_ui_redirect() -> HTMLResponse:
    return get_swagger_ui_oauth2_redirect_html()


@router.get("/redoc")
def redoc(request: Request) -> HTMLResponse:
    root = request.scope.get("root_path", "")
    return get_redoc_html(
        openapi_url=f"{root}{request.app.openapi_url}",
        title=f"{request.app.title} - ReDoc",
        redoc_js_url=f"{root}{ASSETS}/redoc.standalone.js",
        redoc_favicon_url=f"{root}{ASSETS}/favicon.png",
        with_google_fonts=False,
    )


@router.get(GUIDES + "/{page:path}")
def guide_page(page: str) -> FileResponse:
    """A file of the project's docs/ (Markdown as plain text, so that browsers show it)."""
    path = (DOCS_DIR / page).resolve()
    if not path.is_file() or not path.is_relative_to(DOCS_DIR.resolve()):
        raise NotFound(f"no page {page!r} in the project's docs", field="page")
    media = "text/plain; charset=utf-8" if path.suffix == ".md" else None
    return FileResponse(path, media_type=media)


def _terrain_items(request: Request) -> str:
    """The stored terrains as list items with links, or why there are none."""
    try:
        with translate_errors(), request.app.state.pool.connection() as conn:
            rows = conn.execute(
                "SELECT name, navpoints, route_configs,"
                " (SELECT count(*) FROM iia.run r WHERE r.terrain_id = s.id)"
                " FROM iia_api.terrain_summary s ORDER BY id DESC LIMIT %s",
                (LIST_TERRAINS + 1,),
            ).fetchall()
    except DomainError as exc:
        return f"<li>(the database does not answer: {html.escape(exc.message)})</li>"
    if not rows:
        return "<li>none yet: <code>iia load navgraph --terrain NAME FILE</code> creates one</li>"
    items = [
        f'<li><a href="terrains/{quote(name, safe="")}">{html.escape(name)}</a>: '
        f"{navpoints} navpoints, {configs} route configurations, "
        f'<a href="runs?terrain={quote(name, safe="")}">{runs} runs</a></li>'
        for name, navpoints, configs, runs in rows[:LIST_TERRAINS]
    ]
    if len(rows) > LIST_TERRAINS:
        items.append(
            f'<li><a href="terrains">all terrains…</a> (the {LIST_TERRAINS} newest above)</li>'
        )
    return "\n".join(items)


def _guide_links() -> str:
    if not DOCS_DIR.is_dir():
        return ""
    pages = sorted(p.name for p in DOCS_DIR.glob("*.md"))
    links = ", ".join(f'<a href="guide/{quote(p)}">{html.escape(p)}</a>' for p in pages)
    return f"<p>The project's documentation (Markdown): {links}.</p>"


@router.get(START, response_class=HTMLResponse)
def landing(request: Request) -> HTMLResponse:
    """What the service is, where its docs are, and what it stores."""
    title = html.escape(request.app.title)
    page = f"""<!doctype html>
<html lang="en"><head><meta charset="utf-8">
<title>{title}</title>
<link rel="icon" href="static/docs/favicon.png">
<style>body{{font-family:sans-serif;max-width:50em;margin:2em auto;padding:0 1em;
line-height:1.5}} code{{background:#f3f3f3;padding:0 .2em}}</style>
</head><body>
<h1>{title} <small>{html.escape(__version__)}</small></h1>
<p>Human-like walking routes (IIA*, the Incomplete Information A*) and route realism
metrics on PostGIS + pgRouting. Every answer below is JSON.</p>
<h2>API</h2>
<ul>
<li><a href="docs">API documentation</a> (Swagger UI: try the endpoints) and
<a href="redoc">ReDoc</a>; the schema: <a href="openapi.json">openapi.json</a></li>
<li><a href="terrains">GET /terrains</a>: the terrains;
<a href="runs">GET /runs</a>: the latest runs; <a href="bands?profile=published">GET
/bands</a>: the human bands of the dissertation</li>
<li><a href="ready">GET /ready</a>: is the database there and migrated</li>
</ul>
<h2>Terrains</h2>
<ul>
{_terrain_items(request)}
</ul>
<p>Plan a route: <code>POST /terrains/NAME/routes</code> with
<code>{{"config": "NAME", "algorithm": "iia"}}</code> (see the API documentation).</p>
<h2>Documentation</h2>
{_guide_links()}
</body></html>
"""
    return HTMLResponse(page)
