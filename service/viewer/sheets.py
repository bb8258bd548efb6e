"""Turing-test sheets (dissertation §6.3): a sheet of anonymised routes of mixed origin, the
judges' answers, and their analysis by `service.stats.turing.analyse`.

A sheet is made from chosen runs of one terrain. Each route gets a code (`R01`, `R02`, … in a
random order drawn from the system's randomness, so neither the order of the request nor
the codes tell the origin) and its line is frozen: the run's samples when it has any (what
a judge of the dissertation saw), else its planned path, thinned evenly to at most
`SHEET_TRACK_POINTS` vertices. What a judge gets (`show_sheet`) holds the codes and lines
only; the key (run, category, human or not) is the experimenter's (`sheet_key`,
`analyse_sheet`).
"""

from __future__ import annotations

import csv
import io
import secrets
from collections.abc import Sequence
from typing import Any

import psycopg
from psycopg.rows import dict_row
from pydantic import BaseModel, ConfigDict, Field

from service.errors import Conflict, InvalidInput, NotFound
from service.stats.bands import HUMAN_CATEGORIES
from service.stats.turing import TuringMatrix, analyse
from service.terrains import terrain_id

SHEET_TRACK_POINTS = 2000
MAX_ROUTES = 200
#: Route names in the analysis matrix start with this when the route is human (the default
#: prefix of `iia turing`, so the CSV export analyses without options).
HUMAN_PREFIX = "UAH"


class NewSheet(BaseModel):
    """Runs of one terrain to put on a sheet, and what the judges read."""

    model_config = ConfigDict(extra="forbid")

    terrain: str = Field(min_length=1, max_length=200)
    run_ids: list[int] = Field(min_length=2, max_length=MAX_ROUTES)
    title: str = Field(default="Human or not?", min_length=1, max_length=200)
    instructions: str | None = Field(default=None, max_length=5000)
    human_categories: list[str] = Field(
        default=list(HUMAN_CATEGORIES),
        max_length=50,
        description="Runs of these categories (or of source human) are the human routes.",
    )


class Answer(BaseModel):
    model_config = ConfigDict(extra="forbid")

    code: str = Field(min_length=1, max_length=20)
    human: bool


class Answers(BaseModel):
    """One judge's answers; routes left out are 'no answer'."""

    model_config = ConfigDict(extra="forbid")

    judge: str = Field(min_length=1, max_length=200, pattern=r"\S")
    answers: list[Answer] = Field(min_length=1, max_length=MAX_ROUTES)


_RUNS = """
SELECT r.id, r.category, r.source, r.terrain_id,
       EXISTS (SELECT 1 FROM iia.observation o WHERE o.run_id = r.id) AS observed,
       r.geom IS NOT NULL AS planned
FROM iia.run r WHERE r.id = ANY(%s)
"""

# The samples thinned evenly (first and last kept), or the planned path; 2-D.
_INSERT_ROUTE = """
INSERT INTO iia.turing_sheet_route (sheet_id, code, position, run_id, category, source,
                                    is_human, geom)
SELECT %(sheet)s, %(code)s, %(pos)s, r.id, r.category, r.source, %(human)s,
       ST_Force2D(coalesce(
           (SELECT ST_MakeLine(o.geom ORDER BY o.seq) FROM iia.observation o
            WHERE o.run_id = r.id
              AND (o.seq %% greatest(1, ceil(%(n)s::float8 / %(cap)s))::int = 0
                   OR o.seq = %(last)s)),
           r.geom))
FROM iia.run r WHERE r.id = %(run)s
"""


def create_sheet(conn: psycopg.Connection, body: NewSheet) -> dict[str, Any]:
    """Store a sheet of the runs in a random order; returns its id, the judges' page and the
    key. 404: unknown terrain or run; 422: a run of another terrain, without a line, or twice."""
    tid = terrain_id(conn, body.terrain)
    if len(set(body.run_ids)) != len(body.run_ids):
        raise InvalidInput("a run appears twice on the sheet", field="run_ids")
    rows = {r[0]: r for r in conn.execute(_RUNS, (body.run_ids,)).fetchall()}
    if missing := [i for i in body.run_ids if i not in rows]:
        raise NotFound(f"no run with id {missing[0]}", field="run_ids")
    if other := [i for i in body.run_ids if rows[i][3] != tid]:
        raise InvalidInput(f"run {other[0]} is not on terrain {body.terrain!r}", field="run_ids")
    if blank := [i for i in body.run_ids if not (rows[i][4] or rows[i][5])]:
        raise InvalidInput(
            f"run {blank[0]} has neither observations nor a planned path", field="run_ids"
        )
    humans = set(body.human_categories)
    order = list(body.run_ids)
    secrets.SystemRandom().shuffle(order)
    with conn.transaction():
        row = conn.execute(
            "INSERT INTO iia.turing_sheet (terrain_id, title, instructions) VALUES (%s, %s, %s)"
            " RETURNING id",
            (tid, body.title, body.instructions),
        ).fetchone()
        assert row is not None
        sheet = int(row[0])
        for pos, run in enumerate(order, start=1):
            stats = conn.execute(
                "SELECT count(*), max(seq) FROM iia.observation WHERE run_id = %s", (run,)
            ).fetchone()
            assert stats is not None
            cat, source = rows[run][1], rows[run][2]
            conn.execute(
                _INSERT_ROUTE,
                {
                    "sheet": sheet,
                    "code": f"R{pos:02d}",
                    "pos": pos,
                    "run": run,
                    "human": source == "human" or cat in humans,
                    "n": int(stats[0]),
                    "cap": SHEET_TRACK_POINTS - 1,
                    "last": stats[1],
                },
            )
    return {
        "sheet_id": sheet,
        "terrain": body.terrain,
        "title": body.title,
        "routes": len(order),
        "judge_page": f"/viewer/sheet.html?id={sheet}",
        "key": sheet_key(conn, sheet),
    }


def _sheet_row(conn: psycopg.Connection, sheet_id: int) -> dict[str, Any]:
    with conn.cursor(row_factory=dict_row) as cur:
        row = cur.execute(
            "SELECT s.id, s.title, s.instructions, s.created_at, t.name AS terrain"
            " FROM iia.turing_sheet s JOIN iia.terrain t ON t.id = s.terrain_id WHERE s.id = %s",
            (sheet_id,),
        ).fetchone()
    if row is None:
        raise NotFound(f"no Turing sheet with id {sheet_id}", field="sheet_id")
    return row


def show_sheet(conn: psycopg.Connection, sheet_id: int) -> dict[str, Any]:
    """The sheet as a judge sees it: title, instructions, terrain, and per route its code and
    line (GeoJSON, terrain coordinates) — nothing that tells its origin."""
    sheet = _sheet_row(conn, sheet_id)
    rows = conn.execute(
        "SELECT code, ST_AsGeoJSON(geom)::json FROM iia.turing_sheet_route"
        " WHERE sheet_id = %s ORDER BY position",
        (sheet_id,),
    ).fetchall()
    return {
        "sheet_id": sheet["id"],
        "title": sheet["title"],
        "instructions": sheet["instructions"],
        "terrain": sheet["terrain"],
        "routes": [{"code": r[0], "geometry": r[1]} for r in rows],
    }


def sheet_key(conn: psycopg.Connection, sheet_id: int) -> list[dict[str, Any]]:
    """The experimenter's key: per code the run, its category and source, human or not."""
    _sheet_row(conn, sheet_id)
    with conn.cursor(row_factory=dict_row) as cur:
        return cur.execute(
            "SELECT code, run_id, category, source, is_human FROM iia.turing_sheet_route"
            " WHERE sheet_id = %s ORDER BY position",
            (sheet_id,),
        ).fetchall()


def submit_answers(conn: psycopg.Connection, sheet_id: int, body: Answers) -> dict[str, Any]:
    """Store one judge's answers (all or nothing). 409: the judge has answered this sheet;
    422: a code not on the sheet, or given twice."""
    _sheet_row(conn, sheet_id)
    judge = body.judge.strip()
    codes = {r[0] for r in conn.execute(
        "SELECT code FROM iia.turing_sheet_route WHERE sheet_id = %s", (sheet_id,)
    ).fetchall()}  # fmt: skip
    seen: set[str] = set()
    for i, a in enumerate(body.answers):
        if a.code not in codes:
            raise InvalidInput(f"route {a.code!r} is not on this sheet", field=f"answers.{i}.code")
        if a.code in seen:
            raise InvalidInput(f"route {a.code!r} is answered twice", field=f"answers.{i}.code")
        seen.add(a.code)
    with conn.transaction():
        done = conn.execute(
            "SELECT 1 FROM iia.turing_answer WHERE sheet_id = %s AND judge = %s LIMIT 1",
            (sheet_id, judge),
        ).fetchone()
        if done:
            raise Conflict(f"judge {judge!r} has already answered this sheet", field="judge")
        with conn.cursor() as cur:
            cur.executemany(
                "INSERT INTO iia.turing_answer (sheet_id, judge, code, judged_human)"
                " VALUES (%s, %s, %s, %s)",
                [(sheet_id, judge, a.code, a.human) for a in body.answers],
            )
    return {"sheet_id": sheet_id, "judge": judge, "stored": len(body.answers)}


def _route_name(code: str, category: str, is_human: bool) -> str:
    if is_human:
        return f"{HUMAN_PREFIX}-{code}"
    prefix = category if not category.upper().startswith(HUMAN_PREFIX) else f"ALG-{category}"
    return f"{prefix}-{code}"


def sheet_matrix(conn: psycopg.Connection, sheet_id: int) -> TuringMatrix:
    """The stored answers as the Turing analysis' matrix: a row per route (named by its key,
    human routes starting with `HUMAN_PREFIX`), a column per judge, True where the judge
    identified the route's origin correctly."""
    key = sheet_key(conn, sheet_id)
    rows = conn.execute(
        "SELECT judge, code, judged_human FROM iia.turing_answer WHERE sheet_id = %s"
        " ORDER BY judge, code",
        (sheet_id,),
    ).fetchall()
    judges = sorted({r[0] for r in rows})
    given = {(r[0], r[1]): bool(r[2]) for r in rows}
    cells: list[list[bool | None]] = []
    for k in key:
        line: list[bool | None] = []
        for j in judges:
            a = given.get((j, k["code"]))
            line.append(None if a is None else a == k["is_human"])
        cells.append(line)
    names = [_route_name(k["code"], k["category"], k["is_human"]) for k in key]
    return TuringMatrix(judges, names, cells)


def matrix_csv(matrix: TuringMatrix) -> str:
    """The wide CSV `iia turing` reads: route, then a T/F/blank column per judge."""
    out = io.StringIO()
    w = csv.writer(out, lineterminator="\n")
    w.writerow(["route", *matrix.judges])
    for name, line in zip(matrix.routes, matrix.cells, strict=True):
        w.writerow([name, *("" if c is None else ("T" if c else "F") for c in line)])
    return out.getvalue()


def _by_category(key: Sequence[dict[str, Any]], matrix: TuringMatrix) -> list[dict[str, Any]]:
    out: dict[str, dict[str, Any]] = {}
    for k, line in zip(key, matrix.cells, strict=True):
        d = out.setdefault(
            k["category"],
            {"category": k["category"], "human": k["is_human"], "routes": 0, "responses": 0,
             "judged_human": 0},
        )  # fmt: skip
        d["routes"] += 1
        for c in line:
            if c is None:
                continue
            d["responses"] += 1
            d["judged_human"] += int(c == k["is_human"])
    for d in out.values():
        d["judged_human_share"] = d["judged_human"] / d["responses"] if d["responses"] else None
    return sorted(out.values(), key=lambda d: (not d["human"], d["category"]))


def analyse_sheet(conn: psycopg.Connection, sheet_id: int) -> dict[str, Any]:
    """`service.stats.turing.analyse` of the stored answers, with the key and the share of
    routes judged human per category. 422 while no judge has answered."""
    key = sheet_key(conn, sheet_id)
    matrix = sheet_matrix(conn, sheet_id)
    if not matrix.judges:
        raise InvalidInput("no judge has answered this sheet yet", field="sheet_id")
    result = analyse(matrix, HUMAN_PREFIX)
    return {"sheet_id": sheet_id, **result, "by_category": _by_category(key, matrix), "key": key}


def list_sheets(conn: psycopg.Connection, terrain: str | None) -> list[dict[str, Any]]:
    """Sheets (newest first) with their route and judge counts."""
    tid = terrain_id(conn, terrain) if terrain is not None else None
    with conn.cursor(row_factory=dict_row) as cur:
        rows = cur.execute(
            "SELECT s.id AS sheet_id, t.name AS terrain, s.title, s.created_at,"
            " (SELECT count(*) FROM iia.turing_sheet_route r WHERE r.sheet_id = s.id) AS routes,"
            " (SELECT count(DISTINCT judge) FROM iia.turing_answer a WHERE a.sheet_id = s.id)"
            "   AS judges"
            " FROM iia.turing_sheet s JOIN iia.terrain t ON t.id = s.terrain_id"
            " WHERE (%(tid)s::int IS NULL OR s.terrain_id = %(tid)s)"
            " ORDER BY s.id DESC LIMIT 500",
            {"tid": tid},
        ).fetchall()
    for r in rows:
        r["created_at"] = r["created_at"].isoformat()
    return rows
