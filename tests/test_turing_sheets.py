"""Turing-test sheets over the API: made from runs of mixed origin, shown anonymised, answered
by judges, analysed by the existing Turing analysis (checked against it on the CSV the
sheet exports and against counts made here)."""

from __future__ import annotations

import json
from collections.abc import Iterator
from typing import Any

import numpy as np
import psycopg
import pytest
from fastapi.testclient import TestClient
from pydantic import SecretStr

from service.app import create_app
from service.settings import Settings
from service.stats.turing import analyse, parse_turing_csv
from tests.support.stats import Terrain, add_run, create_terrain, drop_terrain, populate


@pytest.fixture(scope="module")
def mixed(database_url: str) -> Iterator[tuple[Terrain, dict[str, list[int]]]]:
    with psycopg.connect(database_url) as conn:
        t = create_terrain(conn)
        runs = populate(conn, t, per_category=2, seed=7)
        runs["IIA"] = [add_run(conn, t, "IIA", 0.5, 900 + k) for k in range(2)]
        yield t, runs
        drop_terrain(conn, t)


def _chosen(runs: dict[str, list[int]]) -> list[int]:
    return runs["H1"] + runs["H2"] + runs["IIA"] + runs["BOT"]


def test_a_sheet_shows_codes_and_lines_but_not_the_origin(
    client: TestClient, mixed: tuple[Terrain, dict[str, list[int]]], database_url: str
) -> None:
    t, runs = mixed
    ids = _chosen(runs)
    r = client.post("/turing/sheets", json={"terrain": t.name, "run_ids": ids, "title": "Mixed"})
    assert r.status_code == 201, r.text
    made = r.json()
    assert made["routes"] == 8 and made["judge_page"] == f"/viewer/sheet.html?id={made['sheet_id']}"
    key = {k["code"]: k for k in made["key"]}
    assert sorted(k["run_id"] for k in key.values()) == sorted(ids)
    assert {k["category"] for k in key.values() if k["is_human"]} == {"H1", "H2"}
    shown = client.get(f"/turing/sheets/{made['sheet_id']}")
    assert shown.status_code == 200
    sheet = shown.json()
    assert [x["code"] for x in sheet["routes"]] == [f"R{i:02d}" for i in range(1, 9)]
    assert set(sheet) == {"sheet_id", "title", "instructions", "terrain", "routes"}
    for route in sheet["routes"]:
        assert set(route) == {"code", "geometry"}
    text = json.dumps(sheet)
    for leak in ("H1", "H2", "IIA", "BOT", "human", "astar", "iia", "run_id", "category"):
        assert leak not in text, leak
    # the line shown is the run's samples, in order
    with psycopg.connect(database_url) as conn:
        for route in sheet["routes"]:
            run = key[route["code"]]["run_id"]
            pts = conn.execute(
                "SELECT ST_X(geom), ST_Y(geom) FROM iia.observation WHERE run_id = %s ORDER BY seq",
                (run,),
            ).fetchall()
            shown_xy = np.array(route["geometry"]["coordinates"])
            assert shown_xy.shape == (len(pts), 2)
            assert np.allclose(shown_xy, np.array(pts), atol=1e-8)


def _answers(key: list[dict[str, Any]], judge: str, right: int) -> dict[str, Any]:
    """A judge who gets the first `right` routes right and the others wrong."""
    return {
        "judge": judge,
        "answers": [
            {"code": k["code"], "human": k["is_human"] if i < right else not k["is_human"]}
            for i, k in enumerate(key)
        ],
    }


def test_answers_are_stored_and_analysed(
    client: TestClient, mixed: tuple[Terrain, dict[str, list[int]]], database_url: str
) -> None:
    t, runs = mixed
    made = client.post("/turing/sheets", json={"terrain": t.name, "run_ids": _chosen(runs)}).json()
    sid, key = made["sheet_id"], made["key"]
    assert client.post(f"/turing/sheets/{sid}/analysis").status_code == 405
    assert client.get(f"/turing/sheets/{sid}/analysis").status_code == 422  # no answers yet
    for judge, right in (("ann", 8), ("bob", 5), ("cy", 2)):
        r = client.post(f"/turing/sheets/{sid}/answers", json=_answers(key, judge, right))
        assert r.status_code == 201 and r.json()["stored"] == 8
    partial = {"judge": "dee", "answers": [{"code": key[0]["code"], "human": True}]}
    assert client.post(f"/turing/sheets/{sid}/answers", json=partial).status_code == 201
    with psycopg.connect(database_url) as conn:
        stored = conn.execute(
            "SELECT judge, count(*) FROM iia.turing_answer WHERE sheet_id = %s GROUP BY 1"
            " ORDER BY 1",
            (sid,),
        ).fetchall()
    assert stored == [("ann", 8), ("bob", 8), ("cy", 8), ("dee", 1)]
    res = client.get(f"/turing/sheets/{sid}/analysis").json()
    judges = {j["judge"]: j for j in res["judges"]}
    assert judges["ann"]["correct"] == 8 and judges["bob"]["correct"] == 5
    assert judges["cy"]["correct"] == 2 and judges["dee"]["responses"] == 1
    dee_right = int(key[0]["is_human"])
    assert res["trials"] == 25 and res["total_correct"] == 15 + dee_right
    # the same numbers as the existing analysis of the exported CSV
    csv_text = client.get(f"/turing/sheets/{sid}/answers.csv").text
    again = analyse(parse_turing_csv(csv_text), "UAH")
    for field in ("trials", "total_correct", "p_two_sided", "by_source", "judges"):
        assert res[field] == again[field], field
    # per category: how often its routes were called human, counted here
    calls: dict[str, list[int]] = {}
    for i, k in enumerate(key):
        said = [k["is_human"] if i < right else not k["is_human"] for right in (8, 5, 2)] + (
            [True] if i == 0 else []
        )
        calls.setdefault(k["category"], []).extend(int(s) for s in said)
    for row in res["by_category"]:
        c = calls[row["category"]]
        assert row["responses"] == len(c) and row["judged_human"] == sum(c)


def test_sheet_errors(
    client: TestClient, mixed: tuple[Terrain, dict[str, list[int]]], database_url: str
) -> None:
    t, runs = mixed
    ids = _chosen(runs)
    post = client.post
    assert post("/turing/sheets", json={"terrain": "nope", "run_ids": ids}).status_code == 404
    r = post("/turing/sheets", json={"terrain": t.name, "run_ids": [ids[0], ids[0]]})
    assert r.status_code == 422 and r.json()["error"]["field"] == "run_ids"
    assert post("/turing/sheets", json={"terrain": t.name, "run_ids": [ids[0]]}).status_code == 422
    r = post("/turing/sheets", json={"terrain": t.name, "run_ids": [ids[0], 10**12]})
    assert r.status_code == 404
    with psycopg.connect(database_url) as conn:
        other = create_terrain(conn)
        try:
            foreign = add_run(conn, other, "H1", 0.5, 1)
            r = post("/turing/sheets", json={"terrain": t.name, "run_ids": [ids[0], foreign]})
            assert r.status_code == 422 and "not on terrain" in r.json()["error"]["message"]
        finally:
            drop_terrain(conn, other)
    sid = post("/turing/sheets", json={"terrain": t.name, "run_ids": ids[:3]}).json()["sheet_id"]
    url = f"/turing/sheets/{sid}/answers"
    assert (
        post(url, json={"judge": "x", "answers": [{"code": "R99", "human": True}]}).status_code
        == 422
    )
    twice = {"judge": "x", "answers": [{"code": "R01", "human": True}] * 2}
    assert post(url, json=twice).status_code == 422
    ok = {"judge": "x", "answers": [{"code": "R01", "human": True}]}
    assert post(url, json=ok).status_code == 201
    again = post(url, json=ok)
    assert again.status_code == 409 and again.json()["error"]["field"] == "judge"
    assert post(url, json={"judge": " ", "answers": ok["answers"]}).status_code == 422
    assert client.get("/turing/sheets/999999").status_code == 404
    listed = client.get("/turing/sheets", params={"terrain": t.name}).json()
    mine = next(s for s in listed if s["sheet_id"] == sid)
    assert mine["routes"] == 3 and mine["judges"] == 1


def test_key_and_writes_need_the_api_key(
    database_url: str, mixed: tuple[Terrain, dict[str, list[int]]]
) -> None:
    t, runs = mixed
    settings = Settings(database_url=database_url, api_key=SecretStr("s3cret"))  # type: ignore[arg-type]
    with TestClient(create_app(settings)) as c:
        body = {"terrain": t.name, "run_ids": _chosen(runs)[:2]}
        assert c.post("/turing/sheets", json=body).status_code == 401
        made = c.post("/turing/sheets", json=body, headers={"X-API-Key": "s3cret"})
        assert made.status_code == 201
        sid = made.json()["sheet_id"]
        assert c.get(f"/turing/sheets/{sid}").status_code == 200  # judges read freely
        answer = {"judge": "k", "answers": [{"code": "R01", "human": False}]}
        assert c.post(f"/turing/sheets/{sid}/answers", json=answer).status_code == 401
        assert c.get(f"/turing/sheets/{sid}/analysis").status_code == 401
        assert c.get(f"/turing/sheets/{sid}/answers.csv").status_code == 401
        r = c.post(f"/turing/sheets/{sid}/answers", json=answer, headers={"X-API-Key": "s3cret"})
        assert r.status_code == 201
