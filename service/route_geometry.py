"""Polyline geometry shared by the walkers: corner arcs, resampling, headings.

Positions are n × 3 arrays (x, y, z); headings and turns are taken in the x-y plane, lengths
in 3-D (the distance a walker covers), z interpolated along the way.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: Arc pieces per radian of turn when smoothing corners.
ARC_STEPS_PER_RAD = 12


def drop_repeats(p: np.ndarray) -> np.ndarray:
    """The polyline without consecutive duplicate points."""
    keep = np.ones(len(p), dtype=bool)
    keep[1:] = np.any(np.diff(p, axis=0) != 0, axis=1)
    return p[keep]


def smooth_corners(p: np.ndarray, radius: float) -> np.ndarray:
    """The polyline with each corner replaced by an arc of `radius` (x-y; z interpolated).

    The arc's tangent length r·tan(θ/2) is at most half of each leg, so consecutive arcs never
    cross; where that shortens it, the arc's radius is smaller than `radius`.
    """
    if radius <= 0 or len(p) < 3:
        return p
    out = [p[0]]
    for i in range(1, len(p) - 1):
        a, b, c = p[i - 1], p[i], p[i + 1]
        u, w = b[:2] - a[:2], c[:2] - b[:2]
        lu, lw = float(np.hypot(*u)), float(np.hypot(*w))
        if lu == 0 or lw == 0:
            continue
        turn = math.atan2(abs(u[0] * w[1] - u[1] * w[0]), float(u @ w))
        if turn < 1e-9:
            out.append(b)
            continue
        d = min(radius * math.tan(turn / 2), lu / 2, lw / 2)
        r = d / math.tan(turn / 2)
        p0 = b - (b - a) * (d / lu)
        p1 = b + (c - b) * (d / lw)
        left = 1.0 if u[0] * w[1] - u[1] * w[0] > 0 else -1.0
        nu = u / lu
        centre = p0[:2] + r * left * np.array([-nu[1], nu[0]])
        a0 = math.atan2(p0[1] - centre[1], p0[0] - centre[0])
        steps = max(2, math.ceil(turn * ARC_STEPS_PER_RAD))
        for k in range(steps + 1):
            f = k / steps
            ang = a0 + left * turn * f
            z = p0[2] + (p1[2] - p0[2]) * f
            out.append(np.array([centre[0] + r * math.cos(ang), centre[1] + r * math.sin(ang), z]))
    out.append(p[-1])
    return drop_repeats(np.asarray(out))


def cumulative_length(p: np.ndarray) -> np.ndarray:
    """Distance along the polyline at each of its points (3-D), starting at 0."""
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])


def at_distance(p: np.ndarray, cum: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Points at distances `s` along polyline `p` whose cumulative lengths are `cum`."""
    return np.column_stack([np.interp(s, cum, p[:, k]) for k in range(3)])


def segment_headings(p: np.ndarray) -> np.ndarray:
    """Unwrapped x-y headings (radians) of the polyline's segments."""
    d = np.diff(p, axis=0)
    return np.unwrap(np.arctan2(d[:, 1], d[:, 0]))


def point_tangents(p: np.ndarray) -> np.ndarray:
    """Unit x-y tangents at the points (central differences, one-sided at the ends)."""
    d = np.empty((len(p), 2))
    d[1:-1] = p[2:, :2] - p[:-2, :2]
    d[0] = p[1, :2] - p[0, :2]
    d[-1] = p[-1, :2] - p[-2, :2]
    n = np.hypot(d[:, 0], d[:, 1])
    n[n == 0] = 1.0
    return d / n[:, None]


def distance_to_polyline(q: np.ndarray, p: np.ndarray) -> np.ndarray:
    """x-y distance of each point of `q` to the polyline `p` (brute force, in chunks)."""
    a, b = p[:-1, :2], p[1:, :2]
    ab = b - a
    ll = np.maximum((ab**2).sum(axis=1), 1e-300)
    out = np.empty(len(q))
    for i in range(0, len(q), 2048):
        x = q[i : i + 2048, None, :2]
        f = np.clip(((x - a) * ab).sum(axis=2) / ll, 0.0, 1.0)
        near = a + f[..., None] * ab
        out[i : i + 2048] = np.sqrt(((x - near) ** 2).sum(axis=2)).min(axis=1)
    return out


@dataclass(frozen=True)
class Pieces:
    """A smooth (C1) path of straight and circular pieces, walked in order.

    Piece i starts at `start[i]` with heading `theta0[i]` and turns at curvature `k[i]`
    (1/m of x-y length, signed, 0 for straight) over x-y length `a[i]`, climbing `dz[i]`;
    `length[i]` is its 3-D length (constant slope).
    """

    start: np.ndarray
    theta0: np.ndarray
    k: np.ndarray
    a: np.ndarray
    dz: np.ndarray
    length: np.ndarray

    def at(self, i: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Positions, headings and horizontal shares (x-y / 3-D) at 3-D distance `w` into
        pieces `i`."""
        ell = np.maximum(self.length[i], 1e-300)
        f = np.where(self.length[i] > 0, w / ell, 0.0)
        u = f * self.a[i]
        th0, k = self.theta0[i], self.k[i]
        th = th0 + k * u
        curved = np.abs(k * self.a[i]) > 1e-7
        ks = np.where(curved, k, 1.0)
        dx = np.where(curved, (np.sin(th) - np.sin(th0)) / ks, u * np.cos(th0))
        dy = np.where(curved, (np.cos(th0) - np.cos(th)) / ks, u * np.sin(th0))
        pos = self.start[i] + np.column_stack([dx, dy, f * self.dz[i]])
        return pos, th, np.where(self.length[i] > 0, self.a[i] / ell, 1.0)


def fillet(p: np.ndarray) -> Pieces:
    """The polyline `p` with every vertex rounded by a circular arc tangent to both segments
    at half the shorter one's length (so the heading is continuous; the arc lies within
    d·tan(θ/4) of the vertex's segments for tangent length d and turn θ)."""
    seg = np.diff(p, axis=0)
    lxy = np.hypot(seg[:, 0], seg[:, 1])
    if np.any(lxy == 0):
        raise ValueError("fillet needs segments of positive x-y length")
    unit = seg[:, :2] / lxy[:, None]
    theta = np.unwrap(np.arctan2(seg[:, 1], seg[:, 0]))
    n = len(seg)
    d = np.minimum(lxy[:-1], lxy[1:]) / 2  # tangent lengths at vertices 1 … n-1
    turn = np.diff(theta)
    half = np.abs(turn) / 2
    with np.errstate(divide="ignore", invalid="ignore"):
        arc = np.where(half > 1e-9, d * 2 * half / np.tan(half), 2 * d)
        k = np.where(half > 1e-9, turn / arc, 0.0)
    slope = seg[:, 2] / lxy
    a_in = p[1:-1, :2] - d[:, None] * unit[:-1]
    z_in = p[1:-1, 2] - d * slope[:-1]
    z_out = p[1:-1, 2] + d * slope[1:]
    d_before = np.concatenate([[0.0], d])
    d_after = np.concatenate([d, [0.0]])
    straight = np.maximum(lxy - d_before - d_after, 0.0)
    s_start = np.vstack([p[:1, :2], p[1:-1, :2] + d[:, None] * unit[1:]])
    s_z = np.concatenate([p[:1, 2], z_out])
    m = 2 * n - 1
    start = np.empty((m, 3))
    start[0::2, :2], start[0::2, 2] = s_start, s_z
    start[1::2, :2], start[1::2, 2] = a_in, z_in
    theta0 = np.empty(m)
    theta0[0::2], theta0[1::2] = theta, theta[:-1]
    kk = np.zeros(m)
    kk[1::2] = k
    a = np.empty(m)
    a[0::2], a[1::2] = straight, arc
    dz = np.empty(m)
    dz[0::2], dz[1::2] = straight * slope, z_out - z_in
    return Pieces(start, theta0, kk, a, dz, np.hypot(a, dz))
