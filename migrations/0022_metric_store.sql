-- The re-runnable views and functions of sql/ move to their own schema, iia_api, which
-- `iia migrate` drops and recreates whole (service/migrate.py); the schema iia keeps the
-- tables and the trigger functions of the migrations.
--
-- * The stored metrics table iia.run_metric becomes iia.run_metric_store (the view
--   iia_api.run_metrics reads it; the two names no longer differ by one letter).
-- * The digest of the metric definitions, so far the table's comment, becomes the row of
--   iia_meta.metric_digest (sql/80_metric_backfill.sql compares and writes it; the
--   definitions move to iia_api, so the first migrate after this one recomputes every run).
-- * The flush trigger calls iia_api.refresh_run_metrics.
-- * The old re-runnable objects in iia are dropped: every view, every function that is not
--   a trigger function, every aggregate and every free-standing composite type of the
--   schema (none of them belongs to the migrations or to an extension).

ALTER TABLE iia.run_metric RENAME TO run_metric_store;
ALTER INDEX iia.run_metric_pkey RENAME TO run_metric_store_pkey;
ALTER INDEX iia.run_metric_terrain_idx RENAME TO run_metric_store_terrain_idx;
ALTER TABLE iia.run_metric_store RENAME CONSTRAINT run_metric_run_id_fkey
    TO run_metric_store_run_id_fkey;

CREATE TABLE iia_meta.metric_digest (
    only_row    boolean PRIMARY KEY DEFAULT true CHECK (only_row),
    digest      text NOT NULL,
    computed_at timestamptz NOT NULL DEFAULT now()
);

CREATE OR REPLACE FUNCTION iia.run_metric_flush() RETURNS trigger
LANGUAGE plpgsql AS $$
DECLARE
    ids bigint[];
BEGIN
    WITH d AS (DELETE FROM iia.run_metric_dirty RETURNING run_id)
    SELECT array_agg(run_id) INTO ids FROM d;
    IF ids IS NOT NULL THEN
        PERFORM iia_api.refresh_run_metrics(ids);
    END IF;
    RETURN NULL;
END $$;

DO $$
DECLARE
    o record;
BEGIN
    FOR o IN
        SELECT c.oid::regclass::text AS name FROM pg_class c
        WHERE c.relnamespace = 'iia'::regnamespace AND c.relkind = 'v'
    LOOP
        EXECUTE format('DROP VIEW IF EXISTS %s CASCADE', o.name);
    END LOOP;
    FOR o IN
        SELECT p.oid::regprocedure::text AS name, p.prokind FROM pg_proc p
        WHERE p.pronamespace = 'iia'::regnamespace
          AND p.prorettype <> 'trigger'::regtype
          AND NOT EXISTS (SELECT 1 FROM pg_depend d
                          WHERE d.classid = 'pg_proc'::regclass AND d.objid = p.oid
                            AND d.deptype = 'e')
        ORDER BY p.prokind = 'a' DESC
    LOOP
        EXECUTE format('DROP %s IF EXISTS %s CASCADE',
                       CASE WHEN o.prokind = 'a' THEN 'AGGREGATE' ELSE 'FUNCTION' END, o.name);
    END LOOP;
    FOR o IN
        SELECT t.oid::regtype::text AS name FROM pg_type t JOIN pg_class c ON c.oid = t.typrelid
        WHERE t.typnamespace = 'iia'::regnamespace AND t.typtype = 'c' AND c.relkind = 'c'
    LOOP
        EXECUTE format('DROP TYPE IF EXISTS %s CASCADE', o.name);
    END LOOP;
END $$;
