"""HTTP routers, one module per resource."""

from __future__ import annotations

from fastapi import APIRouter


def routers() -> list[APIRouter]:
    from service.api import (
        batch,
        health,
        measurements,
        metrics,
        observations,
        profiles,
        routes,
        runs,
        stats,
        terrains,
    )

    return [
        health.router,
        terrains.router,
        routes.router,
        batch.router,
        runs.router,
        stats.router,
        observations.router,
        metrics.router,
        profiles.router,
        measurements.router,
    ]
