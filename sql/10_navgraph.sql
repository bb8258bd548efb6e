-- Navigation-graph views and functions (re-runnable).

-- The edges as pgRouting wants them: cost = length x cost factor; a one-way reachspec has
-- no reverse direction (reverse_cost -1). x1..y2 feed pgr_aStar's heuristic: the ends'
-- coordinates stored with the reachspec (generated columns, migration 0023), not read from
-- geom per row.
CREATE VIEW iia_api.routing_edge AS
SELECT r.id,
       r.terrain_id,
       r.source,
       r.target,
       r.length * r.cost_factor AS cost,
       CASE WHEN r.two_way THEN r.length * r.cost_factor ELSE -1 END AS reverse_cost,
       r.x1,
       r.y1,
       r.x2,
       r.y2,
       r.geom
FROM iia.reachspec r;

-- The edges of routing_edge whose geometry's box meets a box (PostGIS `&&`), in id order:
-- the batch planner's segment A* edge query (service/batch_db.py), the same rows as the
-- single route's query. PL/pgSQL keeps its query's plan for the session, so the hundreds of
-- edge queries of a batch are not planned one by one, as the SQL text pgr_aStar is given is
-- at every call.
CREATE FUNCTION iia_api.box_edges(p_terrain_id integer, p_x0 float8, p_y0 float8,
                                  p_x1 float8, p_y1 float8, p_srid integer)
RETURNS TABLE (id bigint, source bigint, target bigint, cost float8, reverse_cost float8,
               x1 float8, y1 float8, x2 float8, y2 float8)
LANGUAGE plpgsql STABLE AS $$
BEGIN
    RETURN QUERY
    SELECT e.id, e.source, e.target, e.cost, e.reverse_cost, e.x1, e.y1, e.x2, e.y2
    FROM iia_api.routing_edge e
    WHERE e.terrain_id + 0 = p_terrain_id
      AND e.geom && ST_MakeEnvelope(p_x0, p_y0, p_x1, p_y1, p_srid)
    ORDER BY e.id;
END $$;

-- Connected components of a terrain's graph (edges taken as undirected); a navpoint
-- without reachspecs is a component of its own.
CREATE FUNCTION iia_api.terrain_components(p_terrain_id integer)
RETURNS TABLE (navpoint_id bigint, component bigint)
LANGUAGE plpgsql STABLE AS $$
BEGIN
    RETURN QUERY
    WITH cc AS (
        SELECT c.node, c.component
        FROM pgr_connectedComponents(format(
            'SELECT id, source, target, 1.0::float8 AS cost, 1.0::float8 AS reverse_cost
               FROM iia.reachspec WHERE terrain_id = %s', p_terrain_id)) c
    )
    SELECT n.id, coalesce(cc.component, n.id)
    FROM iia.navpoint n LEFT JOIN cc ON cc.node = n.id
    WHERE n.terrain_id = p_terrain_id;
END $$;

-- Strongly connected components of a terrain's graph (one-way reachspecs one way only):
-- navpoints of one component can each reach every other. A navpoint without reachspecs is
-- a component of its own.
CREATE FUNCTION iia_api.terrain_strong_components(p_terrain_id integer)
RETURNS TABLE (navpoint_id bigint, component bigint)
LANGUAGE plpgsql STABLE AS $$
BEGIN
    RETURN QUERY
    WITH sc AS (
        SELECT c.node, c.component
        FROM pgr_strongComponents(format(
            'SELECT id, source, target, 1.0::float8 AS cost,
                    CASE WHEN two_way THEN 1.0 ELSE -1.0 END::float8 AS reverse_cost
               FROM iia.reachspec WHERE terrain_id = %s', p_terrain_id)) c
    )
    SELECT n.id, coalesce(sc.component, n.id)
    FROM iia.navpoint n LEFT JOIN sc ON sc.node = n.id
    WHERE n.terrain_id = p_terrain_id;
END $$;

-- The exact nearest of a terrain's navpoints within the box of radius p_d around (x, y): the
-- fallback of iia_api.nearest_navpoint below. PL/pgSQL, so that it is planned when it runs and
-- weighs little on the plans of its callers (a batch of snaps would otherwise cost enough
-- to be JIT-compiled).
CREATE FUNCTION iia_api.nearest_navpoint_in_box(p_terrain_id integer, p_x float8,
                                                       p_y float8, p_d float8)
RETURNS TABLE (navpoint_id bigint, ext_id text, distance float8)
LANGUAGE plpgsql STABLE ROWS 1 AS $$
BEGIN
    RETURN QUERY
    SELECT n.id, n.ext_id,
           sqrt((ST_X(n.geom) - p_x) * (ST_X(n.geom) - p_x)
                + (ST_Y(n.geom) - p_y) * (ST_Y(n.geom) - p_y)) AS d
    FROM iia.navpoint n
    WHERE n.terrain_id = p_terrain_id
      AND n.geom && ST_Expand(ST_SetSRID(ST_MakePoint(p_x, p_y),
                                         (SELECT t.srid FROM iia.terrain t
                                          WHERE t.id = p_terrain_id)), p_d)
    ORDER BY 3, 1
    LIMIT 1;
END $$;

-- The navpoint of a terrain nearest to (x, y) in the plane, with its distance; ties go to the
-- lowest id. An index walk confined to the terrain, whatever else shares its coordinates:
-- - the candidates: a KNN walk of the GiST index of navpoint.geom by `<#>` (the distance of
--   the index boxes; the left operand the bare column, the right one constant) with the
--   terrain filter, the first 16, with their exact distances d in the plane. `<#>` compares
--   boxes only, so the navpoints of other terrains the walk passes (another SRID, where
--   frames overlap) raise no mixed-SRID error, which `<->` did: its exact recheck runs
--   before the terrain filter;
-- - the answer: the candidate of the least d. The boxes are float4, rounded outwards, so a
--   box distance never exceeds the exact one: every navpoint after the candidates is at
--   least their largest box distance away, and when that exceeds d (all but always: the
--   candidates' box distances span the 16 nearest) d is the least of all;
-- - otherwise (16 navpoints in a ring as wide as the float4 rounding, or equidistant)
--   iia_api.nearest_navpoint_in_box with radius d decides.
CREATE FUNCTION iia_api.nearest_navpoint(p_terrain_id integer, p_x float8, p_y float8)
RETURNS TABLE (navpoint_id bigint, ext_id text, distance float8)
LANGUAGE sql STABLE AS $$
    WITH c AS MATERIALIZED (
        SELECT n.id, n.ext_id,
               n.geom <#> ST_SetSRID(ST_MakePoint(p_x, p_y),
                                     (SELECT t.srid FROM iia.terrain t
                                      WHERE t.id = p_terrain_id)) AS bd,
               sqrt((ST_X(n.geom) - p_x) * (ST_X(n.geom) - p_x)
                    + (ST_Y(n.geom) - p_y) * (ST_Y(n.geom) - p_y)) AS d
        FROM iia.navpoint n
        WHERE n.terrain_id = p_terrain_id
        ORDER BY n.geom <#> ST_SetSRID(ST_MakePoint(p_x, p_y),
                                       (SELECT t.srid FROM iia.terrain t
                                        WHERE t.id = p_terrain_id))
        LIMIT 16
    ), best AS MATERIALIZED (
        SELECT c.id, c.ext_id, c.d,
               (SELECT count(*) < 16 OR max(a.bd) > c.d FROM c a) AS exact
        FROM c ORDER BY c.d, c.id LIMIT 1
    )
    SELECT b.id, b.ext_id, b.d FROM best b WHERE b.exact
    UNION ALL
    SELECT r.navpoint_id, r.ext_id, r.distance
    FROM best b, iia_api.nearest_navpoint_in_box(p_terrain_id, p_x, p_y, b.d) r
    WHERE NOT b.exact
$$;

-- The default largest snap distance of a terrain, in its units: 10 % of the diagonal of its
-- navpoints' extent, and at least 100 m (docs/navgraph-format.md, "Snapping"). It reads the
-- terrain's navpoints, so callers ask for it only when a snap is longer than 100 m.
CREATE FUNCTION iia_api.snap_limit(p_terrain_id integer)
RETURNS float8
LANGUAGE sql STABLE AS $$
    SELECT greatest(100.0 / t.unit_m,
                    0.1 * coalesce((SELECT sqrt((ST_XMax(e) - ST_XMin(e)) ^ 2
                                                + (ST_YMax(e) - ST_YMin(e)) ^ 2)
                                    FROM (SELECT ST_Extent(n.geom) AS e FROM iia.navpoint n
                                          WHERE n.terrain_id = t.id) x), 0))
    FROM iia.terrain t WHERE t.id = p_terrain_id
$$;

-- Per-terrain summary used by `iia terrain show` and GET /terrains/{name}.
CREATE VIEW iia_api.terrain_summary AS
SELECT t.id, t.name, t.srid, t.unit_m, t.walk_speed, t.description, t.source, t.created_at,
       (SELECT count(*) FROM iia.navpoint n WHERE n.terrain_id = t.id) AS navpoints,
       (SELECT count(*) FROM iia.reachspec r WHERE r.terrain_id = t.id) AS reachspecs,
       (SELECT count(*) FROM iia.obstacle o WHERE o.terrain_id = t.id) AS obstacles,
       (SELECT count(*) FROM iia.route_config c WHERE c.terrain_id = t.id) AS route_configs,
       (SELECT ST_Extent(n.geom) FROM iia.navpoint n WHERE n.terrain_id = t.id) AS extent
FROM iia.terrain t;
