-- A terrain's walkable area (docs/navmesh.md): the polygons of the navigation mesh it was
-- loaded from, one row per polygon in the file's order, in the terrain's frame. A terrain
-- without rows here has no walkable area (a navgraph or OSM terrain). The navmesh loader
-- also stores the area's complement (within the mesh's extent) as obstacles of kind
-- 'outside_walkable', so IIA*'s sight-line test, which asks the obstacle GiST, treats
-- everything off the mesh as blocking.
CREATE TABLE iia.walkable_area (
    terrain_id integer NOT NULL REFERENCES iia.terrain (id) ON DELETE CASCADE,
    polygon    integer NOT NULL CHECK (polygon >= 0),
    geom       geometry(PolygonZ) NOT NULL CHECK (NOT ST_IsEmpty(geom)),
    PRIMARY KEY (terrain_id, polygon)
);
CREATE INDEX walkable_area_geom_gix ON iia.walkable_area USING gist (geom);
