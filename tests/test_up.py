"""`iia up --no-serve`: the demo terrains are loaded once, and a second run changes nothing."""

from __future__ import annotations

import json
import os
import shlex

import psycopg
from fastapi.testclient import TestClient
from typer.testing import CliRunner

from service.app import create_app
from service.cli.main import app as cli
from service.cli.up import example_request
from service.settings import Settings
from tests.support.database import fresh_database


def test_up_loads_the_demo_terrains_once_and_the_example_request_works() -> None:
    with fresh_database("iia_up") as url:
        old = os.environ.get("IIA_DATABASE_URL")
        os.environ["IIA_DATABASE_URL"] = url
        try:
            first = CliRunner().invoke(cli, ["up", "--no-serve"])
            assert first.exit_code == 0, first.output
            assert "loaded terrain 'altona'" in first.output
            second = CliRunner().invoke(cli, ["up", "--no-serve"])
            assert second.exit_code == 0 and "loaded terrain" not in second.output
        finally:
            if old is None:
                os.environ.pop("IIA_DATABASE_URL")
            else:
                os.environ["IIA_DATABASE_URL"] = old
        with psycopg.connect(url) as conn:
            counts: dict[str, int] = dict(
                conn.execute(
                    "SELECT t.name, count(n.id) FROM iia.terrain t"
                    " JOIN iia.navpoint n ON n.terrain_id = t.id GROUP BY t.name"
                ).fetchall()
            )
            configs = conn.execute(
                "SELECT count(*) FROM iia.route_config rc JOIN iia.terrain t"
                " ON t.id = rc.terrain_id WHERE t.name IN ('altona', 'helsinki')"
            ).fetchone()
            profile = conn.execute(
                "SELECT terrain_id, fit->>'shipped' FROM iia.param_profile"
                " WHERE name = 'realistic-walker'"
            ).fetchone()
            legs: dict[str, int] = dict(
                conn.execute(
                    "SELECT t.name, count(*) FROM iia.run r JOIN iia.terrain t"
                    " ON t.id = r.terrain_id WHERE r.category = 'LEGS' GROUP BY t.name"
                ).fetchall()
            )
            obstacles = conn.execute("SELECT count(*) FROM iia.obstacle").fetchone()
        assert counts["altona"] == 1719 and counts["helsinki"] > 1000
        assert configs == (8,) and obstacles is not None and obstacles[0] > 400
        # the shipped realistic profile (global) and the shipped walks, cut into legs
        assert profile == (None, "true")
        assert set(legs) == {"walk-hamburg", "walk-luebeck", "walk-stockholm"}
        assert legs["walk-stockholm"] > 20
        # the request `iia up` prints, sent to the app
        words = shlex.split(example_request("127.0.0.1", 8000))
        body = json.loads(words[words.index("-d") + 1])
        path = words[words.index("POST") + 1].removeprefix("http://127.0.0.1:8000")
        with TestClient(create_app(Settings(database_url=url))) as client:  # type: ignore[arg-type]
            resp = client.post(path, json=body)
        assert resp.status_code == 201, resp.text
        route = resp.json()
        assert route["navpoints"][0] == route["start"] and route["seed"] == 3
        assert route["length"] >= route["straight_line_distance"] > 0
