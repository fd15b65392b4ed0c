"""Small geometric kernels shared by collision code (compiled with numba)."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["box_sdf", "cylinder_sdf", "point_segment_distance", "segment_segment_distance",
           "segment_segment_distance_xyz"]


@njit(cache=True)
def point_segment_distance(p, a, b):  # pragma: no cover - compiled
    abx, aby, abz = b[0] - a[0], b[1] - a[1], b[2] - a[2]
    apx, apy, apz = p[0] - a[0], p[1] - a[1], p[2] - a[2]
    den = abx * abx + aby * aby + abz * abz
    t = 0.0
    if den > 1e-18:
        t = (apx * abx + apy * aby + apz * abz) / den
        t = min(max(t, 0.0), 1.0)
    dx, dy, dz = apx - t * abx, apy - t * aby, apz - t * abz
    return math.sqrt(dx * dx + dy * dy + dz * dz)


@njit(cache=True, inline="always")
def segment_segment_distance_xyz(p1x, p1y, p1z, q1x, q1y, q1z, p2x, p2y, p2z, q2x, q2y, q2z):  # pragma: no cover
    """Closest distance between segments p1-q1 and p2-q2 given as coordinates (Ericson, Real-Time Collision
    Detection 5.1.9); scalars only, so compiled callers pay for no temporary arrays or views."""
    d1x, d1y, d1z = q1x - p1x, q1y - p1y, q1z - p1z
    d2x, d2y, d2z = q2x - p2x, q2y - p2y, q2z - p2z
    rx, ry, rz = p1x - p2x, p1y - p2y, p1z - p2z
    a = d1x * d1x + d1y * d1y + d1z * d1z
    e = d2x * d2x + d2y * d2y + d2z * d2z
    f = d2x * rx + d2y * ry + d2z * rz
    eps = 1e-18
    if a <= eps and e <= eps:
        s = 0.0
        t = 0.0
    elif a <= eps:
        s = 0.0
        t = min(max(f / e, 0.0), 1.0)
    else:
        c = d1x * rx + d1y * ry + d1z * rz
        if e <= eps:
            t = 0.0
            s = min(max(-c / a, 0.0), 1.0)
        else:
            b = d1x * d2x + d1y * d2y + d1z * d2z
            den = a * e - b * b
            s = min(max((b * f - c * e) / den, 0.0), 1.0) if den > eps else 0.0
            t = (b * s + f) / e
            if t < 0.0:
                t = 0.0
                s = min(max(-c / a, 0.0), 1.0)
            elif t > 1.0:
                t = 1.0
                s = min(max((b - c) / a, 0.0), 1.0)
    dx = rx + d1x * s - d2x * t
    dy = ry + d1y * s - d2y * t
    dz = rz + d1z * s - d2z * t
    return math.sqrt(dx * dx + dy * dy + dz * dz)


@njit(cache=True)
def segment_segment_distance(p1, q1, p2, q2):  # pragma: no cover - compiled
    """Closest distance between segments p1-q1 and p2-q2 (points as arrays of 3)."""
    return segment_segment_distance_xyz(p1[0], p1[1], p1[2], q1[0], q1[1], q1[2], p2[0], p2[1], p2[2], q2[0], q2[1],
                                        q2[2])


@njit(cache=True)
def box_sdf(x, y, z, hx, hy, hz):  # pragma: no cover - compiled
    """Signed distance of a point (in the box frame) to an axis-aligned box of half sizes h."""
    qx, qy, qz = abs(x) - hx, abs(y) - hy, abs(z) - hz
    ox, oy, oz = max(qx, 0.0), max(qy, 0.0), max(qz, 0.0)
    outside = math.sqrt(ox * ox + oy * oy + oz * oz)
    inside = min(max(qx, max(qy, qz)), 0.0)
    return outside + inside


@njit(cache=True)
def cylinder_sdf(x, y, z, radius, half_height):  # pragma: no cover - compiled
    """Signed distance to a cylinder along z, centred at the origin."""
    dr = math.sqrt(x * x + y * y) - radius
    dz = abs(z) - half_height
    ox, oz = max(dr, 0.0), max(dz, 0.0)
    return math.sqrt(ox * ox + oz * oz) + min(max(dr, dz), 0.0)


def _warmup() -> None:
    z = np.zeros(3)
    o = np.ones(3)
    segment_segment_distance(z, o, z, o)
    point_segment_distance(z, z, o)
