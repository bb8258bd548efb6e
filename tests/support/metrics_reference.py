"""An independent numpy implementation of the realism metrics, written from docs/metrics.md.

Used by the tests to check the SQL (`sql/30_metrics.sql`); it shares no code with it.
Documented choices it follows (docs/observations.md): 3-D path length and SL; moving =
kept (position differs from the previous sample) and speed >= v_min; MCDD pairs with a
zero-length B are skipped and ChD at or below the jitter counts 0; the unfinished last
heading run counts; hrl = 100 * mean(S) / path length.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np


def turn(a: float, b: float) -> float:
    d = abs(a - b) % (2 * math.pi)
    return 2 * math.pi - d if d > math.pi else d


def reference_metrics(
    t: np.ndarray,
    xyz: np.ndarray,
    vel: np.ndarray,
    yaw: np.ndarray | None = None,
    sl_points: tuple[np.ndarray, np.ndarray] | None = None,
    v_min: float = 1.0,
    ccd_jitter_deg: float = 0.0,
    hrl_jitter_deg: float = 0.005,
) -> dict[str, Any]:
    order = np.argsort(t, kind="stable")
    t, xyz, vel = t[order], xyz[order], vel[order]
    n = len(t)
    keep = np.ones(n, dtype=bool)
    keep[1:] = np.any(xyz[1:] != xyz[:-1], axis=1)
    speed = np.linalg.norm(vel, axis=1)
    moving = keep & (speed >= v_min)
    path = float(np.linalg.norm(np.diff(xyz, axis=0), axis=1).sum())
    a, b = sl_points if sl_points is not None else (xyz[0], xyz[-1])
    sl = float(np.linalg.norm(b - a))
    h_sl = math.atan2(b[1] - a[1], b[0] - a[0])
    out: dict[str, Any] = {
        "n_observations": n,
        "path_length": path,
        "straight_line_distance": sl,
        "h_sl_deg": math.degrees(h_sl),
        "cd": path / sl if sl else None,
        "efficiency": sl / path if path else None,
        "elapsed_ms": int(t[-1] - t[0]),
    }
    moving_ms = sum(int(t[i + 1] - t[i]) for i in range(n - 1) if speed[i] >= v_min)
    out["moving_ms"], out["idle_ms"] = moving_ms, int(t[-1] - t[0]) - moving_ms

    p = xyz[moving, :2]
    chd, blen = [], []
    for j in range(len(p) - 2):
        A, B = p[j + 1] - p[j], p[j + 2] - p[j + 1]
        chd.append(math.atan2(abs(A[0] * B[1] - A[1] * B[0]), A[0] * B[0] + A[1] * B[1]))
        blen.append(math.hypot(*B))
    jit = math.radians(ccd_jitter_deg)
    out["ccd"] = sum(c for c in chd if c > jit)
    ratios = (
        [(c if c > jit else 0.0) / (bl / sl) for c, bl in zip(chd, blen, strict=True) if bl > 0]
        if sl
        else []
    )
    out["mcdd"] = float(np.mean(ratios)) if ratios else None

    if yaw is not None:
        heading = np.radians(yaw[order] * 45.0 / 8192.0)
    else:
        heading = np.arctan2(vel[:, 1], vel[:, 0])
    alpha = heading[moving] - h_sl
    if len(alpha):
        C, S = np.cos(alpha).sum(), np.sin(alpha).sum()
        r = math.hypot(C, S) / len(alpha)
        mean = math.atan2(S, C)
        out.update(
            nrd_r=r,
            nrd_mean=math.degrees(mean),
            nrd_circular_variance=1 - r,
            nrd_angular_deviation=math.sqrt(2 * (1 - r)),
            nrd_skew=float(np.mean(np.sin(2 * (alpha - mean)))),
            nrd_kurtosis=float(np.mean(np.cos(2 * (alpha - mean)))),
        )

    hv = np.arctan2(vel[moving, 1], vel[moving, 0])
    tm, pm = t[moving], xyz[moving, :2]
    runs_s, runs_t = [], []
    start = 0
    hj = math.radians(hrl_jitter_deg)
    for k in range(1, len(hv)):
        if turn(hv[start], hv[k]) > hj:
            runs_s.append(math.dist(pm[start], pm[k]))
            runs_t.append(tm[k] - tm[start])
            start = k
    if len(hv) and start != len(hv) - 1:
        runs_s.append(math.dist(pm[start], pm[-1]))
        runs_t.append(tm[-1] - tm[start])
    out["hrl"] = 100 * float(np.mean(runs_s)) / path if runs_s and path else None
    out["fcd"] = float(np.mean(runs_t)) if runs_t else None
    return out
