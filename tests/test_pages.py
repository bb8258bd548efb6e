"""The landing page at `/`, and the API docs served without internet: `/docs` and `/redoc`
reference only the service's own URLs, and every one of them answers 200."""

from __future__ import annotations

import re
from collections.abc import Iterator
from html.parser import HTMLParser
from urllib.parse import urljoin

import pytest
from fastapi.testclient import TestClient

from service.app import create_app
from service.settings import Settings
from tests.support.graphs import ensure_grid

ODD = "pages <b>&amp; co"  # HTML and URL specials in a terrain name


@pytest.fixture(scope="module")
def client(settings: Settings, database_url: str) -> Iterator[TestClient]:
    ensure_grid(database_url, ODD, 3, 3)
    with TestClient(create_app(settings)) as c:
        yield c


class Links(HTMLParser):
    """Every src/href of a page, and the URLs named in its inline scripts."""

    def __init__(self) -> None:
        super().__init__()
        self.urls: list[str] = []
        self._script = False

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        self._script = tag == "script"
        self.urls += [v for k, v in attrs if k in ("src", "href", "spec-url") and v]

    def handle_data(self, data: str) -> None:
        if self._script:  # url: '/openapi.json', window.location.origin + '/docs/…'
            self.urls += re.findall(r"""(?:url:\s*|origin \+ )'([^']+)'""", data)
            assert "http" not in data, data


def links(html: str) -> list[str]:
    parser = Links()
    parser.feed(html)
    return parser.urls


@pytest.mark.parametrize("page", ["/docs", "/redoc"])
def test_the_api_docs_need_no_internet(client: TestClient, page: str) -> None:
    r = client.get(page)
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/html")
    urls = links(r.text)
    assert "/openapi.json" in urls and len(urls) >= 3, urls
    for url in urls:
        assert url.startswith("/") and not url.startswith("//"), url  # local only
        got = client.get(url)
        assert got.status_code == 200, url
    assets = [u for u in urls if u.endswith(".js")]
    assert assets and all(len(client.get(u).content) > 100_000 for u in assets)


def test_the_viewer_is_the_page_at_the_root(client: TestClient) -> None:
    root, viewer = client.get("/"), client.get("/viewer/")
    assert root.status_code == 200 and root.headers["content-type"].startswith("text/html")
    assert root.text == viewer.text and 'href="/start"' in root.text


def test_the_landing_page_links_the_docs_terrains_runs_and_api(client: TestClient) -> None:
    r = client.get("/start")
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/html")
    urls = links(r.text)
    for want in ("docs", "redoc", "openapi.json", "terrains", "runs", "guide/guide.md"):
        assert want in urls, (want, urls)
    assert "pages &lt;b&gt;&amp;amp; co" in r.text and "<b>" not in r.text  # escaped
    odd = "terrains/pages%20%3Cb%3E%26amp%3B%20co"
    assert odd in urls
    for url in urls:
        assert not url.startswith(("http:", "https:", "//")), url
        assert client.get(urljoin("http://testserver/", url)).status_code == 200, url
    assert client.get(urljoin("http://testserver/", odd)).json()["name"] == ODD


def test_guide_pages_stay_inside_docs(client: TestClient) -> None:
    r = client.get("/guide/guide.md")
    assert r.status_code == 200 and r.text.startswith("# User's guide")
    assert r.headers["content-type"] == "text/plain; charset=utf-8"
    assert client.get("/guide/figures/iia-settings.png").headers["content-type"] == "image/png"
    for bad in ("/guide/%2e%2e/pyproject.toml", "/guide/..%2fpyproject.toml", "/guide/nope.md"):
        assert client.get(bad).status_code == 404, bad
