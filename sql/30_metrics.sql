-- Realism metrics of runs (docs/metrics.md, dissertation §5.4), computed from iia.observation.
--
-- Each formula is written once, in iia_api.trace_steps_all (per sample; iia_api.trace_steps
-- and the view iia_api.observation_step filter it by run) and iia_api.compute_run_metrics
-- (per run, for an array of run ids that filters the observation scan). Its result columns
-- are the run's identity and then the metric catalogue's columns in catalogue order
-- (service/metric_catalogue.py); everything else that lists them is generated from the
-- catalogue (service/metric_sql.py): the contract view iia_api.run_metrics over the table
-- iia.run_metric_store, which triggers keep current at the defaults through
-- iia_api.refresh_run_metrics, and the on-the-fly look-ups iia_api.run_metrics_for and
-- iia_api.run_metrics_all. The thresholds' defaults are iia_api.threshold_default(name).
--
-- Units: v_min is given in metres per second and compared, per run, with the speed in
-- the run's terrain units: speed >= v_min / unit_m (iia.terrain.unit_m, metres per unit).
-- The default is the dissertation's 1 uu/s = 0.01905 m/s: 1.0 on a UT2004 terrain,
-- 0.01905 on a metre terrain. Jitters are in degrees.
--
-- Definitions (docs/observations.md explains each choice):
--   order: seq (the loaders guarantee t_ms strictly increases with seq);
--   kept: a sample whose (x, y, z) differs from the previous sample's;
--   moving: a kept sample whose speed sqrt(vx^2 + vy^2 + vz^2) >= v_min / unit_m;
--   path_length: sum of 3-D distances between consecutive samples;
--   SL: 3-D distance from the route configuration's start to its destination navpoint,
--       else the run's start_id/dest_id navpoints, else the first and last observation;
--   efficiency = SL / path_length (NULL when path_length is 0);
--   CCD: sum over consecutive moving step pairs A, B (x, y) of ChD = atan2(|AxB|, A.B) for
--       ChD > ccd_jitter (radians); MCDD: mean over the same pairs of ChD' * SL / |B|, where
--       ChD' is ChD above the jitter and 0 otherwise (pairs with |B| = 0 skipped);
--   NRD: headings of moving samples (yaw * 45/8192 degrees if yaw is present, else
--       atan2(vy, vx)) minus H_SL; nrd_mean in degrees, wrapped to (-180, 180];
--       nrd_angular_deviation in radians; skew and kurtosis are Berens' b and k;
--   HRL / FCD: heading runs of the moving samples by velocity heading, a run ending at the
--       first sample whose heading turns more than hrl_jitter from the run's first sample;
--       the last, unfinished run counts too. hrl = 100 * mean(S) / path_length, S the x-y
--       distance from a run's first to its last sample; fcd = mean run duration in ms;
--   moving_ms: sum of the intervals that follow a sample with speed >= v_min / unit_m;
--   idle_ms = elapsed_ms - moving_ms.

-- The turn between two angles in (-pi, pi], in radians in [0, pi]: |a - b| wrapped. The same
-- arithmetic as service/angles.py's turn_rad, so that both languages agree to the last bit.
CREATE FUNCTION iia_api.turn_rad(a float8, b float8) RETURNS float8
LANGUAGE sql IMMUTABLE PARALLEL SAFE AS $$
    SELECT pi() - abs(pi() - abs(a - b))
$$;

-- An angle in radians wrapped to (-pi, pi] (service/angles.py's wrap_rad).
CREATE FUNCTION iia_api.wrap_rad(a float8) RETURNS float8
LANGUAGE sql IMMUTABLE PARALLEL SAFE AS $$
    SELECT CASE WHEN w <= -pi() THEN w + 2 * pi() ELSE w END
    FROM (SELECT a - 2 * pi() * floor((a + pi()) / (2 * pi())) AS w) s
$$;

-- Heading runs, the sequential part (docs/metrics.md: a run ends at the first sample turning more
-- than the jitter from the run's FIRST heading). State {h0, x0, y0, t0, sum_s, n, sum_dt,
-- x, y, t, flag}, flag 1 = the last row started a run, 0 = a run is open, 2 = closed.
-- It is fed only the samples whose role is not settled by the window comparison (see
-- iia_api.compute_run_metrics), in time order, with a mode: 0 = compare with the anchor,
-- 1 = starts a run for sure (closing an open one), 2 = ends the open run and starts no run
-- the aggregate must follow (its own run is summed by the window part). Jitter in radians.
CREATE FUNCTION iia_api.heading_runs_step(s float8[], h float8, x float8, y float8,
                                          t float8, jitter float8, mode integer)
RETURNS float8[] LANGUAGE plpgsql IMMUTABLE PARALLEL SAFE AS $$
DECLARE
    d float8;
BEGIN
    IF s IS NULL THEN
        RETURN ARRAY[h, x, y, t, 0, 0, 0, x, y, t, CASE WHEN mode = 2 THEN 2 ELSE 1 END];
    END IF;
    IF mode = 0 THEN
        d := iia_api.turn_rad(h, s[1]);
    END IF;
    IF mode > 0 OR d > jitter THEN
        IF s[11] <> 2 THEN
            s[5] := s[5] + sqrt((x - s[2]) ^ 2 + (y - s[3]) ^ 2);
            s[6] := s[6] + 1;
            s[7] := s[7] + (t - s[4]);
        END IF;
        s[1] := h; s[2] := x; s[3] := y; s[4] := t;
        s[11] := CASE WHEN mode = 2 THEN 2 ELSE 1 END;
    ELSE
        s[11] := 0;
    END IF;
    s[8] := x; s[9] := y; s[10] := t;
    RETURN s;
END $$;

-- {sum_s, n_runs, sum_dt}, an open (unfinished) last run included.
CREATE FUNCTION iia_api.heading_runs_final(s float8[]) RETURNS float8[]
LANGUAGE sql IMMUTABLE PARALLEL SAFE AS $$
    SELECT CASE
        WHEN s IS NULL THEN NULL
        WHEN s[11] <> 0 THEN ARRAY[s[5], s[6], s[7]]
        ELSE ARRAY[s[5] + sqrt((s[8] - s[2]) ^ 2 + (s[9] - s[3]) ^ 2), s[6] + 1,
                   s[7] + (s[10] - s[4])]
    END
$$;

CREATE AGGREGATE iia_api.heading_runs(float8, float8, float8, float8, float8, integer) (
    SFUNC = iia_api.heading_runs_step, STYPE = float8[], FINALFUNC = iia_api.heading_runs_final
);

-- One row per observation with the per-sample quantities of docs/metrics.md, over every run. The
-- planner inlines it (plain SQL, STABLE, no SET), so a condition on run_id, the windows'
-- partition key, reaches the observation scan (its partitions and primary key): keep it so.
CREATE TYPE iia_api.trace_step AS (
    run_id bigint, seq integer, t_ms bigint, x float8, y float8, z float8,
    vx float8, vy float8, speed float8, is_first boolean, is_last boolean, kept boolean,
    moving boolean, step_length float8, moving_dt_ms bigint, heading_rad float8,
    velocity_heading_rad float8
);

CREATE FUNCTION iia_api.trace_steps_all(
    p_v_min float8 DEFAULT iia_api.threshold_default('v_min'))
RETURNS SETOF iia_api.trace_step
LANGUAGE sql STABLE PARALLEL SAFE AS $$
    SELECT b.run_id, b.seq, b.t_ms, b.x, b.y, b.z, b.vx, b.vy, b.speed,
           b.px IS NULL,
           b.next_t IS NULL,
           b.px IS NULL OR b.x <> b.px OR b.y <> b.py OR b.z <> b.pz,
           (b.px IS NULL OR b.x <> b.px OR b.y <> b.py OR b.z <> b.pz) AND b.speed >= b.v_min,
           coalesce(sqrt((b.x - b.px) * (b.x - b.px) + (b.y - b.py) * (b.y - b.py)
                        + (b.z - b.pz) * (b.z - b.pz)), 0),
           CASE WHEN b.speed >= b.v_min THEN b.next_t - b.t_ms END,
           CASE WHEN b.yaw IS NOT NULL THEN radians(b.yaw * 45.0 / 8192.0)
                ELSE atan2(b.vy, b.vx) END,
           atan2(b.vy, b.vx)
    FROM (
        SELECT a.*,
               lag(a.x) OVER w AS px, lag(a.y) OVER w AS py, lag(a.z) OVER w AS pz,
               lead(a.t_ms) OVER w AS next_t
        FROM (
            -- v_min in the run's terrain units per second
            SELECT o.run_id, o.seq, o.t_ms, ST_X(o.geom) AS x, ST_Y(o.geom) AS y,
                   ST_Z(o.geom) AS z, o.vx, o.vy, o.yaw,
                   sqrt(o.vx * o.vx + o.vy * o.vy + coalesce(o.vz * o.vz, 0)) AS speed,
                   p_v_min / t.unit_m AS v_min
            FROM iia.observation o
            JOIN iia.run r ON r.id = o.run_id
            JOIN iia.terrain t ON t.id = r.terrain_id
        ) a
        WINDOW w AS (PARTITION BY a.run_id ORDER BY a.seq)
    ) b
$$;

-- The same for the runs `p_run_ids`.
CREATE FUNCTION iia_api.trace_steps(
    p_run_ids bigint[], p_v_min float8 DEFAULT iia_api.threshold_default('v_min'))
RETURNS SETOF iia_api.trace_step LANGUAGE sql STABLE PARALLEL SAFE AS $$
    SELECT * FROM iia_api.trace_steps_all(p_v_min) s WHERE s.run_id = ANY (p_run_ids)
$$;

-- Per-run metrics of the runs `p_run_ids` (v_min in m/s, converted per run by its terrain's
-- unit_m; jitters in degrees; the defaults are the dissertation's): the one definition, used
-- by the stored table (iia_api.refresh_run_metrics at the defaults) and by the on-the-fly
-- look-ups (iia_api.run_metrics_for, iia_api.run_metrics_all).
CREATE FUNCTION iia_api.compute_run_metrics(
    p_run_ids bigint[],
    p_v_min float8 DEFAULT iia_api.threshold_default('v_min'),
    p_ccd_jitter_deg float8 DEFAULT iia_api.threshold_default('ccd_jitter_deg'),
    p_hrl_jitter_deg float8 DEFAULT iia_api.threshold_default('hrl_jitter_deg')
) RETURNS TABLE (
    run_id bigint, terrain_id integer, category text, subject text, route_config_id integer,
    source text, n_observations bigint, n_moving bigint, elapsed_ms bigint, moving_ms bigint,
    idle_ms bigint, path_length float8, straight_line_distance float8, h_sl_deg float8,
    sl_from text, cd float8, efficiency float8, ccd float8, mcdd float8, nrd_n bigint,
    nrd_mean float8, nrd_r float8, nrd_circular_variance float8, nrd_angular_deviation float8,
    nrd_skew float8, nrd_kurtosis float8, hrl float8, fcd float8, heading_runs bigint
)
-- JIT off: the row estimate of an array parameter is blind, and compiling the expressions
-- cost more than evaluating them (0.5 s per call measured).
LANGUAGE sql STABLE PARALLEL SAFE SET jit = off AS $$
    -- One pipeline, nothing materialized: three window passes over the same rows, each
    -- partitioned by the subset it needs (all samples; the moving ones; the samples that can
    -- end a heading run), so each needs only an incremental sort within a run; then one
    -- grouped aggregate per run.
    WITH g AS (
        SELECT d.run_id,
               count(*) AS n_observations,
               count(*) FILTER (WHERE d.moving) AS n_moving,
               max(d.t_ms) - min(d.t_ms) AS elapsed_ms,
               coalesce(sum(d.moving_dt_ms), 0)::bigint AS moving_ms,
               sum(d.step_length) AS path_length,
               max(d.x) FILTER (WHERE d.is_first) AS x0, max(d.y) FILTER (WHERE d.is_first) AS y0,
               max(d.z) FILTER (WHERE d.is_first) AS z0, max(d.x) FILTER (WHERE d.is_last) AS x1,
               max(d.y) FILTER (WHERE d.is_last) AS y1, max(d.z) FILTER (WHERE d.is_last) AS z1,
               sum(sin(d.heading_rad)) FILTER (WHERE d.moving) AS s1,
               sum(cos(d.heading_rad)) FILTER (WHERE d.moving) AS c1,
               sum(sin(2 * d.heading_rad)) FILTER (WHERE d.moving) AS s2,
               sum(cos(2 * d.heading_rad)) FILTER (WHERE d.moving) AS c2,
               coalesce(sum(d.chd) FILTER (WHERE d.chd > radians(p_ccd_jitter_deg)), 0) AS ccd,
               avg(CASE WHEN d.chd > radians(p_ccd_jitter_deg) THEN d.chd ELSE 0 END
                   / nullif(d.blen, 0)) FILTER (WHERE d.chd IS NOT NULL) AS mcdd_ratio,
               sum(d.nds) FILTER (WHERE d.trivial) AS hrl_s0,
               count(d.nds) FILTER (WHERE d.trivial) AS hrl_n0,
               sum(d.ndt) FILTER (WHERE d.trivial) AS hrl_dt0,
               iia_api.heading_runs(d.hv, d.x, d.y, d.t_ms::float8, radians(p_hrl_jitter_deg),
                                CASE WHEN d.trivial THEN 2 WHEN d.brk THEN 1 ELSE 0 END
                                ORDER BY d.seq)
                   FILTER (WHERE d.cand AND (NOT d.trivial OR d.term)) AS hr
        FROM (
            -- heading-run candidates (see iia_api.heading_runs_step): brk = turns more than
            -- 2 x jitter from the previous candidate, so it starts a run whatever that run's
            -- anchor was; a brk candidate followed by a brk candidate (or none) is a run of
            -- its own, summed by the window; only the others need the sequential aggregate.
            SELECT f.*,
                   f.brk AND (f.nh IS NULL OR iia_api.turn_rad(f.hv, f.nh) > radians(2 * p_hrl_jitter_deg))
                       AS trivial,
                   f.brk AND f.h2 IS NOT NULL
                       AND iia_api.turn_rad(f.hp, f.h2) <= radians(2 * p_hrl_jitter_deg) AS term
            FROM (
                SELECT e.*,
                       e.cand AND (e.hp IS NULL
                                   OR iia_api.turn_rad(e.hv, e.hp) > radians(2 * p_hrl_jitter_deg))
                           AS brk
                FROM (
                    SELECT c.*,
                           CASE WHEN c.cand THEN lag(c.hv) OVER w3 END AS hp,
                           CASE WHEN c.cand THEN lag(c.hv, 2) OVER w3 END AS h2,
                           CASE WHEN c.cand THEN lead(c.hv) OVER w3 END AS nh,
                           CASE WHEN c.cand THEN sqrt((lead(c.x) OVER w3 - c.x) ^ 2
                                                      + (lead(c.y) OVER w3 - c.y) ^ 2) END AS nds,
                           CASE WHEN c.cand THEN lead(c.t_ms) OVER w3 - c.t_ms END AS ndt
                    FROM (
                        -- moving samples: the ChD of the step pair ending here (lag 1 and
                        -- lag 2 among the moving samples); candidates: a moving sample
                        -- whose velocity heading repeats the previous one's cannot end a
                        -- heading run (the last moving sample stays: it ends one).
                        SELECT m.*,
                               CASE WHEN m.moving THEN atan2(abs(m.adx * m.bdy - m.ady * m.bdx),
                                                             m.adx * m.bdx + m.ady * m.bdy) END
                                   AS chd,
                               CASE WHEN m.moving THEN sqrt(m.bdx * m.bdx + m.bdy * m.bdy) END
                                   AS blen,
                               m.moving AND (m.hv_prev IS NULL OR m.hv <> m.hv_prev
                                             OR m.last_moving) AS cand
                        FROM (
                            SELECT s.run_id, s.seq, s.t_ms, s.x, s.y, s.z, s.is_first,
                                   s.is_last, s.moving, s.step_length, s.moving_dt_ms,
                                   s.heading_rad, s.velocity_heading_rad AS hv,
                                   s.x - lag(s.x) OVER w2 AS bdx, s.y - lag(s.y) OVER w2 AS bdy,
                                   lag(s.x) OVER w2 - lag(s.x, 2) OVER w2 AS adx,
                                   lag(s.y) OVER w2 - lag(s.y, 2) OVER w2 AS ady,
                                   lag(s.velocity_heading_rad) OVER w2 AS hv_prev,
                                   lead(s.seq) OVER w2 IS NULL AS last_moving
                            FROM iia_api.trace_steps(p_run_ids, p_v_min) s
                            WINDOW w2 AS (PARTITION BY s.run_id, s.moving ORDER BY s.seq)
                        ) m
                    ) c
                    WINDOW w3 AS (PARTITION BY c.run_id, c.cand ORDER BY c.seq)
                ) e
            ) f
        ) d
        GROUP BY d.run_id
    )
    SELECT g.run_id, r.terrain_id, r.category, r.subject, r.route_config_id, r.source,
           g.n_observations, g.n_moving, g.elapsed_ms, g.moving_ms,
           g.elapsed_ms - g.moving_ms,
           g.path_length, sl.d, degrees(atan2(sl.dy, sl.dx)), sl.src,
           g.path_length / nullif(sl.d, 0),
           sl.d / nullif(g.path_length, 0),
           g.ccd,
           g.mcdd_ratio * sl.d,
           g.n_moving,
           degrees(iia_api.wrap_rad(atan2(g.s1, g.c1) - atan2(sl.dy, sl.dx))),
           sqrt(g.s1 ^ 2 + g.c1 ^ 2) / g.n_moving,
           1 - sqrt(g.s1 ^ 2 + g.c1 ^ 2) / g.n_moving,
           -- (greatest() skips a NULL: without moving samples this is NULL like the others)
           CASE WHEN g.n_moving > 0
                THEN sqrt(greatest(2 * (1 - sqrt(g.s1 ^ 2 + g.c1 ^ 2) / g.n_moving), 0)) END,
           (g.s2 * cos(2 * atan2(g.s1, g.c1)) - g.c2 * sin(2 * atan2(g.s1, g.c1))) / g.n_moving,
           (g.c2 * cos(2 * atan2(g.s1, g.c1)) + g.s2 * sin(2 * atan2(g.s1, g.c1))) / g.n_moving,
           100 * (g.hrl_s / nullif(g.hrl_n, 0)) / nullif(g.path_length, 0),
           g.hrl_dt / nullif(g.hrl_n, 0),
           g.hrl_n::bigint
    FROM (
        SELECT g.*,
               coalesce(g.hrl_s0, 0) + coalesce(g.hr[1], 0) AS hrl_s,
               coalesce(g.hrl_n0, 0) + coalesce(g.hr[2], 0) AS hrl_n,
               coalesce(g.hrl_dt0, 0) + coalesce(g.hr[3], 0) AS hrl_dt
        FROM g
    ) g
    JOIN iia.run r ON r.id = g.run_id
    LEFT JOIN iia.route_config rc ON rc.id = r.route_config_id
    LEFT JOIN LATERAL (
        SELECT n.id, n.geom FROM iia.navpoint n WHERE n.id = coalesce(rc.start_id, r.start_id)
    ) ns ON true
    LEFT JOIN LATERAL (
        SELECT n.id, n.geom FROM iia.navpoint n WHERE n.id = coalesce(rc.dest_id, r.dest_id)
    ) nd ON true
    CROSS JOIN LATERAL (
        SELECT CASE WHEN ns.id IS NOT NULL AND nd.id IS NOT NULL
                    THEN ST_X(nd.geom) - ST_X(ns.geom) ELSE g.x1 - g.x0 END AS dx,
               CASE WHEN ns.id IS NOT NULL AND nd.id IS NOT NULL
                    THEN ST_Y(nd.geom) - ST_Y(ns.geom) ELSE g.y1 - g.y0 END AS dy,
               CASE WHEN ns.id IS NOT NULL AND nd.id IS NOT NULL
                    THEN ST_Z(nd.geom) - ST_Z(ns.geom) ELSE g.z1 - g.z0 END AS dz,
               CASE WHEN ns.id IS NOT NULL AND nd.id IS NOT NULL
                    THEN CASE WHEN rc.id IS NOT NULL THEN 'route_config' ELSE 'run' END
                    ELSE 'observations' END AS src
    ) sl0
    CROSS JOIN LATERAL (
        SELECT sl0.dx, sl0.dy, sl0.src, sqrt(sl0.dx ^ 2 + sl0.dy ^ 2 + sl0.dz ^ 2) AS d
    ) sl
$$;

-- Per-sample quantities at the default v_min (for inspection and ad-hoc queries); a
-- condition on run_id reaches the observation scan, so one run costs one run.
CREATE VIEW iia_api.observation_step AS
SELECT * FROM iia_api.trace_steps_all();

