-- The planar coordinates of each reachspec's ends, stored with the row (generated from geom,
-- so every writer keeps them right). iia.routing_edge hands them to pgr_aStar's heuristic
-- for every edge of a segment's box; computed in the view they cost four geometry reads a
-- row, a third of a segment A* on a large navmesh (BENCHMARKS.md, bench:iia_edges).
ALTER TABLE iia.reachspec
    ADD COLUMN x1 double precision GENERATED ALWAYS AS (ST_X(ST_StartPoint(geom))) STORED,
    ADD COLUMN y1 double precision GENERATED ALWAYS AS (ST_Y(ST_StartPoint(geom))) STORED,
    ADD COLUMN x2 double precision GENERATED ALWAYS AS (ST_X(ST_EndPoint(geom))) STORED,
    ADD COLUMN y2 double precision GENERATED ALWAYS AS (ST_Y(ST_EndPoint(geom))) STORED;
