"""The human route-choice model: perceived edge costs, seeded per run (docs/algorithm.md,
"Route noise").

People do not walk the exact shortest path. Following the random-utility (probit) models of
route choice (Daganzo & Sheffi 1977; simulated by perturbing link costs, Sheffi & Powell
1982, as in the link-perturbation choice-set generation of Bovy & Fiorenzo-Catalano 2007),
a walker plans with perceived costs: every edge's true cost times a random multiplier drawn
once per run. The walker then takes the least *perceived* cost path, a slightly longer one
than the shortest.

The multiplier is `exp(sigma · |Z|)`, Z a standard normal per (seed, edge) whose variance is
half the edge's own and half a smooth spatial field of correlation length `length` (terrain
units), computed in SQL inside the edges query (the normals: `sql/15_route_noise.sql`). Multipliers are at least 1, so every edge still costs at least its
Euclidean length: the A* heuristic stays admissible and the box certificate of
`service.planner.astar` stays valid. The run's length, cost and metrics are those of the
true edges.
"""

from __future__ import annotations

from dataclasses import dataclass

from psycopg import sql

# The edges query of pgr_aStar with each edge's cost (and reverse cost, unless the edge is
# one-way: -1) times its multiplier m = exp(sigma·|Z|). Layers, each computed once per edge
# (OFFSET 0): the midpoint and its lattice cell (i, j) with fractions (u, v); the edge's own
# normal and the field's bilinear interpolation of the cell's corner normals, divided by the
# interpolation's standard deviation (variance 1 everywhere); Z = (own + field) / sqrt 2.
_CELLS = sql.SQL(
    "SELECT c.*, floor(c.gx)::bigint AS i, floor(c.gy)::bigint AS j,"
    " c.gx - floor(c.gx) AS u, c.gy - floor(c.gy) AS v"
    " FROM (SELECT e.*, (e.x1 + e.x2) / 2 AS mx, (e.y1 + e.y2) / 2 AS my,"
    " (e.x1 + e.x2) / 2 / {cell} AS gx, (e.y1 + e.y2) / 2 / {cell} AS gy"
    " FROM ({base} OFFSET 0) e) c"
)
_FIELD_Z = sql.SQL(
    "(iia_api.noise_own({seed}, mx, my)"
    " + ((1 - u) * (1 - v) * iia_api.noise_corner({seed}, i, j)"
    " + u * (1 - v) * iia_api.noise_corner({seed}, i + 1, j)"
    " + (1 - u) * v * iia_api.noise_corner({seed}, i, j + 1)"
    " + u * v * iia_api.noise_corner({seed}, i + 1, j + 1))"
    " / sqrt(((1 - u) * (1 - u) + u * u) * ((1 - v) * (1 - v) + v * v))) / sqrt(2::float8)"
)
_OWN_Z = sql.SQL("iia_api.noise_own({seed}, mx, my)")
_NOISY = sql.SQL(
    "SELECT id, source, target, cost * m AS cost,"
    " CASE WHEN reverse_cost < 0 THEN reverse_cost ELSE reverse_cost * m END AS reverse_cost,"
    " x1, y1, x2, y2"
    " FROM (SELECT f.*, exp({sigma} * abs({z})) AS m FROM ({cells} OFFSET 0) f OFFSET 0) q"
    " ORDER BY id"
)


@dataclass(frozen=True)
class RouteNoise:
    """One run's perceived costs: `sigma` (0: the true costs), the spatial field's
    correlation length `length` in terrain units (0: every edge independent), the run's
    `seed`."""

    sigma: float
    length: float
    seed: int

    @property
    def active(self) -> bool:
        return self.sigma > 0

    def wrap(self, base: sql.Composable) -> sql.Composable:
        """The edges query `base` with perceived costs (unchanged when not active)."""
        if not self.active:
            return base
        seed = sql.SQL("{}::bigint").format(sql.Literal(int(self.seed)))
        field = self.length > 0
        cells = _CELLS.format(
            cell=sql.SQL("{}::float8").format(sql.Literal(float(self.length if field else 1.0))),
            base=base,
        )
        z = (_FIELD_Z if field else _OWN_Z).format(seed=seed)
        sigma = sql.SQL("{}::float8").format(sql.Literal(float(self.sigma)))
        return _NOISY.format(sigma=sigma, z=z, cells=cells)


def run_noise(sigma: float, length: float, seed: int | None) -> RouteNoise | None:
    """The perceived costs of a run planned with `seed` (None when sigma is 0: the planner
    then runs exactly the noise-free queries)."""
    if sigma <= 0:
        return None
    return RouteNoise(sigma, length, 0 if seed is None else seed)
