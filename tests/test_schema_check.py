"""A database whose schema is not this code's (never migrated, an older version, its views
and functions dropped) gets one clear "run `iia migrate`" from the CLI and the API, never a
traceback or a 500; `iia migrate` mends each case."""

from __future__ import annotations

from typing import Any

import psycopg
import pytest
from fastapi.testclient import TestClient
from typer.testing import CliRunner

from service.app import create_app
from service.cli.main import app as cli
from service.migrate import latest_version, migrate
from service.settings import Settings
from tests.support.database import fresh_database
from tests.test_migrate import _at_version_21

runner = CliRunner()


def _cli_list(url: str, monkeypatch: pytest.MonkeyPatch) -> tuple[int, str]:
    monkeypatch.setenv("IIA_DATABASE_URL", url)
    result = runner.invoke(cli, ["terrain", "list"])
    assert result.exception is None or isinstance(result.exception, SystemExit)
    return result.exit_code, result.stderr.strip()


def _api(url: str) -> tuple[Any, Any, int, int]:
    """/ready's and /terrains' error bodies (or answers) and statuses."""
    with TestClient(create_app(Settings(database_url=url))) as client:  # type: ignore[arg-type]
        ready, terrains = client.get("/ready"), client.get("/terrains")
        return ready.json(), terrains.json(), ready.status_code, terrains.status_code


def test_dropped_views_and_functions(monkeypatch: pytest.MonkeyPatch) -> None:
    with fresh_database("iia_schema") as url:
        with psycopg.connect(url, autocommit=True) as conn:
            conn.execute("DROP SCHEMA iia_api CASCADE")
        code, err = _cli_list(url, monkeypatch)
        assert code == 3
        assert (
            err
            == "error: the schema iia_api (the views and functions) is missing: run `iia migrate`"
        )
        ready, terrains, rs, ts = _api(url)
        assert (rs, ts) == (503, 503)
        assert ready["error"]["code"] == "schema_outdated"
        assert "iia_api" in ready["error"]["message"]
        # a request that needs a dropped view: the error map's answer, no database text
        assert terrains["error"]["code"] == "schema_outdated"
        message = terrains["error"]["message"]
        assert "run `iia migrate`" in message and "terrain_summary" not in message
        # the recorded checksums still match the files, yet migrate sees the schema gone
        assert migrate(url).sql_reapplied
        assert _cli_list(url, monkeypatch) == (0, "")
        ready, terrains, rs, ts = _api(url)
        assert (rs, ts) == (200, 200) and ready["schema_version"] == latest_version()
        assert terrains == []


def test_an_older_schema_version(monkeypatch: pytest.MonkeyPatch) -> None:
    with fresh_database("iia_schema", prepare=_at_version_21) as url:
        code, err = _cli_list(url, monkeypatch)
        assert code == 3
        assert err == (
            "error: the database is at schema version 21 and this version of the service"
            f" needs {latest_version()}: run `iia migrate`"
        )
        ready, _, rs, _ = _api(url)
        assert rs == 503 and ready["error"]["code"] == "schema_outdated"
        assert "version 21" in ready["error"]["message"]
        assert migrate(url).applied
        assert _cli_list(url, monkeypatch)[0] == 0


def test_a_database_never_migrated(monkeypatch: pytest.MonkeyPatch) -> None:
    with fresh_database("iia_schema", migrated=False) as url:
        assert _cli_list(url, monkeypatch) == (
            3,
            "error: the database is not migrated: run `iia migrate`",
        )
        ready, terrains, rs, ts = _api(url)
        assert (rs, ts) == (503, 503)
        assert ready["error"]["message"] == "the database is not migrated: run `iia migrate`"
        assert terrains["error"]["code"] == "schema_outdated"
