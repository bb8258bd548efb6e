-- Per-category descriptive statistics (§5.4) over the per-run metrics of iia.run_metrics.
-- N, mean, median, SD (ddof 1) and SE of the mean per terrain, category and metric, and a
-- function for unions of categories (the dissertation's H6–H11) over sets of terrains.
-- Intervals and tests are computed in Python (service/stats) from iia.run_metric_value.

DROP FUNCTION IF EXISTS iia.category_stats_union(integer[], text[], text[]);
DROP FUNCTION IF EXISTS iia.terrain_metric_values(integer[]);
DROP FUNCTION IF EXISTS iia.category_stats_union(text[], text[], text[]);
DROP FUNCTION IF EXISTS iia.category_stats_union(integer[], text[], text[], text);
DROP FUNCTION IF EXISTS iia.terrain_metric_values(integer[], text);
DROP FUNCTION IF EXISTS iia.category_stats_union(text[], text[], text[], text);
DROP FUNCTION IF EXISTS iia.terrain_run_metrics(integer[], text);
DROP VIEW IF EXISTS iia.category_stats;
DROP VIEW IF EXISTS iia.run_metric_value;
DROP FUNCTION IF EXISTS iia.metric_pairs(iia.run_metrics);
DROP FUNCTION IF EXISTS iia.terrain_run_metrics(integer[]);
DROP TYPE IF EXISTS iia.metric_stats;

-- The run_metrics rows of a terrain set as measurement profile `p_measurement` measures them
-- (docs/measurement.md): `raw`, the default, reads the stored table iia.run_metric; another
-- profile reads its stored rows in iia.measured_run (service/measure/store.py computes the
-- missing ones before a statistic asks), with the run's current metadata.
CREATE FUNCTION iia.terrain_run_metrics(terrain_ids integer[], p_measurement text DEFAULT 'raw')
RETURNS SETOF iia.run_metrics LANGUAGE sql STABLE AS $$
    SELECT * FROM (
        SELECT * FROM iia.run_metrics m
        WHERE p_measurement = 'raw' AND m.terrain_id = ANY (terrain_ids)
        UNION ALL
        SELECT m.run_id, r.terrain_id, r.category, r.subject, r.route_config_id, r.source,
               m.n_observations, m.n_moving, m.elapsed_ms, m.moving_ms, m.idle_ms,
               m.path_length, m.straight_line_distance, m.h_sl_deg, m.sl_from, m.cd, m.ccd,
               m.mcdd, m.nrd_n, m.nrd_mean, m.nrd_r, m.nrd_circular_variance,
               m.nrd_angular_deviation, m.nrd_skew, m.nrd_kurtosis, m.hrl, m.fcd,
               m.heading_runs
        FROM iia.measured_run m JOIN iia.run r ON r.id = m.run_id
        WHERE p_measurement <> 'raw' AND m.measurement = p_measurement
          AND r.terrain_id = ANY (terrain_ids)
    ) u
    ORDER BY u.run_id
$$;

-- The metrics of one run_metrics row as (metric, value) pairs; NULL and NaN values (e.g. a
-- metric undefined for a short run) are left out, so every statistic counts defined values.
CREATE FUNCTION iia.metric_pairs(m iia.run_metrics)
RETURNS TABLE (metric text, value double precision) LANGUAGE sql IMMUTABLE AS $$
    SELECT v.metric, v.value
    FROM (VALUES
        ('cd', m.cd::double precision),
        ('ccd', m.ccd::double precision),
        ('mcdd', m.mcdd::double precision),
        ('nrd_r', m.nrd_r::double precision),
        ('nrd_mean', m.nrd_mean::double precision),
        ('nrd_circular_variance', m.nrd_circular_variance::double precision),
        ('nrd_angular_deviation', m.nrd_angular_deviation::double precision),
        ('nrd_skew', m.nrd_skew::double precision),
        ('nrd_kurtosis', m.nrd_kurtosis::double precision),
        ('hrl', m.hrl::double precision),
        ('fcd', m.fcd::double precision),
        ('path_length', m.path_length::double precision),
        ('straight_line_distance', m.straight_line_distance::double precision),
        ('elapsed_ms', m.elapsed_ms::double precision),
        ('moving_ms', m.moving_ms::double precision),
        ('idle_ms', m.idle_ms::double precision),
        ('n_observations', m.n_observations::double precision)
    ) AS v (metric, value)
    WHERE v.value IS NOT NULL AND v.value <> 'NaN'::double precision
$$;

-- Long form of all runs: (run_id, terrain_id, category, metric, value).
CREATE VIEW iia.run_metric_value AS
SELECT m.run_id, m.terrain_id, m.category, p.metric, p.value
FROM iia.run_metrics AS m
CROSS JOIN LATERAL iia.metric_pairs(m) AS p;

-- The same for a terrain set (and a measurement profile).
CREATE FUNCTION iia.terrain_metric_values(terrain_ids integer[], p_measurement text DEFAULT 'raw')
RETURNS TABLE (run_id bigint, terrain_id integer, category text, metric text,
               value double precision)
LANGUAGE sql STABLE AS $$
    SELECT m.run_id, m.terrain_id, m.category, p.metric, p.value
    FROM iia.terrain_run_metrics(terrain_ids, p_measurement) AS m
    CROSS JOIN LATERAL iia.metric_pairs(m) AS p
$$;

COMMENT ON VIEW iia.run_metric_value IS
    'iia.run_metrics in long form: (run_id, terrain_id, category, metric, value), defined values only';

CREATE VIEW iia.category_stats AS
SELECT terrain_id,
       category,
       metric,
       count(*)::integer AS n,
       avg(value) AS mean,
       percentile_cont(0.5) WITHIN GROUP (ORDER BY value) AS median,
       stddev_samp(value) AS sd,
       stddev_samp(value) / sqrt(count(*)) AS se_mean,
       min(value) AS min,
       max(value) AS max
FROM iia.run_metric_value
GROUP BY terrain_id, category, metric;

COMMENT ON VIEW iia.category_stats IS
    'N, mean, median, SD (ddof 1), SE of the mean per terrain, category and metric (Table 5.5)';

CREATE TYPE iia.metric_stats AS (
    metric text, n integer, mean double precision, median double precision,
    sd double precision, se_mean double precision, min double precision, max double precision
);

-- Statistics of the union of `categories` over the terrains `terrain_ids` (a "terrain set"),
-- e.g. SELECT * FROM iia.category_stats_union(ARRAY[1, 2], ARRAY['H1', 'H2']) for H6.
CREATE FUNCTION iia.category_stats_union(
    terrain_ids integer[], categories text[], metrics text[] DEFAULT NULL,
    p_measurement text DEFAULT 'raw'
) RETURNS SETOF iia.metric_stats LANGUAGE sql STABLE AS $$
    SELECT v.metric,
           count(*)::integer,
           avg(v.value),
           percentile_cont(0.5) WITHIN GROUP (ORDER BY v.value),
           stddev_samp(v.value),
           stddev_samp(v.value) / sqrt(count(*)),
           min(v.value),
           max(v.value)
    FROM iia.terrain_metric_values(terrain_ids, p_measurement) AS v
    WHERE v.category = ANY (categories)
      AND (metrics IS NULL OR v.metric = ANY (metrics))
    GROUP BY v.metric
    ORDER BY v.metric
$$;

-- The same with terrain names; unknown names match nothing.
CREATE FUNCTION iia.category_stats_union(
    terrain_names text[], categories text[], metrics text[] DEFAULT NULL,
    p_measurement text DEFAULT 'raw'
) RETURNS SETOF iia.metric_stats LANGUAGE sql STABLE AS $$
    SELECT *
    FROM iia.category_stats_union(
        ARRAY(SELECT t.id FROM iia.terrain AS t WHERE t.name = ANY (terrain_names)),
        categories, metrics, p_measurement)
$$;
