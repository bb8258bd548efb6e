-- Idempotency keys of route requests (POST /terrains/{name}/routes with an
-- `Idempotency-Key` header; service/idempotency.py): a client that timed out retries with
-- the same key and gets the run its first request stored, instead of a second run.
-- `request_sha256` is over the terrain and the request body, so a key reused for another
-- request is refused. Deleted with its run.
CREATE TABLE iia.route_request_key (
    key            text PRIMARY KEY CHECK (length(key) BETWEEN 1 AND 200),
    request_sha256 text NOT NULL,
    run_id         bigint NOT NULL REFERENCES iia.run (id) ON DELETE CASCADE,
    created_at     timestamptz NOT NULL DEFAULT now()
);
CREATE INDEX route_request_key_run_idx ON iia.route_request_key (run_id);
