-- Measurement profiles (docs/measurement.md): named preprocessing pipelines applied alike to
-- human and generated traces before their metrics are computed (service/measure/*).
--
-- iia.measurement_profile holds the profiles saved by users (`spec`: a MeasurementSpec as
-- JSON, validated when used); the built-ins `raw` and `gps` live in the code and cannot be
-- saved over. iia.measured_run holds, per run and profile, the preprocessed trace (one row,
-- float8[] columns: compact, TOASTed and compressed, read back whole) and its metrics (the
-- columns of iia.run_metric). `spec_digest` fingerprints the profile that computed the row:
-- a row whose digest differs from the profile's current one is never read and is replaced.
-- `raw` is never stored here: it is iia.run_metric itself.
--
-- Invalidation, in the writing transaction: whatever marks a run for a metric refresh
-- (iia.run_metric_dirty: its observations, its metadata, its route configuration's
-- start/dest, its terrain's unit_m) deletes its measured rows at once; they are computed
-- again on demand (`iia measure`, or a statistic that asks for the profile). Deleting the
-- run deletes them (foreign key).
CREATE TABLE iia.measurement_profile (
    name        text PRIMARY KEY CHECK (length(name) BETWEEN 1 AND 200 AND name !~ '/'),
    spec        jsonb NOT NULL CHECK (jsonb_typeof(spec) = 'object'),
    created_at  timestamptz NOT NULL DEFAULT now(),
    updated_at  timestamptz NOT NULL DEFAULT now()
);

CREATE TABLE iia.measured_run (
    run_id                 bigint NOT NULL REFERENCES iia.run (id) ON DELETE CASCADE,
    measurement            text NOT NULL,
    spec_digest            text NOT NULL,
    -- the preprocessed trace (terrain units; yaw is not kept: preprocessing drops it)
    t_ms                   bigint[] NOT NULL,
    x                      double precision[] NOT NULL,
    y                      double precision[] NOT NULL,
    z                      double precision[] NOT NULL,
    vx                     double precision[] NOT NULL,
    vy                     double precision[] NOT NULL,
    vz                     double precision[] NOT NULL,
    -- its metrics, as in iia.run_metric
    n_observations         bigint NOT NULL,
    n_moving               bigint NOT NULL,
    elapsed_ms             bigint,
    moving_ms              bigint,
    idle_ms                bigint,
    path_length            double precision,
    straight_line_distance double precision,
    h_sl_deg               double precision,
    sl_from                text,
    cd                     double precision,
    ccd                    double precision,
    mcdd                   double precision,
    nrd_n                  bigint,
    nrd_mean               double precision,
    nrd_r                  double precision,
    nrd_circular_variance  double precision,
    nrd_angular_deviation  double precision,
    nrd_skew               double precision,
    nrd_kurtosis           double precision,
    hrl                    double precision,
    fcd                    double precision,
    heading_runs           bigint,
    computed_at            timestamptz NOT NULL DEFAULT now(),
    PRIMARY KEY (run_id, measurement)
);
CREATE INDEX measured_run_measurement_idx ON iia.measured_run (measurement);

CREATE FUNCTION iia.measured_run_invalidate() RETURNS trigger
LANGUAGE plpgsql AS $$
BEGIN
    DELETE FROM iia.measured_run WHERE run_id = NEW.run_id;
    RETURN NULL;
END $$;

CREATE TRIGGER run_metric_dirty_measured AFTER INSERT ON iia.run_metric_dirty
    FOR EACH ROW EXECUTE FUNCTION iia.measured_run_invalidate();

-- A terrain's unit_m converts every threshold of its runs' metrics (v_min in m/s, the
-- profiles' metres): changing it marks them for a refresh, as a change of their samples does.
CREATE FUNCTION iia.run_metric_mark_terrain() RETURNS trigger
LANGUAGE plpgsql AS $$
BEGIN
    INSERT INTO iia.run_metric_dirty (run_id)
    SELECT r.id FROM iia.run r WHERE r.terrain_id = NEW.id
    ON CONFLICT DO NOTHING;
    RETURN NULL;
END $$;

CREATE TRIGGER terrain_unit_metrics AFTER UPDATE OF unit_m ON iia.terrain
    FOR EACH ROW WHEN (OLD.unit_m IS DISTINCT FROM NEW.unit_m)
    EXECUTE FUNCTION iia.run_metric_mark_terrain();
