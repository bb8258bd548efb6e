"""The notice that data from OpenStreetMap carries wherever the service stores or shows it:
terrain sources, load messages, report figures and tables, the viewer (docs/viewer.md)."""

from __future__ import annotations

#: The OpenStreetMap attribution and licence (https://www.openstreetmap.org/copyright).
OSM_ATTRIBUTION = "© OpenStreetMap contributors, ODbL 1.0"
OSM_COPYRIGHT_URL = "https://www.openstreetmap.org/copyright"
#: The same for a web map, with the link OpenStreetMap asks for.
OSM_ATTRIBUTION_HTML = OSM_ATTRIBUTION.replace(
    "OpenStreetMap", f'<a href="{OSM_COPYRIGHT_URL}">OpenStreetMap</a>', 1
)


def is_osm(source: str | None, srid: int) -> bool:
    """Whether a terrain's data is from OpenStreetMap and carries the notice: its source
    names OSM, or it is georeferenced (every georeferenced demo and loader terrain is)."""
    src = (source or "").lower()
    return srid != 0 or "osm" in src or "openstreetmap" in src
