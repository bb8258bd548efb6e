"""Interim in-memory metrics (CD, CCD, NRD R, HRL) of a trace, the definitions of
sql/30_metrics.sql, until `service.measure.metrics.trace_metrics` lands; same keys."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from service.measure.trace import Trace

XYZ = tuple[float, float, float]


def _turn(a: float, b: float) -> float:
    d = abs(a - b)
    return 2 * math.pi - d if d > math.pi else d


def trace_metrics(
    trace: Trace,
    *,
    sl_from: tuple[XYZ, XYZ] | None,
    v_min: float,
    ccd_jitter_deg: float = 0.0,
    hrl_jitter_deg: float = 0.005,
) -> dict[str, Any]:
    """Path length, SL, CD, CCD, NRD R and HRL of one trace (v_min in units per second)."""
    p = trace.xyz
    n = len(p)
    step = np.zeros(n)
    step[1:] = np.linalg.norm(np.diff(p, axis=0), axis=1)
    kept = np.ones(n, dtype=bool)
    kept[1:] = np.any(np.diff(p, axis=0) != 0, axis=1)
    speed = np.linalg.norm(trace.v, axis=1)
    moving = kept & (speed >= v_min)
    a, b = (p[0], p[-1]) if sl_from is None else (np.asarray(sl_from[0]), np.asarray(sl_from[1]))
    sl = float(np.linalg.norm(np.asarray(b) - np.asarray(a)))
    path = float(step.sum())
    m = p[moving]
    ccd = 0.0
    if len(m) >= 3:
        d = np.diff(m[:, :2], axis=0)
        u, w = d[:-1], d[1:]
        chd = np.arctan2(np.abs(u[:, 0] * w[:, 1] - u[:, 1] * w[:, 0]), (u * w).sum(axis=1))
        ccd = float(chd[chd > math.radians(ccd_jitter_deg)].sum())
    if trace.yaw is not None:
        heading = np.radians(trace.yaw[moving] * 45.0 / 8192.0)
    else:
        heading = np.arctan2(trace.v[moving, 1], trace.v[moving, 0])
    nm = int(moving.sum())
    nrd_r = float(np.hypot(np.sin(heading).sum(), np.cos(heading).sum()) / nm) if nm else None
    hv = np.arctan2(trace.v[moving, 1], trace.v[moving, 0])
    cand = np.ones(nm, dtype=bool)
    if nm > 1:
        cand[1:] = hv[1:] != hv[:-1]
        cand[-1] = True
    hx, hy, ht = m[cand, 0], m[cand, 1], trace.t_ms[moving][cand]
    hh = hv[cand]
    jitter = math.radians(hrl_jitter_deg)
    s_sum, runs, dt_sum = 0.0, 0, 0.0
    hrl = fcd = None
    if len(hh):
        i0, started = 0, True
        for k in range(1, len(hh)):
            if _turn(hh[k], hh[i0]) > jitter:
                s_sum += math.hypot(hx[k] - hx[i0], hy[k] - hy[i0])
                runs += 1
                dt_sum += float(ht[k] - ht[i0])
                i0, started = k, True
            else:
                started = False
        if not started:
            k = len(hh) - 1
            s_sum += math.hypot(hx[k] - hx[i0], hy[k] - hy[i0])
            runs += 1
            dt_sum += float(ht[k] - ht[i0])
        if runs and path > 0:
            hrl = 100 * (s_sum / runs) / path
            fcd = dt_sum / runs
    return {
        "n_observations": n,
        "n_moving": nm,
        "path_length": path,
        "straight_line_distance": sl,
        "cd": path / sl if sl > 0 else None,
        "ccd": ccd,
        "nrd_r": nrd_r,
        "hrl": hrl,
        "fcd": fcd,
        "heading_runs": runs,
    }
