-- Backfill of the stored metrics (iia.run_metric_store): when the definitions changed (their
-- digest differs from the one in iia_meta.metric_digest) every run is recomputed, else only
-- the runs with observations but no row.
DO $$
DECLARE
    v text := md5(concat_ws('|',
        pg_get_functiondef('iia_api.compute_run_metrics(bigint[], float8, float8, float8)'::regprocedure),
        pg_get_functiondef('iia_api.trace_steps(bigint[], float8)'::regprocedure),
        pg_get_functiondef('iia_api.trace_steps_all(float8)'::regprocedure),
        pg_get_functiondef('iia_api.heading_runs_step(float8[], float8, float8, float8, float8, float8, integer)'::regprocedure),
        pg_get_functiondef('iia_api.heading_runs_final(float8[])'::regprocedure),
        pg_get_functiondef('iia_api.turn_rad(float8, float8)'::regprocedure),
        pg_get_functiondef('iia_api.wrap_rad(float8)'::regprocedure),
        pg_get_functiondef('iia_api.threshold_default(text)'::regprocedure),
        pg_get_functiondef('iia_api.refresh_run_metrics(bigint[])'::regprocedure)));
BEGIN
    IF (SELECT d.digest FROM iia_meta.metric_digest d) IS DISTINCT FROM v THEN
        PERFORM iia_api.refresh_run_metrics(ARRAY(SELECT r.id FROM iia.run r));
        INSERT INTO iia_meta.metric_digest (digest) VALUES (v)
        ON CONFLICT (only_row) DO UPDATE SET digest = EXCLUDED.digest, computed_at = now();
    ELSE
        PERFORM iia_api.refresh_run_metrics(ARRAY(
            SELECT r.id FROM iia.run r
            WHERE NOT EXISTS (SELECT 1 FROM iia.run_metric_store m WHERE m.run_id = r.id)
              AND EXISTS (SELECT 1 FROM iia.observation o WHERE o.run_id = r.id)));
    END IF;
END $$;
