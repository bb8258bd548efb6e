-- Navigation-graph views and functions (re-runnable).

-- The edges as pgRouting wants them: cost = length x cost factor; a one-way reachspec has
-- no reverse direction (reverse_cost -1). x1..y2 feed pgr_aStar's heuristic.
CREATE OR REPLACE VIEW iia.routing_edge AS
SELECT r.id,
       r.terrain_id,
       r.source,
       r.target,
       r.length * r.cost_factor AS cost,
       CASE WHEN r.two_way THEN r.length * r.cost_factor ELSE -1 END AS reverse_cost,
       ST_X(ST_StartPoint(r.geom)) AS x1,
       ST_Y(ST_StartPoint(r.geom)) AS y1,
       ST_X(ST_EndPoint(r.geom)) AS x2,
       ST_Y(ST_EndPoint(r.geom)) AS y2,
       r.geom
FROM iia.reachspec r;

-- Connected components of a terrain's graph (edges taken as undirected); a navpoint
-- without reachspecs is a component of its own.
CREATE OR REPLACE FUNCTION iia.terrain_components(p_terrain_id integer)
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

-- The navpoint nearest to (x, y) in the plane, with its distance. `geom <-> point` is the
-- 2-D distance and the GiST index of navpoint.geom serves it (KNN), so this is an index
-- walk, not a scan of the terrain: the left operand must stay the bare column and the right
-- one constant in the query (the SRID of the terrain's stored points, as the planner uses).
CREATE OR REPLACE FUNCTION iia.nearest_navpoint(p_terrain_id integer, p_x float8, p_y float8)
RETURNS TABLE (navpoint_id bigint, ext_id text, distance float8)
LANGUAGE sql STABLE AS $$
    SELECT n.id, n.ext_id,
           ST_Distance(ST_Force2D(n.geom), ST_SetSRID(ST_MakePoint(p_x, p_y), ST_SRID(n.geom)))
    FROM iia.navpoint n
    WHERE n.terrain_id = p_terrain_id
    ORDER BY n.geom <-> ST_SetSRID(ST_MakePoint(p_x, p_y),
                                   (SELECT ST_SRID(m.geom) FROM iia.navpoint m
                                    WHERE m.terrain_id = p_terrain_id LIMIT 1))
    LIMIT 1
$$;

-- Per-terrain summary used by `iia terrain show` and GET /terrains/{name}.
CREATE OR REPLACE VIEW iia.terrain_summary AS
SELECT t.id, t.name, t.srid, t.unit_m, t.walk_speed, t.description, t.source, t.created_at,
       (SELECT count(*) FROM iia.navpoint n WHERE n.terrain_id = t.id) AS navpoints,
       (SELECT count(*) FROM iia.reachspec r WHERE r.terrain_id = t.id) AS reachspecs,
       (SELECT count(*) FROM iia.obstacle o WHERE o.terrain_id = t.id) AS obstacles,
       (SELECT count(*) FROM iia.route_config c WHERE c.terrain_id = t.id) AS route_configs,
       (SELECT ST_Extent(n.geom) FROM iia.navpoint n WHERE n.terrain_id = t.id) AS extent
FROM iia.terrain t;
