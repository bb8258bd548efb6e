"""What tests and benchmarks share (bench/ imports it; tests/ never imports bench/): the
fixtures (`fixtures`), a fresh migrated database (`database`), a live service (`service`),
terrain factories (`terrains`, `graphs`, `navmesh_maps`, `stats`), the API fuzzer (`fuzz`,
`hostile`), a replica pair (`replica_cluster`) and the helpers of single test families."""
