-- The uniform hexagonal pathnode pattern (dissertation §4.2.3, Fig. 4.2) over a terrain's
-- free space: UnrealED's "Build AI Paths", in PostGIS. Used by loaders/hexgrid.py.
--
-- Lattice: axial coordinates (i, j) around a centre (cx, cy); local position
-- u = (i + j/2)·s, v = j·s·√3/2, rotated by `rotation_deg`. Each point has six neighbours at
-- distance s, the corners of a hexagon around it: (i±1, j), (i, j±1), (i−1, j+1), (i+1, j−1).

-- What a navpoint or reachspec must not touch: the union of the terrain's obstacles near
-- `area`, grown by `clearance`. The buffer's arcs are polygons whose edges lie inside the true
-- circle; growing the radius by 1/cos(pi/32) (8 segments per quarter circle) puts them
-- outside, so "does not intersect" implies "keeps at least `clearance`". NULL: no obstacles.
-- One geometry for the whole grid lets PostGIS prepare it once (its prepared-geometry cache)
-- instead of probing the obstacles' index per point and segment.
CREATE FUNCTION iia_api.hexgrid_blocked(
    p_terrain_id integer, area geometry, clearance float8)
RETURNS geometry
LANGUAGE sql STABLE AS $$
    SELECT ST_Union(CASE WHEN clearance > 0
                         THEN ST_Buffer(o.geom, clearance / cos(pi() / 32), 8)
                         ELSE o.geom END)
    FROM iia.obstacle o
    WHERE o.terrain_id = p_terrain_id AND o.geom && ST_Expand(area, clearance * 1.01)
$$;

-- The lattice points inside `area`.
CREATE FUNCTION iia_api.hexgrid_lattice(area geometry, spacing float8, rotation_deg float8)
RETURNS TABLE (i integer, j integer, geom geometry)
LANGUAGE sql IMMUTABLE PARALLEL SAFE AS $$
    WITH frame AS (
        SELECT ST_X(c) AS cx, ST_Y(c) AS cy,
               -- radius of the circle around the centre that holds the whole area
               sqrt(power(ST_XMax(area) - ST_XMin(area), 2)
                    + power(ST_YMax(area) - ST_YMin(area), 2)) / 2 AS r,
               spacing * sqrt(3) / 2 AS h,
               cos(radians(rotation_deg)) AS ct, sin(radians(rotation_deg)) AS st
        FROM (SELECT ST_Centroid(ST_Envelope(area)) AS c) e
    )
    SELECT p.i, p.j, p.geom
    FROM frame f
    CROSS JOIN generate_series(-ceil(f.r / f.h)::integer, ceil(f.r / f.h)::integer) AS jj
    CROSS JOIN generate_series(ceil(-f.r / spacing - jj * 0.5)::integer,
                               floor(f.r / spacing - jj * 0.5)::integer) AS ii
    CROSS JOIN LATERAL (
        SELECT ii AS i, jj AS j, ST_SetSRID(ST_MakePoint(
                   f.cx + (ii + jj * 0.5) * spacing * f.ct - jj * f.h * f.st,
                   f.cy + (ii + jj * 0.5) * spacing * f.st + jj * f.h * f.ct), ST_SRID(area)) AS geom
        OFFSET 0) p
    WHERE ST_Intersects(area, p.geom)
$$;

-- The lattice points inside `area` that do not touch `blocked` (see iia_api.hexgrid_blocked).
CREATE FUNCTION iia_api.hexgrid_nodes(
    area geometry, blocked geometry, spacing float8, rotation_deg float8 DEFAULT 0)
RETURNS TABLE (i integer, j integer, geom geometry)
-- The SET clause keeps the function from being inlined, so an argument expression (e.g. a call
-- of iia_api.hexgrid_blocked) is evaluated once, not once per lattice point; JIT only costs here.
LANGUAGE sql IMMUTABLE SET jit = off AS $$
    SELECT l.i, l.j, l.geom FROM iia_api.hexgrid_lattice(area, spacing, rotation_deg) l
    WHERE blocked IS NULL OR NOT ST_Intersects(blocked, l.geom)
$$;
