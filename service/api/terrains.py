"""GET /terrains and GET /terrains/{name}."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter

from service.api.deps import ReadConn, TerrainName
from service.terrains import list_terrains, terrain_info

router = APIRouter(tags=["terrains"])


@router.get("/terrains")
def get_terrains(conn: ReadConn) -> list[dict[str, Any]]:
    """All terrains with their counts."""
    return list_terrains(conn)


@router.get("/terrains/{name}")
def get_terrain(conn: ReadConn, name: TerrainName) -> dict[str, Any]:
    """One terrain: counts, extent, units, connected components."""
    return terrain_info(conn, name)
