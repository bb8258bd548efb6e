"""Turing-test sheets: make one from chosen runs, show it to judges (anonymised), take their
answers, analyse them (service/viewer/sheets.py). Everything that reveals the key — making a
sheet, the analysis, the CSV — and every write needs the API key when one is set."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Path, Query, Response, status

from service.api.deps import Conn, WriteAccess
from service.viewer.sheets import (
    Answers,
    NewSheet,
    analyse_sheet,
    create_sheet,
    list_sheets,
    matrix_csv,
    sheet_matrix,
    show_sheet,
    submit_answers,
)

router = APIRouter(tags=["turing"])
SheetId = Path(ge=1, le=2**31 - 1, description="The sheet's id.")


@router.post("/turing/sheets", status_code=status.HTTP_201_CREATED, dependencies=[WriteAccess])
def post_sheet(conn: Conn, body: NewSheet) -> dict[str, Any]:
    """Make a sheet of 2–200 runs of one terrain (any mix of categories) in a random order
    with codes R01, R02, …; answers its id, the judges' page and the key (code → run,
    category, source, human or not). 404: unknown terrain or run; 422: a run of another
    terrain, twice, or without observations or a planned path."""
    out = create_sheet(conn, body)
    conn.commit()
    return out


@router.get("/turing/sheets")
def get_sheets(
    conn: Conn, terrain: str | None = Query(None, min_length=1, max_length=200)
) -> list[dict[str, Any]]:
    """Sheets, newest first (at most 500), with their route and judge counts."""
    return list_sheets(conn, terrain)


@router.get("/turing/sheets/{sheet_id}")
def get_sheet(conn: Conn, sheet_id: int = SheetId) -> dict[str, Any]:
    """The sheet as a judge sees it: title, instructions, terrain and, per route, its code
    and line (GeoJSON in the terrain's coordinates); nothing tells a route's origin."""
    return show_sheet(conn, sheet_id)


@router.post(
    "/turing/sheets/{sheet_id}/answers",
    status_code=status.HTTP_201_CREATED,
    dependencies=[WriteAccess],
)
def post_answers(conn: Conn, body: Answers, sheet_id: int = SheetId) -> dict[str, Any]:
    """Store one judge's answers (`human` true or false per code; codes left out are no
    answer). 409: this judge has answered the sheet already; 422: a code not on the sheet."""
    out = submit_answers(conn, sheet_id, body)
    conn.commit()
    return out


@router.get("/turing/sheets/{sheet_id}/analysis", dependencies=[WriteAccess])
def get_analysis(conn: Conn, sheet_id: int = SheetId) -> dict[str, Any]:
    """The Turing analysis of the stored answers (per judge and in total against chance,
    exact binomial tests, per route; as `iia turing`), the share judged human per category,
    and the key. 422 while no judge has answered."""
    return analyse_sheet(conn, sheet_id)


@router.get(
    "/turing/sheets/{sheet_id}/answers.csv",
    response_class=Response,
    dependencies=[WriteAccess],
    responses={200: {"content": {"text/csv": {}}}},
)
def get_answers_csv(conn: Conn, sheet_id: int = SheetId) -> Response:
    """The answers in the wide layout `iia turing` reads (route ids of human routes start with
    UAH; T: the judge identified the origin correctly)."""
    text = matrix_csv(sheet_matrix(conn, sheet_id))
    return Response(text, media_type="text/csv")
