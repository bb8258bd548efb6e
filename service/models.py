"""SQLAlchemy Core tables of the `iia` schema, with GeoAlchemy2 geometry columns, for a
user's own analysis: `select()` from them, join them, hand them to `pandas.read_sql`,
instead of writing SQL strings (docs/guide.md, "SQL from Python").

The schema itself belongs to `migrations/` and `sql/`: these tables only describe it
(never `metadata.create_all`); tests/test_models.py reflects a migrated database and fails
when a table here and the schema differ. Foreign keys are those of the database (the
views, which have none, carry the ones their columns mean, so that joins find their ON
clause; `observation` has none). Geometry columns carry no SRID of their own: a
terrain's coordinates are in its `srid` (0 for a game's planar frame).

    from sqlalchemy import select
    from service.models import make_engine, run, run_metrics, terrain

    q = (select(terrain.c.name, run_metrics.c.category, run_metrics.c.cd)
         .join_from(run_metrics, terrain, run_metrics.c.terrain_id == terrain.c.id))
    with make_engine().connect() as conn:
        rows = conn.execute(q).all()
"""

from __future__ import annotations

from typing import Any

import psycopg
from geoalchemy2 import Geometry
from psycopg.conninfo import conninfo_to_dict
from psycopg.rows import dict_row
from sqlalchemy import (
    BigInteger,
    Boolean,
    Column,
    Computed,
    Engine,
    ForeignKey,
    ForeignKeyConstraint,
    Integer,
    MetaData,
    Table,
    Text,
    cast,
    create_engine,
    func,
)
from sqlalchemy.dialects.postgresql import ARRAY, DOUBLE_PRECISION, JSONB, TIMESTAMP
from sqlalchemy.dialects.postgresql import psycopg as psycopg_dialect
from sqlalchemy.sql.expression import ClauseElement

from service.metric_catalogue import CATALOGUE

SCHEMA = "iia"
#: The views and functions (re-created whole by `iia migrate`).
API_SCHEMA = "iia_api"
metadata = MetaData(schema=SCHEMA)

Float = DOUBLE_PRECISION
Timestamp = TIMESTAMP(timezone=True)


def _geometry(kind: str, dimension: int = 2) -> Geometry:
    """A geometry column of one type and any SRID (the migrations own its indexes)."""
    return Geometry(kind, dimension=dimension, spatial_index=False)


terrain = Table(
    "terrain",
    metadata,
    Column("id", Integer, primary_key=True),
    Column("name", Text, nullable=False, unique=True),
    Column("srid", Integer, nullable=False, comment="0: a game's own planar frame"),
    Column("unit_m", Float, nullable=False, comment="metres per terrain unit"),
    Column("walk_speed", Float, nullable=False, comment="terrain units per second"),
    Column("description", Text),
    Column("source", Text),
    Column("created_at", Timestamp, nullable=False),
)

navpoint = Table(
    "navpoint",
    metadata,
    Column("id", BigInteger, primary_key=True),
    Column("terrain_id", Integer, ForeignKey(terrain.c.id), nullable=False),
    Column("ext_id", Text, nullable=False),
    Column("kind", Text, nullable=False),
    Column("flags", ARRAY(Text), nullable=False),
    Column("geom", _geometry("POINTZ", 3), nullable=False),
)


def _navpoint_key(column: str) -> ForeignKeyConstraint:
    """`(terrain_id, column)` references a navpoint of the same terrain."""
    return ForeignKeyConstraint(["terrain_id", column], [navpoint.c.terrain_id, navpoint.c.id])


reachspec = Table(
    "reachspec",
    metadata,
    Column("id", BigInteger, primary_key=True),
    Column("terrain_id", Integer, nullable=False),
    Column("source", BigInteger, nullable=False),
    Column("target", BigInteger, nullable=False),
    Column("length", Float, nullable=False),
    Column("cost_factor", Float, nullable=False),
    Column("collision_radius", Float),
    Column("flags", ARRAY(Text), nullable=False),
    Column("two_way", Boolean, nullable=False),
    Column("geom", _geometry("LINESTRINGZ", 3), nullable=False),
    # The ends' planar coordinates, generated from geom (migration 0023) for the planner.
    Column("x1", Float, Computed("ST_X(ST_StartPoint(geom))")),
    Column("y1", Float, Computed("ST_Y(ST_StartPoint(geom))")),
    Column("x2", Float, Computed("ST_X(ST_EndPoint(geom))")),
    Column("y2", Float, Computed("ST_Y(ST_EndPoint(geom))")),
    _navpoint_key("source"),
    _navpoint_key("target"),
)

obstacle = Table(
    "obstacle",
    metadata,
    Column("id", BigInteger, primary_key=True),
    Column("terrain_id", Integer, ForeignKey(terrain.c.id), nullable=False),
    Column("ext_id", Text),
    Column("kind", Text, nullable=False),
    Column("geom", _geometry("MULTIPOLYGON"), nullable=False),
)

route_config = Table(
    "route_config",
    metadata,
    Column("id", Integer, primary_key=True),
    Column("terrain_id", Integer, ForeignKey(terrain.c.id), nullable=False),
    Column("name", Text, nullable=False),
    Column("start_id", BigInteger, nullable=False),
    Column("dest_id", BigInteger, nullable=False),
    _navpoint_key("start_id"),
    _navpoint_key("dest_id"),
)

run = Table(
    "run",
    metadata,
    Column("id", BigInteger, primary_key=True),
    Column("terrain_id", Integer, ForeignKey(terrain.c.id), nullable=False),
    Column("route_config_id", Integer),
    Column("category", Text, nullable=False),
    Column("subject", Text),
    Column("source", Text, nullable=False, comment="human, iia, astar or imported"),
    Column("ext_key", Text, comment="the run key of a loaded log"),
    Column("content_sha256", Text),
    Column("params", JSONB, nullable=False),
    Column("seed", BigInteger),
    Column("start_id", BigInteger),
    Column("dest_id", BigInteger),
    Column("navpoints", ARRAY(BigInteger), comment="the walked navpoint sequence"),
    Column("geom", _geometry("LINESTRINGZ", 3), comment="the planned path"),
    Column("length", Float),
    Column("notes", Text),
    Column("created_at", Timestamp, nullable=False),
    Column("cost", Float),
    ForeignKeyConstraint(
        ["terrain_id", "route_config_id"], [route_config.c.terrain_id, route_config.c.id]
    ),
    _navpoint_key("start_id"),
    _navpoint_key("dest_id"),
)

observation = Table(
    "observation",
    metadata,
    Column("run_id", BigInteger, primary_key=True),
    Column("seq", Integer, primary_key=True, comment="orders a run's samples in time"),
    Column("t_ms", BigInteger, nullable=False),
    Column("geom", _geometry("POINTZ", 3), nullable=False),
    Column("vx", Float, nullable=False),
    Column("vy", Float, nullable=False),
    Column("vz", Float),
    Column("yaw", Float, comment="UT2004 rotation units, 65536 per 360 degrees"),
    comment="no foreign key to run (bulk COPY): join on run_id; a deleted run's samples go",
)


_SQL_TYPES: dict[str, Any] = {"bigint": BigInteger, "double precision": Float, "text": Text}


def _run_metric_columns(keys: bool) -> list[Column[Any]]:
    """The columns of a run's metrics after `run_id`: the run's identity, then the metric
    catalogue's stored columns (service/metric_catalogue.py, docs/metrics.md); `keys`: the
    identity and the counts are NOT NULL (the table's; a view's columns are all nullable)."""
    nullable = not keys
    not_null = {"n_observations", "n_moving"}
    return [
        Column("terrain_id", Integer, nullable=nullable),
        Column("category", Text, nullable=nullable),
        Column("subject", Text),
        Column("route_config_id", Integer),
        Column("source", Text, nullable=nullable),
        *(
            Column(m.name, _SQL_TYPES[m.sql_type], nullable=nullable or m.name not in not_null)
            for m in CATALOGUE
            if m.stored
        ),
    ]


#: The stored metrics of each run with observations (kept current by triggers). A metric
#: added to the catalogue is appended to the table at `iia migrate`, so its column order
#: depends on the database's history: select columns by name.
run_metric_store = Table(
    "run_metric_store",
    metadata,
    Column("run_id", BigInteger, ForeignKey(run.c.id), primary_key=True),
    *_run_metric_columns(keys=True),
    Column("computed_at", Timestamp, nullable=False),
    info={"any_column_order": True},
)

#: The view of them that queries should read (without computed_at), in the catalogue's order.
run_metrics = Table(
    "run_metrics",
    metadata,
    Column("run_id", BigInteger, ForeignKey(run.c.id)),
    *_run_metric_columns(keys=False),
    schema=API_SCHEMA,
    info={"view": True},
)

#: The metrics in long form, one row per run and metric with a value (a view).
run_metric_value = Table(
    "run_metric_value",
    metadata,
    Column("run_id", BigInteger, ForeignKey(run.c.id)),
    Column("terrain_id", Integer, ForeignKey(terrain.c.id)),
    Column("category", Text),
    Column("metric", Text),
    Column("value", Float),
    schema=API_SCHEMA,
    info={"view": True},
)

#: The columns of `iia_api.category_stats` (the dissertation's Table 5.5, docs/statistics.md).
CATEGORY_STATS_COLUMNS = (
    "category", "metric", "n", "mean", "median", "sd", "se_mean", "min", "max",
)  # fmt: skip


def category_stats(
    terrains: list[int] | list[str],
    categories: list[str] | None = None,
    metrics: list[str] | None = None,
) -> Any:
    """`iia_api.category_stats(terrains[, categories[, metrics]])` as a table to select from:
    N, mean, median, SD (ddof 1), SE of the mean, min and max per category and metric of the
    terrains (ids or names); with `categories`, one row per metric for their union."""
    ids = all(isinstance(x, int) for x in terrains)
    # typed, so that PostgreSQL picks the ids' or the names' overload
    args: list[Any] = [cast(list(terrains), ARRAY(Integer if ids else Text))]
    if categories is not None or metrics is not None:
        args.append(cast(categories, ARRAY(Text)))
    if metrics is not None:
        args.append(cast(metrics, ARRAY(Text)))
    return getattr(func, API_SCHEMA).category_stats(*args).table_valued(*CATEGORY_STATS_COLUMNS)


def make_engine(url: str | None = None, **kwargs: Any) -> Engine:
    """A SQLAlchemy engine (psycopg 3) on `url`, a libpq URL or `key=value` string as
    IIA_DATABASE_URL takes; by default the database every `iia` command uses
    (IIA_DATABASE_URL, else the local cluster)."""
    if url is None:
        from service.settings import Settings

        url = Settings().resolved_database_url()
    connect_args = {**conninfo_to_dict(url), **kwargs.pop("connect_args", {})}
    return create_engine("postgresql+psycopg://", connect_args=connect_args, **kwargs)


_DIALECT = psycopg_dialect.dialect()  # type: ignore[no-untyped-call]


def fetch_dicts(conn: psycopg.Connection, statement: ClauseElement) -> list[dict[str, Any]]:
    """Run a Core statement on one of the service's psycopg connections (compiled for
    psycopg, values bound as parameters); its rows as dicts. No SQLAlchemy result
    processing: select geometries as text or GeoJSON, not as columns."""
    compiled = statement.compile(dialect=_DIALECT)
    with conn.cursor(row_factory=dict_row) as cur:
        return cur.execute(str(compiled), compiled.params).fetchall()
