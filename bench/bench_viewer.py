"""Viewer benchmark: what the route viewer's terrain requests cost on a 100k-navpoint grid.

A live `iia serve` on a throwaway database with a generated grid of about 100,000 navpoints
and 200,000 reachspecs. Per zoom level (0: the whole terrain in one tile; 3: a district;
6: a few streets, navpoints shown) the vector tiles a 1280 × 800 px viewport needs, fetched
as the browser would (4 at a time), at several viewport centres: bytes and milliseconds per
viewport. Baseline in the same run: the whole terrain's graph as one GeoJSON document (what
a viewer without viewport serving would load first), built by the database. Writes its
section of BENCHMARKS.md.
Usage: .venv/bin/python bench/bench_viewer.py
"""

from __future__ import annotations

import math
import statistics
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import httpx
import psycopg

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from bench.benchlib import machine, write_section  # noqa: E402
from tests.support.database import fresh_database  # noqa: E402
from tests.support.graphs import insert_grid  # noqa: E402
from tests.support.service import live_service  # noqa: E402

MARK = "viewer"
N = 317  # 317 × 316 = 100,172 navpoints
VIEW_W, VIEW_H = 1280, 800
ZOOMS = (0, 3, 6)
CENTRES = ((0.5, 0.5), (0.25, 0.3), (0.7, 0.65), (0.4, 0.8), (0.85, 0.2))

_WHOLE = """
SELECT json_build_object('type', 'FeatureCollection', 'features', (
    SELECT json_agg(f) FROM (
        SELECT json_build_object('type', 'Feature', 'id', r.id,
               'geometry', ST_AsGeoJSON(ST_Force2D(r.geom))::json) AS f
        FROM iia.reachspec r WHERE r.terrain_id = %(t)s
        UNION ALL
        SELECT json_build_object('type', 'Feature', 'id', n.id,
               'properties', json_build_object('ext_id', n.ext_id),
               'geometry', ST_AsGeoJSON(ST_Force2D(n.geom))::json)
        FROM iia.navpoint n WHERE n.terrain_id = %(t)s) x))::text
"""


def viewport_tiles(view: dict[str, Any], z: int, cx: float, cy: float) -> list[tuple[int, int]]:
    """The (x, y) of the tiles at zoom z that a VIEW_W × VIEW_H px viewport centred on the
    grid fraction (cx, cy) touches (tiles of tile_px pixels)."""
    px = view["tiles"]["tile_px"]
    n = 1 << z
    total = n * px  # the grid's width in pixels at this zoom
    x0, x1 = cx * total - VIEW_W / 2, cx * total + VIEW_W / 2
    y0, y1 = cy * total - VIEW_H / 2, cy * total + VIEW_H / 2
    cols = range(max(0, math.floor(x0 / px)), min(n, math.ceil(x1 / px)))
    rows = range(max(0, math.floor(y0 / px)), min(n, math.ceil(y1 / px)))
    return [(x, y) for x in cols for y in rows]


def fetch_viewport(
    client: httpx.Client, base: str, url: str, z: int, tiles: list[tuple[int, int]]
) -> dict[str, Any]:
    def one(xy: tuple[int, int]) -> tuple[int, dict[str, str]]:
        r = client.get(base + url.format(z=z, x=xy[0], y=xy[1]))
        r.raise_for_status()
        return len(r.content), dict(r.headers)

    t0 = time.perf_counter()
    with ThreadPoolExecutor(max_workers=4) as pool:
        got = list(pool.map(one, tiles))
    ms = (time.perf_counter() - t0) * 1000
    return {
        "ms": ms,
        "bytes": sum(b for b, _ in got),
        "tiles": len(tiles),
        "edges": sum(int(h["x-reachspecs"]) for _, h in got),
        "navpoints": sum(int(h["x-navpoints"]) for _, h in got if h["x-navpoints"] != "omitted"),
        "generalised": sum(h["x-generalised"] == "1" for _, h in got),
        "truncated": sum(h["x-truncated"] == "1" for _, h in got),
    }


def main() -> None:
    with fresh_database("iia_bench") as url:
        with psycopg.connect(url) as conn:
            t0 = time.perf_counter()
            grid = insert_grid(conn, "bench-viewer", N, N - 1, spacing=200.0)
            conn.commit()
            counts = conn.execute(
                "SELECT (SELECT count(*) FROM iia.navpoint WHERE terrain_id = %(t)s),"
                " (SELECT count(*) FROM iia.reachspec WHERE terrain_id = %(t)s)",
                {"t": grid.id},
            ).fetchone()
            assert counts is not None
            print(f"grid: {counts[0]} navpoints, {counts[1]} reachspecs in "
                  f"{time.perf_counter() - t0:.0f} s", flush=True)  # fmt: skip
            base_ms, base_bytes = [], 0
            for _ in range(3):
                t0 = time.perf_counter()
                doc = conn.execute(_WHOLE, {"t": grid.id}).fetchone()
                base_ms.append((time.perf_counter() - t0) * 1000)
                assert doc is not None
                base_bytes = len(doc[0].encode())
        baseline_ms = min(base_ms)
        with live_service(url, ready="/ready") as base, httpx.Client(timeout=120) as client:
            t0 = time.perf_counter()
            view = client.get(f"{base}/terrains/bench-viewer/view").json()
            view_ms = (time.perf_counter() - t0) * 1000
            tmpl = view["tiles"]["url"].replace("{name}", "bench-viewer")
            # the tile URL template uses {z}/{x}/{y}; str.format fills them
            results: dict[int, list[dict[str, Any]]] = {}
            for z in ZOOMS:
                fetch_viewport(client, base, tmpl, z, viewport_tiles(view, z, 0.5, 0.5))  # warm
                results[z] = [
                    fetch_viewport(client, base, tmpl, z, viewport_tiles(view, z, cx, cy))
                    for cx, cy in CENTRES
                ]
                med = statistics.median(r["ms"] for r in results[z])
                print(f"zoom {z}: median {med:.0f} ms per viewport", flush=True)
    lines = [
        "## Viewer: terrain requests per viewport (bench/bench_viewer.py)",
        "",
        f"Machine: {machine()}. A generated grid of {counts[0]:,} navpoints and {counts[1]:,}"
        " reachspecs (200 uu apart) behind a live `iia serve`; a 1280 × 800 px viewport of"
        " 512 px vector tiles (`GET /terrains/{name}/tiles/{z}/{x}/{y}.mvt`) fetched 4 at a"
        f" time, at {len(CENTRES)} viewport centres per zoom (medians). Baseline, same run: the"
        " whole graph as one GeoJSON document built by the database (best of 3), what a viewer"
        " without viewport serving would load first. The terrain's view"
        f" (`GET /terrains/{{name}}/view`, once per terrain): {view_ms:.0f} ms.",
        "",
        "| zoom | tiles | kB per viewport | ms per viewport | edges drawn | navpoints |"
        " generalised tiles | bytes / baseline | ms / baseline |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for z in ZOOMS:
        rs = results[z]
        kb = statistics.median(r["bytes"] for r in rs) / 1024
        ms = statistics.median(r["ms"] for r in rs)
        lines.append(
            f"| {z} | {statistics.median(r['tiles'] for r in rs):.0f} | {kb:,.0f} | {ms:,.0f} |"
            f" {statistics.median(r['edges'] for r in rs):,.0f} |"
            f" {statistics.median(r['navpoints'] for r in rs):,.0f} |"
            f" {statistics.median(r['generalised'] for r in rs):.0f} |"
            f" {kb * 1024 / base_bytes:.3f} | {ms / baseline_ms:.3f} |"
        )
    lines += [
        f"| baseline: whole graph as GeoJSON | 1 | {base_bytes / 1024:,.0f} | {baseline_ms:,.0f}"
        f" | {counts[1]:,} | {counts[0]:,} | – | 1 | 1 |",
        "",
        "Zoom 0 shows the whole terrain: its tile is generalised (edges snapped to a 128-step"
        " lattice and de-duplicated), so it stays small although every edge is read. At zoom 6"
        " a tile holds a few hundred edges and its navpoints, at full resolution.",
    ]
    write_section(MARK, lines)
    print("\n".join(lines))


if __name__ == "__main__":
    main()
