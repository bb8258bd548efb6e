"""The SQL that follows the metric catalogue (`service.metric_catalogue`), generated at
`iia migrate` and applied among the files of `sql/` by its name (service/migrate.py).

Everything that lists the metric columns is written here once, from `COLUMNS`:

* `05_metric_catalogue`: the view `iia_api.metric` (the catalogue for SQL users) and
  `iia_api.threshold_default(name)`, the thresholds' defaults of every SQL function;
* `35_metric_columns`: the metric columns of the tables `iia.run_metric_store` and
  `iia.measured_run` (a new metric's column is added, none is ever dropped), the contract
  view `iia_api.run_metrics`, `iia_api.refresh_run_metrics` (inserts by column name),
  `iia_api.run_metrics_for` / `run_metrics_all`, `iia_api.terrain_run_metrics` and
  `iia_api.metric_pairs` (the statistics' long form).

The formulas are not here: they are `iia_api.compute_run_metrics` in sql/30_metrics.sql,
whose result columns are the run's identity columns and then `COLUMNS` in this order
(tests/test_metric_table.py checks it).
"""

from __future__ import annotations

from psycopg import sql

from service.metric_catalogue import CATALOGUE, COLUMNS, STATISTICS, THRESHOLDS

#: The run's identity columns that precede the metrics in every metric row.
IDENTITY = ("run_id", "terrain_id", "category", "subject", "route_config_id", "source")
_TYPES = {m.name: m.sql_type for m in CATALOGUE}


def _ids(names: tuple[str, ...] | list[str], prefix: str | None = None) -> sql.Composable:
    return sql.SQL(", ").join(
        sql.Identifier(prefix, n) if prefix else sql.Identifier(n) for n in names
    )


def catalogue_sql() -> sql.Composed:
    """The catalogue as the view `iia_api.metric`, and the thresholds' defaults."""
    rows = sql.SQL(",\n    ").join(
        sql.SQL("({})").format(sql.SQL(", ").join(map(sql.Literal, m.as_row().values())))
        for m in CATALOGUE
    )
    cases = sql.SQL(" ").join(
        sql.SQL("WHEN {} THEN {}::float8").format(sql.Literal(k), sql.Literal(v))
        for k, v in THRESHOLDS.items()
    )
    return sql.SQL(
        """-- generated from service/metric_catalogue.py by service/metric_sql.py
CREATE VIEW iia_api.metric AS
SELECT name, sql_type, unit, label, title, report_order::integer AS report_order,
       interval_method, reported, banded, validated, realism_feature, stored
FROM (VALUES
    {rows}
) AS m (name, sql_type, unit, label, title, report_order, interval_method, reported, banded,
        validated, realism_feature, stored);
COMMENT ON VIEW iia_api.metric IS
    'The metric catalogue (service/metric_catalogue.py): unit, labels, report order, interval, flags';

-- The default of a threshold by name (v_min in m/s, jitters in degrees); NULL if unknown.
CREATE FUNCTION iia_api.threshold_default(p_name text) RETURNS float8
LANGUAGE sql IMMUTABLE PARALLEL SAFE
RETURN CASE p_name {cases} END;
"""
    ).format(rows=rows, cases=cases)


def _add_columns(table: sql.Composable) -> sql.Composable:
    return sql.SQL("").join(
        sql.SQL("ALTER TABLE {} ADD COLUMN IF NOT EXISTS {} {};\n").format(
            table, sql.Identifier(c), sql.SQL(_TYPES[c])
        )
        for c in COLUMNS
    )


def columns_sql() -> sql.Composed:
    """Every object that lists the metric columns (see the module's docstring)."""
    row = (*IDENTITY, *COLUMNS)
    pairs = sql.SQL(",\n        ").join(
        sql.SQL("({}, m.{}::double precision)").format(sql.Literal(s), sql.Identifier(s))
        for s in STATISTICS
    )
    return sql.SQL(
        """-- generated from service/metric_catalogue.py by service/metric_sql.py
{add_store}{add_measured}
-- The contract view (the defaults of iia_api.threshold_default): one row per run with
-- observations, read from the table that triggers keep current on every write.
CREATE VIEW iia_api.run_metrics AS
SELECT {row}
FROM iia.run_metric_store;

-- Recompute the stored metrics of `p_run_ids` at the defaults; a run without observations
-- (or deleted) loses its row. Returns the number of rows written. Called by the deferred
-- trigger iia.run_metric_flush at COMMIT, and by `iia metrics --refresh`.
CREATE FUNCTION iia_api.refresh_run_metrics(p_run_ids bigint[]) RETURNS bigint
LANGUAGE plpgsql AS $$
DECLARE
    n bigint;
BEGIN
    DELETE FROM iia.run_metric_store WHERE run_id = ANY (p_run_ids);
    INSERT INTO iia.run_metric_store ({row}, computed_at)
    SELECT {m_row}, now()
    FROM iia_api.compute_run_metrics(p_run_ids) m;
    GET DIAGNOSTICS n = ROW_COUNT;
    RETURN n;
END $$;

-- Metrics of one run with explicit thresholds (v_min in m/s), computed on the fly.
CREATE FUNCTION iia_api.run_metrics_for(
    p_run_id bigint,
    p_v_min float8 DEFAULT iia_api.threshold_default('v_min'),
    p_ccd_jitter_deg float8 DEFAULT iia_api.threshold_default('ccd_jitter_deg'),
    p_hrl_jitter_deg float8 DEFAULT iia_api.threshold_default('hrl_jitter_deg')
) RETURNS SETOF iia_api.run_metrics LANGUAGE sql STABLE AS $$
    SELECT {m_row}
    FROM iia_api.compute_run_metrics(ARRAY[p_run_id], p_v_min, p_ccd_jitter_deg,
                                     p_hrl_jitter_deg) m
$$;

-- The same for every run. A condition on its result filters after computing every run: for
-- some runs call iia_api.compute_run_metrics(run_ids, ...) or iia_api.run_metrics_for.
CREATE FUNCTION iia_api.run_metrics_all(
    p_v_min float8 DEFAULT iia_api.threshold_default('v_min'),
    p_ccd_jitter_deg float8 DEFAULT iia_api.threshold_default('ccd_jitter_deg'),
    p_hrl_jitter_deg float8 DEFAULT iia_api.threshold_default('hrl_jitter_deg')
) RETURNS SETOF iia_api.run_metrics LANGUAGE sql STABLE AS $$
    SELECT {m_row}
    FROM iia_api.compute_run_metrics(ARRAY(SELECT r.id FROM iia.run r), p_v_min,
                                     p_ccd_jitter_deg, p_hrl_jitter_deg) m
$$;

-- The run_metrics rows of a terrain set as measurement profile `p_measurement` measures them
-- (docs/measurement.md): `raw`, the default, reads the stored table; another profile reads
-- its stored rows in iia.measured_run (service/measure/store.py computes the missing ones
-- before a statistic asks), with the run's current metadata.
CREATE FUNCTION iia_api.terrain_run_metrics(terrain_ids integer[],
                                            p_measurement text DEFAULT 'raw')
RETURNS SETOF iia_api.run_metrics LANGUAGE sql STABLE AS $$
    SELECT * FROM (
        SELECT * FROM iia_api.run_metrics m
        WHERE p_measurement = 'raw' AND m.terrain_id = ANY (terrain_ids)
        UNION ALL
        SELECT m.run_id, r.terrain_id, r.category, r.subject, r.route_config_id, r.source,
               {m_cols}
        FROM iia.measured_run m JOIN iia.run r ON r.id = m.run_id
        WHERE p_measurement <> 'raw' AND m.measurement = p_measurement
          AND r.terrain_id = ANY (terrain_ids)
    ) u
    ORDER BY u.run_id
$$;

-- The statistics of one run_metrics row as (metric, value) pairs, in report order; NULL and
-- NaN values (e.g. a metric undefined for a short run) are left out, so every statistic
-- counts defined values.
CREATE FUNCTION iia_api.metric_pairs(m iia_api.run_metrics)
RETURNS TABLE (metric text, value double precision) LANGUAGE sql IMMUTABLE AS $$
    SELECT v.metric, v.value
    FROM (VALUES
        {pairs}
    ) AS v (metric, value)
    WHERE v.value IS NOT NULL AND v.value <> 'NaN'::double precision
$$;
"""
    ).format(
        add_store=_add_columns(sql.Identifier("iia", "run_metric_store")),
        add_measured=_add_columns(sql.Identifier("iia", "measured_run")),
        row=_ids(row),
        m_row=_ids(row, "m"),
        m_cols=_ids(COLUMNS, "m"),
        pairs=pairs,
    )


#: The generated parts by the name that places them among the files of sql/.
GENERATED = {
    "05_metric_catalogue.sql": catalogue_sql,
    "35_metric_columns.sql": columns_sql,
}


def generated_sql() -> dict[str, str]:
    """{name: SQL text} of the generated parts."""
    return {name: make().as_string(None) for name, make in GENERATED.items()}
