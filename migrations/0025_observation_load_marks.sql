-- The observation insert trigger (migration 0005) marks the runs whose observations a
-- statement inserted, so their metrics are recomputed at COMMIT. A bulk load of observation
-- logs (loaders/observation_batches.py) writes only runs it inserts in the same transaction:
-- the run insert trigger marks those already, and the loader stores the short runs' metrics
-- itself and deletes their marks. For its transactions it sets `iia.load_new_runs` to 'on'
-- (SET LOCAL: until the transaction ends), and the trigger's function is not called: the
-- statement no longer reads its transition table to mark again what is marked. (PostgreSQL
-- still fills the transition table; skipping the function is what a WHEN clause can do.)
-- Every other write of observations marks its runs as before.

DROP TRIGGER observation_insert_metrics ON iia.observation;
CREATE TRIGGER observation_insert_metrics AFTER INSERT ON iia.observation
    REFERENCING NEW TABLE AS changed_rows
    FOR EACH STATEMENT
    WHEN (current_setting('iia.load_new_runs', true) IS DISTINCT FROM 'on')
    EXECUTE FUNCTION iia.run_metric_mark_rows();
