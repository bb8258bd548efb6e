"""The metric catalogue is the one declaration: the database's catalogue view, the stored
tables' columns, the long form's metrics and the SQL defaults all follow it."""

from __future__ import annotations

import psycopg
from fastapi.testclient import TestClient
from psycopg import sql

from service.app import create_app
from service.metric_catalogue import (
    BANDED,
    CATALOGUE,
    COLUMNS,
    REPORTED,
    STATISTICS,
    THRESHOLDS,
    VALIDATED,
    interval_method,
)
from service.settings import Settings


def test_the_sql_catalogue_is_the_python_one(conn: psycopg.Connection) -> None:
    rows = conn.execute(
        "SELECT name, sql_type, unit, label, title, report_order, interval_method, reported,"
        " banded, validated, realism_feature, stored FROM iia_api.metric"
    ).fetchall()
    want = [
        (m.name, m.sql_type, m.unit, m.label, m.title, m.report, m.interval, m.reported,
         m.banded, m.validated, m.realism_feature, m.stored)
        for m in CATALOGUE
    ]  # fmt: skip
    assert rows == want


def test_stored_tables_and_views_carry_every_column(conn: psycopg.Connection) -> None:
    def columns(schema: str, table: str) -> list[str]:
        return [
            r[0]
            for r in conn.execute(
                "SELECT column_name FROM information_schema.columns"
                " WHERE table_schema = %s AND table_name = %s ORDER BY ordinal_position",
                (schema, table),
            )
        ]

    assert columns("iia_api", "run_metrics")[6:] == list(COLUMNS)
    for table in ("run_metric_store", "measured_run"):
        assert set(COLUMNS) <= set(columns("iia", table)), table


def test_long_form_lists_the_statistics_in_report_order(conn: psycopg.Connection) -> None:
    body = conn.execute(
        "SELECT prosrc FROM pg_proc WHERE oid = 'iia_api.metric_pairs(iia_api.run_metrics)'"
        "::regprocedure"
    ).fetchone()
    assert body is not None
    positions = [body[0].index(f"('{m}',") for m in STATISTICS]
    assert positions == sorted(positions)
    assert "efficiency" in STATISTICS and interval_method("efficiency") == "t"


def test_sql_defaults_are_the_catalogue_thresholds(conn: psycopg.Connection) -> None:
    for name, value in THRESHOLDS.items():
        row = conn.execute("SELECT iia_api.threshold_default(%s)", (name,)).fetchone()
        assert row == (value,), name


def test_flag_subsets() -> None:
    """The dissertation's choices (§5.4, Tables 5.22–5.23): five banded metrics, four of them
    validated (MCDD failed), each reported with an interval."""
    assert BANDED == ("cd", "ccd", "mcdd", "nrd_r", "hrl")
    assert VALIDATED == ("cd", "ccd", "nrd_r", "hrl")
    assert set(BANDED) <= set(REPORTED) <= set(STATISTICS)
    assert interval_method("cd") == "wilcoxon" and interval_method("mcdd") == "exponential"


def test_get_metrics_serves_the_catalogue(conn: psycopg.Connection, settings: Settings) -> None:
    """GET /metrics lists what `iia_api.metric` lists, in its order, and the defaults."""
    with TestClient(create_app(settings)) as client:
        r = client.get("/metrics")
    assert r.status_code == 200
    body = r.json()
    cols = [c for c in body["metrics"][0]]
    rows = conn.execute(
        sql.SQL("SELECT {} FROM iia_api.metric").format(
            sql.SQL(", ").join(map(sql.Identifier, cols))
        )
    ).fetchall()
    assert [tuple(m[c] for c in cols) for m in body["metrics"]] == rows
    assert body["thresholds"] == {"v_min": 0.01905, "ccd_jitter_deg": 0.0, "hrl_jitter_deg": 0.005}
    hrl = next(m for m in body["metrics"] if m["name"] == "hrl")
    assert hrl["banded"] and hrl["validated"] and hrl["report_order"] == 10
