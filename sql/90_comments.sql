-- Descriptions that users read in the database (\d+, pgAdmin), kept here rather than in the
-- checksummed migrations so they can be corrected without a new schema version.
COMMENT ON TABLE iia.observation IS
    'Samples of runs (docs/observations.md); seq orders a run in time. Metrics: iia.run_metrics.';
