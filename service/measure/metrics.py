"""The realism metrics of traces in memory: numpy, exactly the SQL of `iia_api.compute_run_metrics`.

`sql/30_metrics.sql` is the definition (its header lists every choice; docs/observations.md
explains them); this module computes the same columns from `Trace` arrays, so generated
runs can be measured without a database round trip (calibration, realism checks) and the
preprocessed traces of a measurement profile (`service.measure.preprocess`) get their
metrics without being stored as observations. `tests/test_metrics_numpy.py` proves
equality with the SQL to 1e-9 on random traces.

Everything is vectorised over the samples of many traces at once (`batch_metrics`): the
traces are concatenated and each per-run sum is one `np.bincount` / `np.add.reduceat`.
The only sequential part is the heading runs' anchor (a run ends at the first sample that
turns more than the jitter from the run's *first* heading); as in the SQL, a window-style
pass settles almost every sample (a turn of more than 2 × jitter from the previous
candidate always starts a run; after a start, the next sample compares with it directly),
and a plain loop visits only the few samples left (`_heading_breaks`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from service.angles import turn_rad, wrap_rad
from service.measure.trace import Trace
from service.metric_catalogue import CATALOGUE, CCD_JITTER_DEG, HRL_JITTER_DEG

#: The numeric metric columns (service.metric_catalogue) that `trace_metrics` returns, in
#: catalogue order (`sl_from`, the one text column, comes from the caller's SL end points).
METRIC_KEYS = tuple(m.name for m in CATALOGUE if m.stored and m.sql_type != "text")
#: The integer columns (never undefined for a trace with samples); the others are floats
#: (NaN in `batch_metrics`, None in `trace_metrics`, where the SQL gives NULL).
INT_KEYS = frozenset(m.name for m in CATALOGUE if m.stored and m.sql_type == "bigint")

SlPoints = tuple[np.ndarray, np.ndarray] | None


def _heading_breaks(h: np.ndarray, first: np.ndarray, jitter: float) -> np.ndarray:
    """Which heading-run candidates start a run (concatenated runs, `first` marks each run's
    first candidate): a candidate starts a run when it turns more than `jitter` from the
    current run's first heading."""
    m = len(h)
    d1 = np.empty(m)
    d1[0] = 0.0
    d1[1:] = turn_rad(h[1:], h[:-1])
    # sure starts: the anchor is within the jitter of the previous candidate, so a turn of
    # more than twice the jitter from it turns more than the jitter from the anchor
    sure = first | (d1 > 2 * jitter)
    starts = np.flatnonzero(sure)
    group = np.cumsum(sure) - 1
    idx = np.arange(m)
    # after a start the anchor is the previous candidate: breaks while d1 > jitter, up to
    # the group's first candidate that does not turn (`quiet`); past it the anchor is older
    quiet_at = np.where(~sure & (d1 <= jitter), idx, m)
    first_quiet = np.minimum.reduceat(quiet_at, starts)
    brk: np.ndarray = idx < first_quiet[group]
    ends = np.append(starts[1:], m)
    tails = np.flatnonzero(first_quiet + 1 < ends)
    if len(tails):
        hl = h.tolist()
        for q, e in zip(first_quiet[tails].tolist(), ends[tails].tolist(), strict=True):
            _open_stretch(h, hl, q - 1, q + 1, e, jitter, brk)
    return brk


def _open_stretch(
    h: np.ndarray, hl: list[float], a: int, lo: int, hi: int, jitter: float, brk: np.ndarray
) -> None:
    """Mark the starts among candidates lo..hi-1 whose anchor is `a`: a short scalar probe
    after each anchor, then a vectorised search in growing blocks (long, slowly drifting runs)."""
    k = lo
    while k < hi:
        ha = hl[a]
        found = -1
        probe = min(k + 8, hi)
        while k < probe:
            if turn_rad(hl[k], ha) > jitter:
                found = k
                break
            k += 1
        block = 64
        while found < 0 and k < hi:
            e = min(k + block, hi)
            over = turn_rad(h[k:e], ha) > jitter
            i = int(over.argmax())
            if over[i]:
                found = k + i
            k, block = e, block * 2
        if found < 0:
            return
        brk[found] = True
        a, k = found, found + 1


def _libm_ties(h: np.ndarray, vxy: np.ndarray) -> np.ndarray:
    """`h` = np.arctan2 of `vxy`, with the near-ties of consecutive headings recomputed by the
    C library's atan2 (the server's): numpy's SIMD atan2 can differ from it in the last bit,
    and whether two headings of the same direction at different speeds are *equal* decides
    a heading run at jitter 0. Identical velocities give identical headings either way, so
    a repaired sample's stretch of identical velocities gets the same value."""
    if len(h) < 2:
        return h
    differ = (vxy[1:] != vxy[:-1]).any(axis=1)
    near = differ & (np.abs(h[1:] - h[:-1]) <= 1e-13)
    ks = np.flatnonzero(near)
    if len(ks) == 0:
        return h
    gid = np.concatenate([[0], np.cumsum(differ)])  # stretches of identical velocities
    fix = np.unique(np.concatenate([gid[ks], gid[ks + 1]]))
    first_of = np.flatnonzero(np.concatenate([[True], differ]))
    value = np.array([math.atan2(float(vxy[i, 1]), float(vxy[i, 0])) for i in first_of[fix]])
    h = h.copy()
    sel = np.isin(gid, fix)
    h[sel] = value[np.searchsorted(fix, gid[sel])]
    return h


def _group_sum(ids: np.ndarray, values: np.ndarray, n: int) -> np.ndarray:
    return np.bincount(ids, weights=values, minlength=n)


#: Samples per pass of `batch_metrics`: its arrays stay small enough for the cache and for
#: the allocator's heap (large arrays are mapped and faulted in afresh on every operation,
#: measured at 20x the cost of the arithmetic on this machine).
CHUNK_SAMPLES = 8192


def batch_metrics(
    traces: Sequence[Trace],
    *,
    sl_from: Sequence[SlPoints] | None = None,
    v_min: float | Sequence[float] | np.ndarray,
    ccd_jitter_deg: float = CCD_JITTER_DEG,
    hrl_jitter_deg: float = HRL_JITTER_DEG,
) -> dict[str, np.ndarray]:
    """The metrics of many traces at once, one array per key of `METRIC_KEYS` (one entry per
    trace, NaN where the SQL gives NULL). `v_min` in terrain units per second (one value, or
    one per trace: the caller converts m/s by the terrain's unit_m); `sl_from` per trace: the
    start and destination points of SL, or None for the first and last sample."""
    r = len(traces)
    vmin = np.broadcast_to(np.asarray(v_min, dtype=float), (r,))
    if sl_from is not None and len(sl_from) != r:
        raise ValueError("sl_from needs one entry per trace")
    parts: list[dict[str, np.ndarray]] = []
    i = 0
    while i < r or not parts:
        j, size = i, 0
        while j < r and (j == i or size + len(traces[j]) <= CHUNK_SAMPLES):
            size += len(traces[j])
            j += 1
        parts.append(
            _metrics_pass(
                traces[i:j],
                None if sl_from is None else sl_from[i:j],
                vmin[i:j],
                ccd_jitter_deg,
                hrl_jitter_deg,
            )
        )
        i = j
    if len(parts) == 1:
        return parts[0]
    return {k: np.concatenate([p[k] for p in parts]) for k in METRIC_KEYS}


def _metrics_pass(
    traces: Sequence[Trace],
    sl_from: Sequence[SlPoints] | None,
    vmin: np.ndarray,
    ccd_jitter_deg: float,
    hrl_jitter_deg: float,
) -> dict[str, np.ndarray]:
    """`batch_metrics` of a few traces in one pass over their concatenated samples."""
    r = len(traces)
    lens = np.array([len(tr) for tr in traces], dtype=np.int64)
    if r == 0:
        return {k: np.empty(0, dtype=np.int64 if k in INT_KEYS else float) for k in METRIC_KEYS}
    if (lens == 0).any():
        raise ValueError("a trace without samples has no metrics")
    starts = np.concatenate([[0], np.cumsum(lens)[:-1]])
    ends = starts + lens - 1
    t = np.concatenate([tr.t_ms for tr in traces]).astype(np.int64)
    xyz = np.concatenate([tr.xyz for tr in traces]).astype(float)
    v = np.concatenate([tr.v for tr in traces]).astype(float)
    n = len(t)
    rid = np.repeat(np.arange(r), lens)
    first = np.zeros(n, dtype=bool)
    first[starts] = True
    last = np.zeros(n, dtype=bool)
    last[ends] = True

    # per sample (iia_api.trace_steps_all)
    d = np.zeros((n, 3))
    d[1:] = xyz[1:] - xyz[:-1]
    d[first] = 0.0
    kept = first | (d != 0).any(axis=1)
    speed = np.sqrt(v[:, 0] * v[:, 0] + v[:, 1] * v[:, 1] + v[:, 2] * v[:, 2])
    fast = speed >= vmin[rid]
    moving = kept & fast
    step = np.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1] + d[:, 2] * d[:, 2])
    dt_next = np.zeros(n, dtype=np.int64)
    dt_next[:-1] = t[1:] - t[:-1]
    dt_next[last] = 0
    hv = np.arctan2(v[:, 1], v[:, 0])
    heading = hv
    if any(tr.yaw is not None for tr in traces):
        yaw = np.concatenate(
            [tr.yaw if tr.yaw is not None else np.full(len(tr), np.nan) for tr in traces]
        )
        heading = np.where(np.isnan(yaw), hv, np.radians(yaw * 45.0 / 8192.0))

    out: dict[str, np.ndarray] = {}
    out["n_observations"] = lens
    elapsed = np.maximum.reduceat(t, starts) - np.minimum.reduceat(t, starts)
    moving_ms = np.add.reduceat(np.where(fast, dt_next, 0), starts)
    out["elapsed_ms"], out["moving_ms"] = elapsed, moving_ms
    out["idle_ms"] = elapsed - moving_ms
    path = np.add.reduceat(step, starts)
    out["path_length"] = path

    # SL
    a = xyz[starts].copy()
    b = xyz[ends].copy()
    if sl_from is not None:
        for i, pts in enumerate(sl_from):
            if pts is not None:
                a[i], b[i] = pts[0], pts[1]
    sd = b - a
    sl = np.sqrt(sd[:, 0] ** 2 + sd[:, 1] ** 2 + sd[:, 2] ** 2)
    h_sl = np.arctan2(sd[:, 1], sd[:, 0])
    out["straight_line_distance"] = sl
    out["h_sl_deg"] = np.degrees(h_sl)
    with np.errstate(divide="ignore", invalid="ignore"):
        out["cd"] = np.where(sl != 0, path / np.where(sl != 0, sl, 1.0), np.nan)
        out["efficiency"] = np.where(path != 0, sl / np.where(path != 0, path, 1.0), np.nan)

    # moving samples: CCD, MCDD (step pairs), NRD
    im = np.flatnonzero(moving)
    rm = rid[im]
    nm = np.bincount(rm, minlength=r)
    out["n_moving"] = out["nrd_n"] = nm
    pm = xyz[im, :2]
    same1 = np.zeros(len(im), dtype=bool)
    same1[1:] = rm[1:] == rm[:-1]
    same2 = np.zeros(len(im), dtype=bool)
    same2[2:] = rm[2:] == rm[:-2]
    bdv = np.zeros((len(im), 2))
    bdv[1:] = pm[1:] - pm[:-1]
    adv = np.zeros((len(im), 2))
    adv[1:] = bdv[:-1]
    k2 = np.flatnonzero(same2)
    adx, ady, bdx, bdy = adv[k2, 0], adv[k2, 1], bdv[k2, 0], bdv[k2, 1]
    chd = np.arctan2(np.abs(adx * bdy - ady * bdx), adx * bdx + ady * bdy)
    blen = np.sqrt(bdx * bdx + bdy * bdy)
    r2 = rm[k2]
    cj = math.radians(ccd_jitter_deg)
    over = chd > cj
    out["ccd"] = _group_sum(r2[over], chd[over], r)
    ok = blen != 0
    ratio = np.where(over, chd, 0.0)[ok] / blen[ok]
    n_ratio = np.bincount(r2[ok], minlength=r)
    with np.errstate(divide="ignore", invalid="ignore"):
        out["mcdd"] = np.where(n_ratio > 0, _group_sum(r2[ok], ratio, r) / n_ratio * sl, np.nan)

    hm = heading[im]
    s1 = _group_sum(rm, np.sin(hm), r)
    c1 = _group_sum(rm, np.cos(hm), r)
    s2 = _group_sum(rm, np.sin(2 * hm), r)
    c2 = _group_sum(rm, np.cos(2 * hm), r)
    with np.errstate(divide="ignore", invalid="ignore"):
        has = nm > 0
        nmf = np.where(has, nm, 1).astype(float)
        mean = np.arctan2(s1, c1)
        rr = np.sqrt(s1**2 + c1**2) / nmf
        nan = np.full(r, np.nan)
        out["nrd_mean"] = np.where(has, np.degrees(wrap_rad(mean - h_sl)), nan)
        out["nrd_r"] = np.where(has, rr, nan)
        out["nrd_circular_variance"] = np.where(has, 1 - rr, nan)
        out["nrd_angular_deviation"] = np.where(has, np.sqrt(np.maximum(2 * (1 - rr), 0)), nan)
        out["nrd_skew"] = np.where(has, (s2 * np.cos(2 * mean) - c2 * np.sin(2 * mean)) / nmf, nan)
        out["nrd_kurtosis"] = np.where(
            has, (c2 * np.cos(2 * mean) + s2 * np.sin(2 * mean)) / nmf, nan
        )

    # heading runs over the moving samples by velocity heading
    hvm = _libm_ties(hv[im], v[im, :2])
    last_m = np.ones(len(im), dtype=bool)
    last_m[:-1] = rm[1:] != rm[:-1]
    prev_h = np.empty(len(im))
    prev_h[1:] = hvm[:-1]
    cand = ~same1 | last_m
    cand[1:] |= hvm[1:] != prev_h[1:]
    ic = np.flatnonzero(cand)
    rc, hc, tc = rm[ic], hvm[ic], t[im[ic]]
    xc, yc = pm[ic, 0], pm[ic, 1]
    first_c = np.ones(len(ic), dtype=bool)
    first_c[1:] = rc[1:] != rc[:-1]
    last_c = np.ones(len(ic), dtype=bool)
    last_c[:-1] = rc[1:] != rc[:-1]
    if len(ic):
        brk = _heading_breaks(hc, first_c, math.radians(hrl_jitter_deg))
    else:
        brk = np.zeros(0, dtype=bool)
    # a run goes from a start to the next start of the same trace, or to the trace's last
    # candidate when that is not itself a start (the open last run)
    bi = np.flatnonzero(brk)
    nxt = np.zeros(len(bi), dtype=np.int64)
    nxt[:-1] = bi[1:]
    same_next = np.zeros(len(bi), dtype=bool)
    same_next[:-1] = rc[bi[1:]] == rc[bi[:-1]]
    last_of = np.zeros(r, dtype=np.int64)
    last_of[rc[last_c]] = np.flatnonzero(last_c)
    end = np.where(same_next, nxt, last_of[rc[bi]])
    real = end != bi
    s0, e0 = bi[real], end[real]
    runs_s = np.sqrt((xc[e0] - xc[s0]) ** 2 + (yc[e0] - yc[s0]) ** 2)
    runs_dt = (tc[e0] - tc[s0]).astype(float)
    rr_id = rc[s0]
    n_runs = np.bincount(rr_id, minlength=r)
    sum_s = _group_sum(rr_id, runs_s, r)
    sum_dt = _group_sum(rr_id, runs_dt, r)
    with np.errstate(divide="ignore", invalid="ignore"):
        runs_f = np.where(n_runs > 0, n_runs, 1).astype(float)
        out["hrl"] = np.where(
            (n_runs > 0) & (path != 0),
            100 * (sum_s / runs_f) / np.where(path != 0, path, 1),
            np.nan,
        )
        out["fcd"] = np.where(n_runs > 0, sum_dt / runs_f, np.nan)
    out["heading_runs"] = n_runs
    return {k: out[k] for k in METRIC_KEYS}


def trace_metrics(
    trace: Trace,
    *,
    sl_from: SlPoints = None,
    v_min: float,
    ccd_jitter_deg: float = CCD_JITTER_DEG,
    hrl_jitter_deg: float = HRL_JITTER_DEG,
) -> dict[str, Any]:
    """The metrics of one trace, keyed like the columns of `iia.run_metric_store` (ints, floats,
    None where the SQL gives NULL). `v_min` in the trace's units per second; `sl_from` the
    SL start and destination points (the route configuration's), else first/last sample."""
    cols = batch_metrics(
        [trace],
        sl_from=[sl_from],
        v_min=v_min,
        ccd_jitter_deg=ccd_jitter_deg,
        hrl_jitter_deg=hrl_jitter_deg,
    )
    return row_of(cols, 0)


def row_of(cols: dict[str, np.ndarray], i: int) -> dict[str, Any]:
    """Entry `i` of `batch_metrics`' columns as a row of Python values (NaN → None)."""
    row: dict[str, Any] = {}
    for k in METRIC_KEYS:
        x = cols[k][i]
        if k in INT_KEYS:
            row[k] = int(x)
        else:
            row[k] = None if math.isnan(x) else float(x)
    return row
