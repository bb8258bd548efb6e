-- Descriptions that users read in the database (\d+, pgAdmin), kept here rather than in the
-- checksummed migrations so they can be corrected without a new schema version.
COMMENT ON TABLE iia.observation IS
    'Samples of runs (docs/observations.md); seq orders a run in time. Metrics: iia_api.run_metrics.';
COMMENT ON TABLE iia.run_metric_store IS
    'Stored run metrics at the default thresholds, kept current by triggers in the writing transaction; read them through iia_api.run_metrics (docs/observations.md).';
COMMENT ON SCHEMA iia_api IS
    'The views and functions of sql/ (and those generated from the metric catalogue); iia migrate drops and recreates the schema whole.';
