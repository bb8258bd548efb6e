"""service/models.py describes the migrated schema: each table's columns (in order), types,
nullability, primary key and foreign keys agree with what the database reflects, and a
difference of any of them is found; the tables work for `select()` on a loaded terrain."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
import sqlalchemy as sa
from geoalchemy2 import Geometry
from sqlalchemy.dialects import postgresql
from sqlalchemy.dialects.postgresql import DOUBLE_PRECISION

from service import models
from tests.support.graphs import ensure_grid

PG = postgresql.dialect()  # type: ignore[no-untyped-call]


def _type(t: sa.types.TypeEngine[object]) -> str:
    if isinstance(t, Geometry):
        return f"geometry({t.geometry_type}, dimension {t.dimension})"
    return str(t.compile(dialect=PG))


def _fks(table: sa.Table) -> set[tuple[tuple[str, ...], str, tuple[str, ...]]]:
    return {
        (
            tuple(c.name for c in fk.columns),
            fk.referred_table.fullname,
            tuple(e.column.name for e in fk.elements),
        )
        for fk in table.foreign_key_constraints
    }


def differences(model: sa.Table, actual: sa.Table) -> list[str]:
    """What differs between a model and the reflected table or view of the same name."""
    out = []
    names, have = [c.name for c in model.columns], [c.name for c in actual.columns]
    if (sorted(names) if model.info.get("any_column_order") else names) != (
        sorted(have) if model.info.get("any_column_order") else have
    ):
        out.append(f"{model.name}: columns {names} != {have}")
    for col in model.columns:
        if col.name not in actual.columns:
            continue
        real = actual.columns[col.name]
        if _type(col.type) != _type(real.type):
            out.append(f"{model.name}.{col.name}: type {_type(col.type)} != {_type(real.type)}")
        if col.nullable != real.nullable:
            out.append(f"{model.name}.{col.name}: nullable {col.nullable} != {real.nullable}")
    pk, real_pk = [c.name for c in model.primary_key], [c.name for c in actual.primary_key]
    if pk != real_pk:
        out.append(f"{model.name}: primary key {pk} != {real_pk}")
    if not model.info.get("view") and _fks(model) - _fks(actual):
        out.append(f"{model.name}: foreign keys {_fks(model) - _fks(actual)} not in the database")
    return out


def _copy(c: sa.Column[object]) -> sa.Column[object]:
    return sa.Column(c.name, c.type, nullable=c.nullable, primary_key=c.primary_key)


@pytest.fixture(scope="module")
def engine(database_url: str) -> Iterator[sa.Engine]:
    eng = models.make_engine(database_url)
    yield eng
    eng.dispose()


@pytest.fixture(scope="module")
def reflected(engine: sa.Engine) -> dict[str, sa.Table]:
    meta = sa.MetaData()
    return {
        t.name: sa.Table(t.name, meta, schema=t.schema, autoload_with=engine)
        for t in models.metadata.tables.values()
    }


def test_every_model_is_the_migrated_schema(reflected: dict[str, sa.Table]) -> None:
    assert {t.name for t in models.metadata.tables.values()} >= {
        "terrain", "navpoint", "reachspec", "obstacle", "run", "observation",
        "run_metric_store", "run_metrics", "run_metric_value",
    }  # fmt: skip
    found = [d for t in models.metadata.tables.values() for d in differences(t, reflected[t.name])]
    assert found == []


def test_a_difference_is_found(reflected: dict[str, sa.Table]) -> None:
    """Each kind of difference: a column missing, a type, nullability, the primary key, a
    foreign key the database does not have."""
    real = reflected["terrain"]
    meta = sa.MetaData(schema=models.SCHEMA)
    cols = {c.name: _copy(c) for c in models.terrain.columns}
    del cols["source"]
    assert differences(sa.Table("terrain", meta, *cols.values()), real) == [
        "terrain: columns "
        f"{[c.name for c in models.terrain.columns if c.name != 'source']} != "
        f"{[c.name for c in real.columns]}"
    ]
    changed = [
        sa.Column(c.name, DOUBLE_PRECISION if c.name == "srid" else c.type,
                  primary_key=c.name == "name", nullable=c.name == "unit_m" or c.nullable)
        for c in models.terrain.columns
    ]  # fmt: skip
    wrong = sa.Table("terrain", sa.MetaData(schema=models.SCHEMA), *changed)
    assert differences(wrong, real) == [
        "terrain.srid: type DOUBLE PRECISION != INTEGER",
        "terrain.unit_m: nullable True != False",
        "terrain: primary key ['name'] != ['id']",
    ]
    meta = sa.MetaData(schema=models.SCHEMA)
    sa.Table("run", meta, sa.Column("id", sa.BigInteger, primary_key=True))
    linked = sa.Table(
        "observation", meta, *map(_copy, models.observation.columns),
        sa.ForeignKeyConstraint(["run_id"], ["iia.run.id"]),
    )  # fmt: skip
    assert differences(linked, reflected["observation"]) == [
        "observation: foreign keys {(('run_id',), 'iia.run', ('id',))} not in the database"
    ]


def test_select_from_the_models(database_url: str, engine: sa.Engine) -> None:
    """A query built from the models reads what the database holds: the grid's navpoints
    with their coordinates, and the joins the foreign keys give."""
    ensure_grid(database_url, "models-grid", 3, 2)
    t, n, r = models.terrain, models.navpoint, models.reachspec
    q = (
        sa.select(n.c.ext_id, sa.func.ST_X(n.c.geom).label("x"), sa.func.ST_Y(n.c.geom).label("y"))
        .join_from(n, t)
        .where(t.c.name == "models-grid")
        .order_by(n.c.id)
    )
    with engine.connect() as conn:
        rows = conn.execute(q).all()
        edges = conn.execute(
            sa.select(sa.func.count())
            .select_from(r.join(t, r.c.terrain_id == t.c.id))
            .where(t.c.name == "models-grid")
        ).scalar_one()
        geom = conn.execute(sa.select(n.c.geom).join_from(n, t).where(t.c.name == "models-grid")
                            .limit(1)).scalar_one()  # fmt: skip
    assert len(rows) == 6 and len({(x, y) for _, x, y in rows}) == 6
    assert edges == 7  # a 3 × 2 grid: 2 × 2 + 3 × 1 edges
    from geoalchemy2.shape import to_shape

    assert to_shape(geom).has_z  # a WKBElement with the navpoint's 3-D point


def test_category_stats_as_a_table(database_url: str, engine: sa.Engine) -> None:
    """`models.category_stats` selects from the SQL function: the same rows as calling it."""
    ensure_grid(database_url, "models-grid", 3, 2)
    s = models.category_stats(["models-grid"], metrics=["cd"])
    with engine.connect() as conn:
        got = conn.execute(sa.select(s.c.category, s.c.n, s.c.median).order_by(s.c.category)).all()
        direct = conn.execute(
            sa.text(
                "SELECT category, n, median FROM iia_api.category_stats(ARRAY['models-grid'],"
                " NULL, ARRAY['cd']) ORDER BY category"
            )
        ).all()
    assert [tuple(r) for r in got] == [tuple(r) for r in direct]
