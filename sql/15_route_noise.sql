-- The human route-choice model's perceived edge costs (docs/algorithm.md, "Route noise";
-- re-runnable). A walker perceives an edge as costing its true cost times a multiplier
-- exp(sigma * |Z|) >= 1, Z a standard normal fixed per (seed, edge): half of Z's variance is
-- the edge's own, half a smooth field over space (value noise on a lattice of `cell` terrain
-- units, so neighbouring streets are perceived alike and a detour is a whole street). The
-- multipliers are >= 1, so the Euclidean A* heuristic stays admissible.
--
-- Randomness comes from hashint8extended / hashfloat8extended (the portable hash functions
-- of hash partitioning): the same seed and edge give the same multiplier on every database
-- holding the same terrain, whatever its ids (an edge is keyed by its midpoint).
--
-- Every function is one SQL expression, so the planner inlines them into the edges query;
-- the multiplier itself (the field's bilinear interpolation) is composed there, in layers
-- (service/planner/noise.py): as one function of its own it was not inlined and cost 40 us
-- an edge, against about 6 in layers.

-- A uniform in (0, 1) from a 64-bit key and a seed (53 bits of the hash). Every constant is
-- float8: a numeric literal would turn the arithmetic into numeric (5x slower).
CREATE FUNCTION iia_api.noise_uniform(p_key bigint, p_seed bigint)
RETURNS float8 LANGUAGE sql IMMUTABLE PARALLEL SAFE AS $$
    SELECT ((hashint8extended(p_key, p_seed) & 9007199254740991)::float8 + 0.5::float8)
           / 9007199254740992.0::float8
$$;

-- A standard normal from a key and a seed (Box-Muller on two uniforms).
CREATE FUNCTION iia_api.noise_normal(p_key bigint, p_seed bigint)
RETURNS float8 LANGUAGE sql IMMUTABLE PARALLEL SAFE AS $$
    SELECT sqrt(-2.0::float8 * ln(iia_api.noise_uniform(p_key, p_seed)))
           * cos(2.0::float8 * pi() * iia_api.noise_uniform(p_key, p_seed # 6148914691236517205))
$$;

-- The lattice normal at corner (i, j) of the field of seed p_seed.
CREATE FUNCTION iia_api.noise_corner(p_seed bigint, i bigint, j bigint)
RETURNS float8 LANGUAGE sql IMMUTABLE PARALLEL SAFE AS $$
    SELECT iia_api.noise_normal(i * 4294967296 + j, hashint8extended(p_seed, 1))
$$;

-- The edge's own normal, keyed by its midpoint (mx, my).
CREATE FUNCTION iia_api.noise_own(p_seed bigint, mx float8, my float8)
RETURNS float8 LANGUAGE sql IMMUTABLE PARALLEL SAFE AS $$
    SELECT iia_api.noise_normal(hashfloat8extended(mx, hashfloat8extended(my, p_seed)), p_seed)
$$;
