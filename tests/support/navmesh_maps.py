"""Generated UT2004-sized navigation meshes, for the tests and the benchmarks: a grid of cells
(squares, some cut into triangles), some cells left out as holes, in Pogamut's format."""

from __future__ import annotations

import random
from pathlib import Path

Vertex = tuple[float, float, float]


def grid_mesh(
    n: int, cell: float = 750.0, holes: float = 0.12, seed: int = 3
) -> list[list[Vertex]]:
    """An n × n grid of `cell`-sized cells on z = 0; a share `holes` of them (seeded) missing,
    a third of the others cut along a diagonal into two triangles."""
    rng = random.Random(seed)
    polys: list[list[Vertex]] = []
    for i in range(n):
        for j in range(n):
            if rng.random() < holes:
                continue
            x0, y0, x1, y1 = i * cell, j * cell, (i + 1) * cell, (j + 1) * cell
            a, b, c, d = (x0, y0, 0.0), (x1, y0, 0.0), (x1, y1, 0.0), (x0, y1, 0.0)
            if rng.random() < 1 / 3:
                polys += [[a, b, c], [a, c, d]]
            else:
                polys.append([a, b, c, d])
    return polys


def write_pogamut(path: Path, polys: list[list[Vertex]]) -> Path:
    """A `.navmesh` file: one `v` line per distinct vertex, 0-based `p` lines."""
    index: dict[Vertex, int] = {}
    lines = ["# generated grid navmesh"]
    faces = []
    for poly in polys:
        for v in poly:
            if v not in index:
                index[v] = len(index)
                lines.append(f"v {v[0]} {v[1]} {v[2]}")
        faces.append("p " + " ".join(str(index[v]) for v in poly))
    path.write_text("\n".join(lines + faces) + "\n")
    return path
