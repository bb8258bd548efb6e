"""`iia load navgraph|configs` through Typer's CliRunner, against the disposable database."""

from __future__ import annotations

import json
from pathlib import Path

import psycopg
from typer.testing import CliRunner

from service.cli.main import app
from tests.test_load_navgraph import counts, csv_dump, dump
from tests.test_load_osm import ALTONA

runner = CliRunner()


def test_load_navgraph_json_then_replace(tmp_path: Path, conn: psycopg.Connection) -> None:
    path = dump(tmp_path)
    result = runner.invoke(app, ["load", "navgraph", "--terrain", "cli-nav", str(path), "--json"])
    assert result.exit_code == 0, result.output
    assert json.loads(result.stdout)["counts"] == {"navpoints": 4, "reachspecs": 3}
    again = runner.invoke(app, ["load", "navgraph", "--terrain", "cli-nav", str(path)])
    assert again.exit_code == 2
    # the CLI's own words, no Python keyword (it said "(replace=True)")
    assert "terrain 'cli-nav' exists already; use --replace to replace it" in again.stderr
    assert "replace=True" not in again.stderr
    replaced = runner.invoke(app, ["load", "navgraph", "--terrain", "cli-nav", str(path),
                                   "--replace"])  # fmt: skip
    assert replaced.exit_code == 0, replaced.output
    assert "replaced terrain 'cli-nav'" in replaced.stdout


def test_a_missing_json_file_is_one_line_not_a_traceback(tmp_path: Path) -> None:
    """The format is sniffed from a .json file's head before the load checks that it exists."""
    missing = tmp_path / "nowhere.navgraph.json"
    result = runner.invoke(app, ["load", "navgraph", "--terrain", "cli-missing", str(missing)])
    assert result.exit_code == 2
    assert result.stderr.strip() == f"error: {missing}: no such file"
    assert result.exception is None or isinstance(result.exception, SystemExit)


def test_load_navgraph_csv_and_bad_file(tmp_path: Path, conn: psycopg.Connection) -> None:
    path = csv_dump(tmp_path)
    ok = runner.invoke(app, ["load", "navgraph", "--terrain", "cli-csv", str(path)])
    assert ok.exit_code == 0, ok.output
    assert "4 navpoints, 3 reachspecs" in ok.stdout
    (tmp_path / "m.reachspecs.csv").write_text("from,to\nMap.PathNode0,Nope\n")
    before = counts(conn)
    bad = runner.invoke(app, ["load", "navgraph", "--terrain", "cli-csv2", str(path)])
    assert bad.exit_code == 2
    assert "m.reachspecs.csv:2" in bad.stderr and "unknown navpoint 'Nope'" in bad.stderr
    assert "Traceback" not in bad.output
    assert counts(conn) == before


def test_load_osm_and_configs(tmp_path: Path, conn: psycopg.Connection) -> None:
    result = runner.invoke(app, ["load", "navgraph", "--terrain", "cli-osm", str(ALTONA),
                                 "--all-components", "--json"])  # fmt: skip
    assert result.exit_code == 0, result.output
    assert json.loads(result.stdout)["counts"]["navpoints"] == 1738
    cfg = tmp_path / "c.csv"
    cfg.write_text("name,start,destination\nA,node/388309596,node/6480674986\n")
    loaded = runner.invoke(app, ["load", "configs", "--terrain", "cli-osm", str(cfg)])
    assert loaded.exit_code == 0, loaded.output
    assert "1 configs, 1 created" in loaded.stdout
    missing = runner.invoke(app, ["load", "configs", "--terrain", "nowhere", str(cfg)])
    assert missing.exit_code == 2 and "no terrain named 'nowhere'" in missing.stderr
