"""GET /stats, /stats/compare, /stats/classification, /bands and /runs/{id}/assessment."""

from __future__ import annotations

from typing import Annotated, Any, Literal

import psycopg
from fastapi import APIRouter, Query

from service.api.deps import Conn, RunId
from service.measure.store import ensure_for_run, ensure_measured
from service.stats.assess import assess_run, classification_table
from service.stats.bands import HUMAN_CATEGORIES, band_profile
from service.stats.compare import compare_groups
from service.stats.descriptive import category_statistics, terrain_ids
from service.stats.groups import default_groups, parse_groups

router = APIRouter(tags=["statistics"])
_HUMANS = ",".join(HUMAN_CATEGORIES)

Terrains = Annotated[
    list[str],
    Query(
        max_length=50, description="Terrain name(s): repeat or comma-separate for a terrain set."
    ),
]
OptTerrains = Annotated[
    list[str] | None,
    Query(max_length=50, description="Terrain set of the reference bands (default: the run's)."),
]
Categories = Annotated[
    str | None,
    Query(max_length=2000, description="Groups: H1,H2 (each), H1+H2 (a union), H6…H11."),
]
Humans = Annotated[str, Query(max_length=2000, description="Human categories of the bands.")]
Confidence = Annotated[float, Query(gt=0.5, lt=1.0)]
ApproxQ = Annotated[Literal["auto", "exact", "normal"], Query()]
Profile = Annotated[Literal["published", "reference"], Query()]
Measurement = Annotated[
    str,
    Query(
        min_length=1,
        max_length=200,
        pattern=r"^[^/]{1,200}$",
        description="Measurement profile (docs/measurement.md): raw (the stored metrics, the"
        " default), gps, or a saved one; missing measurements are computed first.",
    ),
]


def _split(values: list[str] | None) -> list[str]:
    return [v.strip() for x in values or [] for v in x.split(",") if v.strip()]


def _tids(conn: psycopg.Connection, names: list[str] | None) -> list[int]:
    return terrain_ids(conn, _split(names))


@router.get("/stats")
def get_stats(
    conn: Conn,
    terrain: Terrains,
    metric: Annotated[list[str] | None, Query(max_length=50)] = None,
    categories: Categories = None,
    unions: bool = False,
    confidence: Confidence = 0.95,
    approximation: ApproxQ = "auto",
    measurement: Measurement = "raw",
) -> dict[str, Any]:
    """N, mean, median, SE, SD and the §5.4 interval per category (or union) and metric."""
    tids = _tids(conn, terrain)
    groups = parse_groups(categories) or default_groups(conn, tids, unions)
    metrics = _split(metric) or None
    ensure_measured(conn, measurement, terrain_ids=tids)
    rows = category_statistics(conn, tids, groups, metrics, confidence, approximation, measurement)
    return {
        "terrains": _split(terrain),
        "confidence": confidence,
        "measurement": measurement,
        "rows": rows,
    }


@router.get("/stats/compare")
def get_compare(
    conn: Conn,
    terrain: Terrains,
    metric: Annotated[str, Query(max_length=100)],
    a: Annotated[str, Query(max_length=500, description="A category or union.")],
    b: Annotated[str, Query(max_length=500, description="Another category or union.")],
    measurement: Measurement = "raw",
) -> dict[str, Any]:
    """Mann–Whitney U, Welch t and normality tests of one metric between two groups."""
    tids = _tids(conn, terrain)
    ensure_measured(conn, measurement, terrain_ids=tids)
    return compare_groups(conn, tids, metric, a, b, measurement)


@router.get("/bands")
def get_bands(
    conn: Conn,
    terrain: Annotated[list[str] | None, Query(max_length=50)] = None,
    profile: Profile = "reference",
    categories: Humans = _HUMANS,
    confidence: Confidence = 0.95,
    approximation: ApproxQ = "auto",
    measurement: Measurement = "raw",
) -> dict[str, Any]:
    """The human bands of a profile: `reference` (from stored runs, needs terrain) or
    `published` (Hanold 2013)."""
    tids = _tids(conn, terrain) if profile == "reference" or terrain else []
    if profile == "reference":
        ensure_measured(conn, measurement, terrain_ids=tids)
    prof = band_profile(
        conn, profile, tids, _split([categories]), confidence, approximation, measurement
    )
    return prof.as_dict()


@router.get("/stats/classification")
def get_classification(
    conn: Conn,
    terrain: Terrains,
    profile: Profile = "published",
    bands_terrain: OptTerrains = None,
    measurement: Measurement = "raw",
) -> list[dict[str, Any]]:
    """Runs assessed human / not human per category and metric (Tables 5.25–5.33)."""
    tids = _tids(conn, terrain)
    btids = _tids(conn, bands_terrain) if bands_terrain else tids
    ensure_measured(conn, measurement, terrain_ids=list(dict.fromkeys([*tids, *btids])))
    bands = band_profile(conn, profile, btids, measurement=measurement)
    return classification_table(conn, tids, bands, measurement=measurement)


@router.get("/runs/{run_id}/assessment")
def get_assessment(
    conn: Conn,
    run_id: RunId,
    profile: Profile = "published",
    bands_terrain: OptTerrains = None,
    categories: Humans = _HUMANS,
    confidence: Confidence = 0.95,
    approximation: ApproxQ = "auto",
    measurement: Measurement = "raw",
) -> dict[str, Any]:
    """Value, band and inside per metric, the combined verdict and the Bonferroni joint one."""
    tids = _tids(conn, bands_terrain) if bands_terrain else None
    ensure_for_run(conn, measurement, run_id, tids)
    return assess_run(
        conn,
        run_id,
        profile,
        tids,
        _split([categories]),
        confidence,
        approximation,
        measurement=measurement,
    )
