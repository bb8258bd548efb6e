-- Bulk loads of navpoints and reachspecs: drop the btree_gist (terrain_id, geom) indexes of
-- 0002 on the two graph tables. PostgreSQL 15 cannot sort-build them, so they took ~85% of a
-- bulk load's index builds (BENCHMARKS.md, bench:load_navgraph); the plain gist (geom)
-- indexes of 0001 with a terrain_id filter answer the planner's box queries about as fast,
-- also with several terrains in one coordinate frame (bench:box_queries). The obstacle
-- table keeps its (terrain_id, geom) index: it is small and never bulk-loaded.
DROP INDEX IF EXISTS iia.navpoint_terrain_geom_gix;
DROP INDEX IF EXISTS iia.reachspec_terrain_geom_gix;
