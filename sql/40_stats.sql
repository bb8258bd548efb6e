-- Per-category descriptive statistics (§5.4) over the per-run metrics of iia_api.run_metrics:
-- N, mean, median, SD (ddof 1), SE of the mean, min and max of a category, or of a union of
-- categories (the dissertation's H6–H11), over a set of terrains. Intervals and tests are
-- computed in Python (service/stats) from the per-run values of iia_api.terrain_metric_values.

-- Long form of all runs: (run_id, terrain_id, category, metric, value), defined values only.
CREATE VIEW iia_api.run_metric_value AS
SELECT m.run_id, m.terrain_id, m.category, p.metric, p.value
FROM iia_api.run_metrics AS m
CROSS JOIN LATERAL iia_api.metric_pairs(m) AS p;

COMMENT ON VIEW iia_api.run_metric_value IS
    'iia_api.run_metrics in long form: (run_id, terrain_id, category, metric, value), defined values only';

-- The same for a terrain set (and a measurement profile, docs/measurement.md).
CREATE FUNCTION iia_api.terrain_metric_values(terrain_ids integer[],
                                              p_measurement text DEFAULT 'raw')
RETURNS TABLE (run_id bigint, terrain_id integer, category text, metric text,
               value double precision)
LANGUAGE sql STABLE AS $$
    SELECT m.run_id, m.terrain_id, m.category, p.metric, p.value
    FROM iia_api.terrain_run_metrics(terrain_ids, p_measurement) AS m
    CROSS JOIN LATERAL iia_api.metric_pairs(m) AS p
$$;

CREATE TYPE iia_api.metric_stats AS (
    category text, metric text, n integer, mean double precision, median double precision,
    sd double precision, se_mean double precision, min double precision, max double precision
);

-- Statistics over the terrains `terrain_ids` (a "terrain set"): without `categories`, one row
-- per stored category and metric; with them, one row per metric for their union (named by
-- its members joined with '+'), e.g. iia_api.category_stats(ARRAY[1, 2], ARRAY['H1', 'H2'])
-- for H6. `metrics` NULL: every statistic. Per terrain: call it once per terrain.
CREATE FUNCTION iia_api.category_stats(
    terrain_ids integer[], categories text[] DEFAULT NULL, metrics text[] DEFAULT NULL,
    p_measurement text DEFAULT 'raw'
) RETURNS SETOF iia_api.metric_stats LANGUAGE sql STABLE AS $$
    SELECT CASE WHEN categories IS NULL THEN v.category
                ELSE array_to_string(categories, '+') END,
           v.metric,
           count(*)::integer,
           avg(v.value),
           percentile_cont(0.5) WITHIN GROUP (ORDER BY v.value),
           stddev_samp(v.value),
           stddev_samp(v.value) / sqrt(count(*)),
           min(v.value),
           max(v.value)
    FROM iia_api.terrain_metric_values(terrain_ids, p_measurement) AS v
    WHERE (categories IS NULL OR v.category = ANY (categories))
      AND (metrics IS NULL OR v.metric = ANY (metrics))
    GROUP BY 1, v.metric
    ORDER BY 1, v.metric
$$;

-- The same with terrain names (NULL or omitted: every terrain); unknown names match nothing.
CREATE FUNCTION iia_api.category_stats(
    terrain_names text[] DEFAULT NULL, categories text[] DEFAULT NULL,
    metrics text[] DEFAULT NULL, p_measurement text DEFAULT 'raw'
) RETURNS SETOF iia_api.metric_stats LANGUAGE sql STABLE AS $$
    SELECT *
    FROM iia_api.category_stats(
        ARRAY(SELECT t.id FROM iia.terrain AS t
              WHERE terrain_names IS NULL OR t.name = ANY (terrain_names)),
        categories, metrics, p_measurement)
$$;
