"""The CSV navgraph's direct path (client-checked, binary COPY into the graph tables, EWKB
computed in the client) against the staging path (COPY into staging, checks and INSERT …
SELECT in SQL): the same stored rows, geometry included, on random graphs; every input the
direct path cannot vouch for goes the staging path, with its error and nothing stored."""

from __future__ import annotations

import random
from pathlib import Path
from typing import Any

import psycopg
import pytest

import loaders.graph
import loaders.navgraph
from loaders.navgraph import load_navgraph
from service.errors import LoadError
from tests.test_load_navgraph import counts

NAV_COLUMNS = "id,kind,x,y,z,flags"
REACH_COLUMNS = "from,to,cost_factor,collision_radius,flags,one_way,length"


def _number(rnd: random.Random) -> str:
    v = rnd.uniform(-5e4, 5e4)
    return rnd.choice([repr(v), f"{v:.2f}", str(int(v)), f"{v:.6e}", f"{v / 1e9!r}", "-0", ".5"])


def random_graph(rnd: random.Random, n: int, m: int) -> tuple[list[str], list[str]]:
    """CSV lines (no header) of n navpoints and m reachspecs, every optional column varied."""
    ids = [rnd.choice(["Map.PathNode", "Ünïcode.Nœud", "n"]) + str(i) for i in range(n)]
    words = ["door", "ladder", "jump", "Ω"]
    nav = []
    for ext in ids:
        z = rnd.choice(["", _number(rnd)])
        kind = rnd.choice(["", "pathnode", "playerstart", "InventorySpot"])
        flags = "|".join(rnd.sample(words, rnd.randrange(3)))
        nav.append(f"{ext},{kind},{_number(rnd)},{_number(rnd)},{z},{flags}")
    reach = []
    for _ in range(m):
        a, b = rnd.sample(ids, 2)
        cost = rnd.choice(["", "1", "2.5", repr(rnd.uniform(1, 9))])
        radius = rnd.choice(["", "0", "72", repr(rnd.uniform(0, 200))])
        flags = "|".join(rnd.sample(words, rnd.randrange(3)))
        one_way = rnd.choice(["", "true", "false", "t", "f", "1", "0", "TRUE", "yes", "off"])
        length = rnd.choice(["", "", repr(rnd.uniform(0, 1e4)), "0"])
        reach.append(f"{a},{b},{cost},{radius},{flags},{one_way},{length}")
    return nav, reach


def write(folder: Path, nav: list[str], reach: list[str], end: str = "\n") -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "g.navpoints.csv"
    path.write_bytes(end.join([NAV_COLUMNS, *nav]).encode() + end.encode())
    (folder / "g.reachspecs.csv").write_bytes(end.join([REACH_COLUMNS, *reach]).encode())
    return path


def rows(conn: psycopg.Connection, terrain: str) -> dict[str, list[tuple[Any, ...]]]:
    """The terrain's navpoints and reachspecs in id order, geometry as EWKB and stored size."""
    nav = conn.execute(
        "SELECT n.ext_id, n.kind, n.flags, ST_AsEWKB(n.geom), pg_column_size(n.geom)"
        " FROM iia.navpoint n JOIN iia.terrain t ON t.id = n.terrain_id WHERE t.name = %s"
        " ORDER BY n.id",
        (terrain,),
    ).fetchall()
    reach = conn.execute(
        "SELECT a.ext_id, b.ext_id, r.length, r.cost_factor, r.collision_radius, r.flags,"
        " r.two_way, ST_AsEWKB(r.geom), pg_column_size(r.geom) FROM iia.reachspec r"
        " JOIN iia.terrain t ON t.id = r.terrain_id JOIN iia.navpoint a ON a.id = r.source"
        " JOIN iia.navpoint b ON b.id = r.target WHERE t.name = %s ORDER BY r.id",
        (terrain,),
    ).fetchall()
    return {"navpoints": nav, "reachspecs": reach}


def staging(monkeypatch: pytest.MonkeyPatch) -> None:
    """Every following load takes the staging path."""
    monkeypatch.setattr(loaders.navgraph, "load_csv_direct", lambda *_: False)


@pytest.mark.parametrize("bulk", [False, True])
@pytest.mark.parametrize("end", ["\n", "\r\n"])
def test_direct_and_staging_store_the_same_rows(
    tmp_path: Path, conn: psycopg.Connection, monkeypatch: pytest.MonkeyPatch, bulk: bool, end: str
) -> None:
    if bulk:
        monkeypatch.setattr(loaders.graph, "is_bulk", lambda *_: True)
    nav, reach = random_graph(random.Random(16 + bulk + len(end)), 400, 1500)
    path = write(tmp_path, nav, reach, end)
    name = f"{'bulk' if bulk else 'rows'}-{len(end)}"
    direct = load_navgraph(conn, f"direct-{name}", path)
    assert "copy_navpoints" not in direct.seconds  # the direct path, no staging
    with monkeypatch.context() as m:
        staging(m)
        staged = load_navgraph(conn, f"staged-{name}", path)
    assert "copy_navpoints" in staged.seconds
    assert direct.counts == staged.counts == {"navpoints": 400, "reachspecs": 1500}
    a, b = rows(conn, f"direct-{name}"), rows(conn, f"staged-{name}")
    assert a == b
    assert [r[0] for r in a["navpoints"]] == [line.split(",")[0] for line in nav]  # file order
    srid = conn.execute(
        "SELECT DISTINCT ST_SRID(geom) FROM iia.reachspec r JOIN iia.terrain t"
        " ON t.id = r.terrain_id WHERE t.name = %s",
        (f"direct-{name}",),
    ).fetchall()
    assert srid == [(0,)]


def test_replace_and_srid(
    tmp_path: Path, conn: psycopg.Connection, monkeypatch: pytest.MonkeyPatch
) -> None:
    """--replace takes the direct path too; a terrain.json SRID is in the EWKB."""
    nav, reach = random_graph(random.Random(3), 50, 120)
    path = write(tmp_path, nav, reach)
    (tmp_path / "g.terrain.json").write_text('{"srid": 3857, "unit_m": 1}')
    load_navgraph(conn, "replaced", path)
    report = load_navgraph(conn, "replaced", path, replace=True)
    assert "copy_navpoints" not in report.seconds
    with monkeypatch.context() as m:
        staging(m)
        load_navgraph(conn, "staged-srid", path)
    assert rows(conn, "replaced") == rows(conn, "staged-srid")
    assert conn.execute(
        "SELECT DISTINCT ST_SRID(n.geom) FROM iia.navpoint n JOIN iia.terrain t"
        " ON t.id = n.terrain_id WHERE t.name = 'replaced'"
    ).fetchall() == [(3857,)]


NAV = ["a,,0,0,0,", "b,,3,4,0,door", "c,kind,6,8,1.5,"]
REACH = ["a,b,,,,,", "b,c,2,72,ladder,true,"]

#: Input the direct path refuses (the staging path decides): (file, line index, new line),
#: the first bad line; "compensating" changes the next line as well.
REFUSED = {
    "duplicate": ("nav", 2, "a,,6,8,1.5,"),
    "unknown": ("reach", 1, "b,zz,,,,,"),
    "self": ("reach", 1, "b,b,,,,,"),
    "cost": ("reach", 0, "a,b,0.5,,,,"),
    "radius": ("reach", 0, "a,b,,-1,,,"),
    "length": ("reach", 0, "a,b,,,,,-2"),
    "missing x": ("nav", 1, "b,,,4,0,"),
    "overflow": ("nav", 1, "b,,1e400,4,0,"),
    "underflow": ("nav", 1, "b,,1e-400,4,0,"),
    "range": ("nav", 1, "b,,2e10,4,0,"),
    "nan": ("nav", 1, "b,,NaN,4,0,"),
    "quoted empty kind": ("nav", 1, 'b,"",3,4,0,'),
    "long id": ("nav", 1, "é" * 501 + ",,3,4,0,"),
    "boolean": ("reach", 1, "b,c,,,,maybe,"),
    "fields": ("nav", 1, "b,,3,4,0,,extra"),
    "empty id": ("nav", 1, ",,3,4,0,"),
    "compensating": ("nav", 1, "b,,3,4,0"),
}


@pytest.mark.parametrize("case", sorted(REFUSED))
def test_refused_input_errors_as_staging_and_stores_nothing(
    tmp_path: Path, conn: psycopg.Connection, monkeypatch: pytest.MonkeyPatch, case: str
) -> None:
    which, index, line = REFUSED[case]
    nav, reach = list(NAV), list(REACH)
    (nav if which == "nav" else reach)[index] = line
    if case == "compensating":  # one field fewer, then one more: the same count of commas
        nav[index + 1] += ",x"
    path = write(tmp_path, nav, reach)
    before = counts(conn)
    with pytest.raises(LoadError) as direct:
        load_navgraph(conn, f"refused-{case}", path)
    assert counts(conn) == before
    with monkeypatch.context() as m, pytest.raises(LoadError) as staged:
        staging(m)
        load_navgraph(conn, f"refused-{case}", path)
    assert str(direct.value) == str(staged.value)
    assert direct.value.line == index + 2  # the file's line: after the header


def test_uncertain_but_valid_input_loads_through_staging(
    tmp_path: Path, conn: psycopg.Connection
) -> None:
    """Quotes, mixed line ends: not the direct path's, loaded (the same rows) by staging."""
    plain = write(tmp_path / "plain", NAV, REACH)
    quoted = write(tmp_path / "quoted", ['"a",,0,0,0,', *NAV[1:]], REACH)
    mixed = tmp_path / "mixed"
    mixed.mkdir()
    (mixed / "g.navpoints.csv").write_bytes(
        (NAV_COLUMNS + "\r\n" + "\r\n".join(NAV[:2]) + "\n" + NAV[2] + "\n").encode()
    )
    (mixed / "g.reachspecs.csv").write_bytes((REACH_COLUMNS + "\n" + "\n".join(REACH)).encode())
    assert "copy_navpoints" not in load_navgraph(conn, "plain", plain).seconds
    assert "copy_navpoints" in load_navgraph(conn, "quoted", quoted).seconds
    assert rows(conn, "quoted") == rows(conn, "plain")
    with pytest.raises(LoadError):  # COPY refuses mixed line ends as well
        load_navgraph(conn, "mixed", mixed / "g.navpoints.csv")
