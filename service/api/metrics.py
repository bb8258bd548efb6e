"""GET /metrics (the catalogue), GET /runs/{id}/metrics and GET /terrains/{name}/metrics
(docs/metrics.md)."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Depends, Query

from service.api.deps import ReadConn, RunId, TerrainName
from service.metric_catalogue import CATALOGUE, CCD_JITTER_DEG, HRL_JITTER_DEG, THRESHOLDS, V_MIN
from service.metrics import MetricParams, metrics_of_run, metrics_of_terrain

router = APIRouter(tags=["metrics"])
VMin = Query(
    V_MIN,
    ge=0,
    le=1e9,
    allow_inf_nan=False,
    description="Moving threshold in m/s, converted by each run's terrain unit_m"
    f" (default {V_MIN} m/s = 1 uu/s).",
)
CcdJitter = Query(CCD_JITTER_DEG, ge=0, le=180, description="CCD jitter threshold, degrees.")
HrlJitter = Query(HRL_JITTER_DEG, ge=0, le=180, description="HRL jitter threshold, degrees.")


def metric_params(
    v_min: float = VMin, ccd_jitter_deg: float = CcdJitter, hrl_jitter_deg: float = HrlJitter
) -> MetricParams:
    """The metric thresholds of a request's query (the stored metrics' by default)."""
    return MetricParams(v_min, ccd_jitter_deg, hrl_jitter_deg)


Thresholds = Annotated[MetricParams, Depends(metric_params)]


@router.get("/metrics")
def get_metric_catalogue() -> dict[str, Any]:
    """Every per-run quantity the service measures, as `iia_api.metric` lists it (name, SQL
    type, unit, label, title, place in the reports, interval, whether it is reported,
    banded, validated, a realism feature, stored), and the thresholds' defaults."""
    return {
        "metrics": [m.as_row() for m in CATALOGUE],
        "thresholds": dict(THRESHOLDS),
    }


@router.get("/runs/{run_id}/metrics")
def get_run_metrics(conn: ReadConn, run_id: RunId, params: Thresholds) -> dict[str, Any]:
    """CD, CCD (radians), MCDD, NRD (mean in degrees), HRL (100 × mean S), FCD (ms), counts,
    times and lengths of one run; 404 when it has no observations."""
    return metrics_of_run(conn, run_id, params)


@router.get("/terrains/{name}/metrics")
def get_terrain_metrics(
    conn: ReadConn, name: TerrainName, params: Thresholds
) -> list[dict[str, Any]]:
    """The metrics of every run of the terrain that has observations."""
    return metrics_of_terrain(conn, name, params)
