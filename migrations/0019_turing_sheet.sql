-- Turing-test sheets (dissertation §6.3): routes of mixed origin (human, IIA*, A*) shown to
-- judges under anonymous codes; each judge marks each route human or not.
-- A sheet's routes are frozen when it is made: the line the judges see (the run's samples,
-- or its planned path) and the key (category, source, human or not) are copied, so the
-- sheet and its answers outlive changes to the runs; run_id is kept for the experimenter.
CREATE TABLE iia.turing_sheet (
    id           integer GENERATED ALWAYS AS IDENTITY PRIMARY KEY,
    terrain_id   integer NOT NULL REFERENCES iia.terrain (id) ON DELETE CASCADE,
    title        text NOT NULL CHECK (length(title) BETWEEN 1 AND 200),
    instructions text CHECK (length(instructions) <= 5000),
    created_at   timestamptz NOT NULL DEFAULT now()
);
CREATE INDEX turing_sheet_terrain_idx ON iia.turing_sheet (terrain_id);

CREATE TABLE iia.turing_sheet_route (
    sheet_id integer NOT NULL REFERENCES iia.turing_sheet (id) ON DELETE CASCADE,
    code     text NOT NULL CHECK (code ~ '^[A-Z0-9]{1,20}$'),
    position integer NOT NULL CHECK (position >= 1),
    run_id   bigint REFERENCES iia.run (id) ON DELETE SET NULL,
    category text NOT NULL,
    source   text NOT NULL,
    is_human boolean NOT NULL,
    geom     geometry(LineString) NOT NULL,
    PRIMARY KEY (sheet_id, code),
    UNIQUE (sheet_id, position)
);
CREATE INDEX turing_sheet_route_run_idx ON iia.turing_sheet_route (run_id)
    WHERE run_id IS NOT NULL;

CREATE TABLE iia.turing_answer (
    sheet_id     integer NOT NULL,
    judge        text NOT NULL CHECK (length(judge) BETWEEN 1 AND 200),
    code         text NOT NULL,
    judged_human boolean NOT NULL,
    answered_at  timestamptz NOT NULL DEFAULT now(),
    PRIMARY KEY (sheet_id, judge, code),
    FOREIGN KEY (sheet_id, code) REFERENCES iia.turing_sheet_route (sheet_id, code)
        ON DELETE CASCADE
);
