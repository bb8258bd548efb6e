"""Kalman smoothing of positions: a constant-velocity model per axis, filtered forward and
smoothed backward (Rauch-Tung-Striebel), in numpy.

`rts_smooth` does one trace with a scalar loop; `rts_smooth_batch` does many traces at once,
one vectorised step per sample index across the traces (padded to the longest), which is
what measuring thousands of generated runs needs. Both compute the same recursions in the
same order. The process is white acceleration of standard deviation q, so a step of dt adds
q² [[dt³/3, dt²/2], [dt²/2, dt]]; positions are measured with standard deviation r. The
covariances are the same for every axis (same model, same noise): computed once per step.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

#: The prior standard deviation of the velocity, in multiples of the larger noise: diffuse.
VELOCITY_PRIOR = 100.0


def rts_smooth(t_ms: np.ndarray, xyz: np.ndarray, r_std: float, q_std: float) -> np.ndarray:
    """Rauch-Tung-Striebel smoothed positions of a constant-velocity Kalman filter, each axis
    on its own (position measured with std `r_std`; white acceleration noise `q_std`, so the
    process noise of a step dt is q² [[dt³/3, dt²/2], [dt²/2, dt]]). The covariances are the
    same for every axis (same model, same noise), so they are computed once per step."""
    n = len(t_ms)
    dts = (np.diff(t_ms).astype(float) / 1000.0).tolist()
    r, q = r_std * r_std, q_std * q_std
    z = [xyz[:, k].tolist() for k in range(3)]
    # filtered state per axis (p, v), covariance (a, b, c) = [[a, b], [b, c]]; predictions
    fp = [[0.0] * n for _ in range(3)]
    fv = [[0.0] * n for _ in range(3)]
    fa, fb, fc = [0.0] * n, [0.0] * n, [0.0] * n
    pa, pb, pc = [0.0] * n, [0.0] * n, [0.0] * n
    a, b, c = r, 0.0, (VELOCITY_PRIOR * max(r_std, q_std)) ** 2
    p = [z[k][0] for k in range(3)]
    v = [0.0, 0.0, 0.0]
    fa[0], fb[0], fc[0] = a, b, c
    for k in range(3):
        fp[k][0], fv[k][0] = p[k], v[k]
    for i in range(1, n):
        dt = dts[i - 1]
        a2 = a + 2 * dt * b + dt * dt * c + q * dt**3 / 3
        b2 = b + dt * c + q * dt * dt / 2
        c2 = c + q * dt
        pa[i], pb[i], pc[i] = a2, b2, c2
        s = a2 + r
        k0, k1 = a2 / s, b2 / s
        for k in range(3):
            pp = fp[k][i - 1] + dt * fv[k][i - 1]
            innov = z[k][i] - pp
            fp[k][i] = pp + k0 * innov
            fv[k][i] = fv[k][i - 1] + k1 * innov
        a, b, c = a2 - k0 * a2, b2 - k0 * b2, c2 - k1 * b2
        fa[i], fb[i], fc[i] = a, b, c
    out = np.empty((n, 3))
    for k in range(3):
        sp, sv = fp[k][n - 1], fv[k][n - 1]
        out[n - 1, k] = sp
        col_p, col_v = fp[k], fv[k]
        for i in range(n - 2, -1, -1):
            dt = dts[i]
            # gain G = P_i F^T (P^-_{i+1})^-1
            ab, bc = fa[i] + dt * fb[i], fb[i] + dt * fc[i]
            A, B, C = pa[i + 1], pb[i + 1], pc[i + 1]
            det = A * C - B * B
            g00, g01 = (ab * C - fb[i] * B) / det, (fb[i] * A - ab * B) / det
            g10, g11 = (bc * C - fc[i] * B) / det, (fc[i] * A - bc * B) / det
            dp = sp - (col_p[i] + dt * col_v[i])
            dv = sv - col_v[i]
            sp = col_p[i] + g00 * dp + g01 * dv
            sv = col_v[i] + g10 * dp + g11 * dv
            out[i, k] = sp
    return out


def rts_smooth_batch(
    t_ms: Sequence[np.ndarray],
    xyz: Sequence[np.ndarray],
    r_std: np.ndarray,
    q_std: np.ndarray,
) -> list[np.ndarray]:
    """`rts_smooth` of many traces at once (noise per trace); each trace needs 2+ samples."""
    b = len(t_ms)
    lens = np.array([len(t) for t in t_ms])
    n = int(lens.max())
    dt = np.ones((b, n))  # dt[:, i]: from sample i - 1 to i; padding steps are harmless
    z = np.zeros((b, n, 3))
    for k, (t, p) in enumerate(zip(t_ms, xyz, strict=True)):
        dt[k, 1 : len(t)] = np.diff(t).astype(float) / 1000.0
        z[k, : len(t)] = p
        z[k, len(t) :] = p[-1]
    r = np.asarray(r_std, dtype=float) ** 2
    q = np.asarray(q_std, dtype=float) ** 2
    fp = np.empty((b, n, 3))
    fv = np.empty((b, n, 3))
    fa, fb, fc = np.empty((b, n)), np.empty((b, n)), np.empty((b, n))
    pa, pb, pc = np.empty((b, n)), np.empty((b, n)), np.empty((b, n))
    a = r.copy()
    bb = np.zeros(b)
    c = (VELOCITY_PRIOR * np.maximum(np.sqrt(r), np.sqrt(q))) ** 2
    fa[:, 0], fb[:, 0], fc[:, 0] = a, bb, c
    fp[:, 0], fv[:, 0] = z[:, 0], 0.0
    for i in range(1, n):
        d = dt[:, i]
        a2 = a + 2 * d * bb + d * d * c + q * d**3 / 3
        b2 = bb + d * c + q * d * d / 2
        c2 = c + q * d
        pa[:, i], pb[:, i], pc[:, i] = a2, b2, c2
        s = a2 + r
        k0, k1 = (a2 / s)[:, None], (b2 / s)[:, None]
        pp = fp[:, i - 1] + d[:, None] * fv[:, i - 1]
        innov = z[:, i] - pp
        fp[:, i] = pp + k0 * innov
        fv[:, i] = fv[:, i - 1] + k1 * innov
        a, bb, c = a2 - k0[:, 0] * a2, b2 - k0[:, 0] * b2, c2 - k1[:, 0] * b2
        fa[:, i], fb[:, i], fc[:, i] = a, bb, c
    last = lens - 1
    rows = np.arange(b)
    sp, sv = fp[rows, last].copy(), fv[rows, last].copy()
    out = np.empty((b, n, 3))
    out[rows, last] = sp
    for i in range(n - 2, -1, -1):
        d = dt[:, i + 1]
        ab, bc = fa[:, i] + d * fb[:, i], fb[:, i] + d * fc[:, i]
        A, B, C = pa[:, i + 1], pb[:, i + 1], pc[:, i + 1]
        det = A * C - B * B
        g00, g01 = (ab * C - fb[:, i] * B) / det, (fb[:, i] * A - ab * B) / det
        g10, g11 = (bc * C - fc[:, i] * B) / det, (fc[:, i] * A - bc * B) / det
        dp = sp - (fp[:, i] + d[:, None] * fv[:, i])
        dv = sv - fv[:, i]
        nsp = fp[:, i] + g00[:, None] * dp + g01[:, None] * dv
        nsv = fv[:, i] + g10[:, None] * dp + g11[:, None] * dv
        inside = (i < last)[:, None]  # a trace's own last sample starts its backward pass
        sp = np.where(inside, nsp, sp)
        sv = np.where(inside, nsv, sv)
        out[:, i] = np.where(inside, nsp, out[:, i])
    return [out[k, : lens[k]].copy() for k in range(b)]
