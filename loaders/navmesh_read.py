"""Read navigation meshes: Pogamut `.navmesh` and Wavefront OBJ polygon meshes (docs/navmesh.md).

Both are line-based text: `v x y z` vertices, then polygons as vertex indices (`p i j k …`
0-based in Pogamut's files, `f a b c …` 1-based in OBJ, where `a/b/c` forms keep the
vertex index and a negative index counts back from the last vertex read). The result is a
`Mesh` in the terrain's frame (z up): OBJ exports of Recast, Unity and Godot are y-up and
are turned with `up="y"` ((x, y, z) → (x, -z, y), which keeps the handedness).

Every error names the file and the line. Polygons that collapse to fewer than three
distinct vertices or to no area seen from above are dropped and counted, not errors.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from service.errors import LoadError

FORMATS = ("pogamut", "obj", "recast")
#: Bounds on what one file may ask of a load.
MAX_VERTICES = 5_000_000
MAX_POLYGONS = 2_000_000
MAX_POLYGON_VERTICES = 256
MAX_COORDINATE = 1e10

# OBJ statements that carry nothing for a walkable surface.
_OBJ_IGNORED = {"vt", "vn", "vp", "o", "g", "s", "usemtl", "mtllib", "l", "cstype", "deg"}


@dataclass
class Mesh:
    """Vertices (n × 3, z up) and polygons (vertex index lists), with their file lines."""

    file: str
    vertices: np.ndarray
    polygons: list[list[int]]
    lines: list[int]  # the file line of each polygon
    ids: list[int] = field(default_factory=list)  # its 0-based number among the file's polygons
    up: str = "z"  # the file's up axis (the vertices are already turned to z up)
    dropped: dict[str, int] = field(default_factory=dict)


def detect_format(path: Path, fmt: str | None) -> str:
    if fmt is not None:
        if fmt.lower() not in FORMATS:
            raise LoadError(str(path), f"unknown format {fmt!r}; expected one of {FORMATS}")
        return fmt.lower()
    name = path.name.lower()
    if name.endswith(".navmesh"):
        return "pogamut"
    if name.endswith(".obj"):
        return "obj"
    if name.endswith(".bin"):
        return "recast"
    raise LoadError(str(path), "unknown format: name it .navmesh or .obj, or pass --format")


def _coordinates(file: str, line: int, tokens: list[str]) -> tuple[float, float, float]:
    if len(tokens) < 3:
        raise LoadError(file, "a vertex needs x, y and z", line=line)
    try:
        x, y, z = (float(t) for t in tokens[:3])
    except ValueError as exc:
        raise LoadError(file, f"not a number in {' '.join(tokens[:3])!r}", line=line) from exc
    if not all(math.isfinite(c) and abs(c) <= MAX_COORDINATE for c in (x, y, z)):
        raise LoadError(file, f"a coordinate is not a finite number within ±{MAX_COORDINATE:g}",
                        line=line)  # fmt: skip
    return x, y, z


def _index(file: str, line: int, token: str, base: int, nvert: int) -> int:
    """A 0-based vertex index from a polygon token (OBJ: `a`, `a/b`, `a//c`, `a/b/c`)."""
    head = token.split("/", 1)[0]
    try:
        value = int(head)
    except ValueError as exc:
        raise LoadError(file, f"not a vertex index: {token!r}", line=line) from exc
    if base == 1 and value < 0:
        value = nvert + value  # -1: the last vertex read so far
    elif base == 1 and value == 0:
        raise LoadError(file, "OBJ vertex indices start at 1 (0 is not a vertex)", line=line)
    else:
        value -= base
    if value < 0:
        raise LoadError(file, f"vertex index {token!r} is before the first vertex", line=line)
    return value


def read_mesh(path: Path, fmt: str, up: str = "z") -> Mesh:
    """Parse a Pogamut `.navmesh` (`fmt="pogamut"`) or an OBJ file (`fmt="obj"`)."""
    file = str(path)
    if fmt == "recast":
        raise LoadError(
            file,
            "Recast/Detour binary tiles are not read: no maintained Python reader exists; "
            "export the mesh as OBJ (RecastDemo: 'Save' of the poly mesh) and load that",
        )
    vkey, pkey, base = ("v", "p", 0) if fmt == "pogamut" else ("v", "f", 1)
    vertices: list[tuple[float, float, float]] = []
    polygons: list[list[int]] = []
    lines: list[int] = []
    try:
        with open(path, encoding="utf-8-sig") as stream:
            for number, text in enumerate(stream, start=1):
                tokens = text.split()
                if not tokens or tokens[0].startswith("#"):
                    continue
                key = tokens[0]
                if key == vkey:
                    if len(vertices) >= MAX_VERTICES:
                        raise LoadError(file, f"more than {MAX_VERTICES} vertices", line=number)
                    vertices.append(_coordinates(file, number, tokens[1:]))
                elif key == pkey:
                    if len(polygons) >= MAX_POLYGONS:
                        raise LoadError(file, f"more than {MAX_POLYGONS} polygons", line=number)
                    if not 3 <= len(tokens) - 1 <= MAX_POLYGON_VERTICES:
                        raise LoadError(
                            file,
                            f"a polygon has 3 to {MAX_POLYGON_VERTICES} vertices, not "
                            f"{len(tokens) - 1}",
                            line=number,
                        )
                    polygons.append(
                        [_index(file, number, t, base, len(vertices)) for t in tokens[1:]]
                    )
                    lines.append(number)
                elif fmt == "pogamut" or key not in _OBJ_IGNORED:
                    raise LoadError(
                        file, f"unknown statement {key[:40]!r}; expected {vkey} or {pkey}",
                        line=number,
                    )  # fmt: skip
    except UnicodeDecodeError as exc:
        raise LoadError(file, "not UTF-8 text") from exc
    nvert = len(vertices)
    for poly, number in zip(polygons, lines, strict=True):
        bad = next((i for i in poly if i >= nvert), None)
        if bad is not None:
            raise LoadError(
                file, f"vertex index {bad + base} is out of range (the file has {nvert})",
                line=number,
            )  # fmt: skip
    if not polygons:
        raise LoadError(file, f"no polygons ({pkey} lines)")
    xyz = np.array(vertices, dtype=float).reshape(-1, 3)
    if up == "y":
        xyz = np.column_stack([xyz[:, 0], -xyz[:, 2], xyz[:, 1]])
    elif up != "z":
        raise LoadError(file, f"up must be 'y' or 'z', not {up!r}")
    return _cleaned(Mesh(file, xyz, polygons, lines, up=up))


def _cleaned(mesh: Mesh) -> Mesh:
    """Drop repeated vertices in a polygon, then polygons with no area seen from above."""
    keep_p: list[list[int]] = []
    keep_l: list[int] = []
    keep_i: list[int] = []
    degenerate = 0
    for k, (poly, line) in enumerate(zip(mesh.polygons, mesh.lines, strict=True)):
        ring = [v for i, v in enumerate(poly) if v != poly[i - 1]]
        xy = mesh.vertices[ring, :2]
        area = 0.5 * float(
            np.dot(xy[:, 0], np.roll(xy[:, 1], -1)) - np.dot(xy[:, 1], np.roll(xy[:, 0], -1))
        )
        if len(set(ring)) < 3 or abs(area) <= 1e-12 * max(1.0, float(np.ptp(xy) ** 2)):
            degenerate += 1
            continue
        keep_p.append(ring)
        keep_l.append(line)
        keep_i.append(k)
    if not keep_p:
        raise LoadError(mesh.file, "every polygon is degenerate (no area seen from above)")
    mesh.polygons, mesh.lines, mesh.ids = keep_p, keep_l, keep_i
    mesh.dropped["degenerate_polygons"] = degenerate
    return mesh
