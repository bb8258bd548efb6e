-- The content hash of a loaded run (iia.run.content_sha256, unique per terrain: loading the
-- same samples again is a duplicate) is now the SHA-256 of its samples' binary values, the
-- bytes the loader sends by binary COPY (loaders/observation_copy.py): per sample in seq
-- order t_ms, x, y, z, vx, vy, vz, yaw as big-endian IEEE doubles, NaN for an absent vz or
-- yaw (a stored value is never NaN: the loaders reject it). It was the SHA-256 of the
-- loader's COPY text, whose float formatting cost more than the COPY itself.
--
-- The stored runs' hashes are recomputed from their observations, so a log loaded before
-- this migration is still recognised when it is loaded again. Two runs of a terrain with
-- the same samples cannot have been loaded (the unique index); if edits made two equal,
-- the older run keeps the hash and the other none. A run's bytes are aggregated in one value
-- (at most 1 GB: runs up to 16 million samples; the loaders' runs are far shorter).
WITH h AS (
    SELECT o.run_id,
           encode(sha256(string_agg(
               float8send(o.t_ms::float8) || float8send(ST_X(o.geom))
               || float8send(ST_Y(o.geom)) || float8send(ST_Z(o.geom))
               || float8send(o.vx) || float8send(o.vy)
               || float8send(coalesce(o.vz, 'NaN')) || float8send(coalesce(o.yaw, 'NaN')),
               ''::bytea ORDER BY o.seq)), 'hex') AS sha
    FROM iia.observation o
    WHERE o.run_id IN (SELECT id FROM iia.run WHERE content_sha256 IS NOT NULL)
    GROUP BY o.run_id
), ranked AS (
    SELECT r.id, h.sha,
           row_number() OVER (PARTITION BY r.terrain_id, h.sha ORDER BY r.id) AS k
    FROM iia.run r JOIN h ON h.run_id = r.id
)
UPDATE iia.run r SET content_sha256 = CASE WHEN ranked.k = 1 THEN ranked.sha END
FROM ranked WHERE ranked.id = r.id;
