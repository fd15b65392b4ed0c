"""Collision checking of robot capsules against a scene, and self-collision.

Two checkers share one interface:

* the **fast** checker (:meth:`CollisionChecker.collides`, ``collides_batch``,
  ``clearance``) runs in compiled code: primitives use analytic signed distances,
  meshes and point clouds a signed-distance grid baked once in the obstacle's own
  frame. It is conservative: grid interpolation error is added as a margin, so it may
  report a collision a few millimetres early but never misses one that the grid sees.
  A yes/no question ("closer than m?") traces along each capsule near an obstacle
  (sphere tracing on the distance bound) and stops at the first answer.
* the **exact** checker (``exact_clearance``, ``exact_collides``) queries every
  obstacle's exact distance (open3d ``RaycastingScene`` for meshes) along each capsule
  axis and refines the minimum; it is for final verification.

Clearance is the smallest (distance to obstacle minus capsule radius) over the checked
capsules; negative means penetration.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
from numba import njit

from ..errors import CollisionError
from ..model.geometry import box_sdf, cylinder_sdf, segment_segment_distance, segment_segment_distance_xyz
from ..model.kinematics import _fk_into
from ..model.robot import Robot
from .obstacles import BoxObstacle, CylinderObstacle, Obstacle, SdfGrid, SphereObstacle

__all__ = ["CollisionChecker", "ObstacleSet"]

KIND_BOX, KIND_SPHERE, KIND_CYLINDER, KIND_GRID = 0, 1, 2, 3
# Samples along a capsule axis are at most this far apart (m) before refinement.
_SAMPLE_SPACING_M = 0.01
# Iterations of the ternary refinement around the closest sample.
_REFINE_ITERATIONS = 14
# Yes/no questions trace along a capsule in steps no shorter than this (m); nearer counts as a collision.
_MIN_TRACE_STEP_M = 0.0005
# Spacing of the exact checker's samples along a capsule axis (m).
_EXACT_SPACING_M = 0.002


@njit(cache=True)
def _sdf_local(kind, k, x, y, z, param, gidx, g_origin, g_cell, g_dims, g_off, g_data, g_band):  # pragma: no cover
    if kind == 0:
        return box_sdf(x, y, z, param[k, 0], param[k, 1], param[k, 2])
    if kind == 1:
        return math.sqrt(x * x + y * y + z * z) - param[k, 0]
    if kind == 2:
        return cylinder_sdf(x, y, z, param[k, 0], param[k, 1])
    g = gidx[k]
    h = g_cell[g]
    ux = (x - g_origin[g, 0]) / h
    uy = (y - g_origin[g, 1]) / h
    uz = (z - g_origin[g, 2]) / h
    nx, ny, nz = g_dims[g, 0], g_dims[g, 1], g_dims[g, 2]
    if ux < 0.0 or uy < 0.0 or uz < 0.0 or ux > nx - 1 or uy > ny - 1 or uz > nz - 1:
        # outside the grid: the object lies at least band_m inside the grid's box, so its distance is at least
        # the distance to that box plus the band (a lower bound; the grid itself is conservative the same way)
        dx = max(0.0, -ux, ux - (nx - 1)) * h
        dy = max(0.0, -uy, uy - (ny - 1)) * h
        dz = max(0.0, -uz, uz - (nz - 1)) * h
        return math.sqrt(dx * dx + dy * dy + dz * dz) + g_band[g]
    ix = min(int(ux), nx - 2)
    iy = min(int(uy), ny - 2)
    iz = min(int(uz), nz - 2)
    fx, fy, fz = ux - ix, uy - iy, uz - iz
    base = g_off[g]
    s_y = nz
    s_x = ny * nz
    i000 = base + ix * s_x + iy * s_y + iz
    c00 = g_data[i000] * (1 - fz) + g_data[i000 + 1] * fz
    c01 = g_data[i000 + s_y] * (1 - fz) + g_data[i000 + s_y + 1] * fz
    c10 = g_data[i000 + s_x] * (1 - fz) + g_data[i000 + s_x + 1] * fz
    c11 = g_data[i000 + s_x + s_y] * (1 - fz) + g_data[i000 + s_x + s_y + 1] * fz
    c0 = c00 * (1 - fy) + c01 * fy
    c1 = c10 * (1 - fy) + c11 * fy
    return c0 * (1 - fx) + c1 * fx


@njit(cache=True)
def _segment_obstacle_clearance(ax, ay, az, bx, by, bz, radius, k, kind, param, margin, gidx, g_origin, g_cell,
                                g_dims, g_off, g_data, g_band, stop_below):  # pragma: no cover
    """min over the segment of sdf - radius - margin (sampled, then refined near the minimum)."""
    dx, dy, dz = bx - ax, by - ay, bz - az
    length = math.sqrt(dx * dx + dy * dy + dz * dz)
    n = int(math.ceil(length / _SAMPLE_SPACING_M)) + 1
    best = 1e9
    best_t = 0.0
    for i in range(n):
        t = 0.0 if n == 1 else i / (n - 1)
        d = _sdf_local(kind, k, ax + t * dx, ay + t * dy, az + t * dz, param, gidx, g_origin, g_cell, g_dims, g_off,
                       g_data, g_band)
        if d < best:
            best = d
            best_t = t
    c = best - radius - margin
    if c < stop_below or n == 1:
        return c
    step = 1.0 / (n - 1)
    if c < 0.5 * length / (n - 1):  # within the Lipschitz band: refine
        lo = max(best_t - step, 0.0)
        hi = min(best_t + step, 1.0)
        for _ in range(_REFINE_ITERATIONS):
            m1 = lo + (hi - lo) / 3.0
            m2 = hi - (hi - lo) / 3.0
            d1 = _sdf_local(kind, k, ax + m1 * dx, ay + m1 * dy, az + m1 * dz, param, gidx, g_origin, g_cell, g_dims,
                            g_off, g_data, g_band)
            d2 = _sdf_local(kind, k, ax + m2 * dx, ay + m2 * dy, az + m2 * dz, param, gidx, g_origin, g_cell, g_dims,
                            g_off, g_data, g_band)
            if d1 < d2:
                hi = m2
                if d1 < best:
                    best = d1
            else:
                lo = m1
                if d2 < best:
                    best = d2
        c = best - radius - margin
    return c


@njit(cache=True)
def _segment_trace(ax, ay, az, bx, by, bz, radius, k, kind, param, margin, gidx, g_origin, g_cell, g_dims, g_off,
                   g_data, g_band, limit):  # pragma: no cover
    """Some point of the segment may have sdf - radius - margin below ``limit``: returns that clearance, or 1e9 when
    none has. Sphere tracing from a to b: a point whose clearance c exceeds the limit clears the next c - limit
    of the segment (the true distance is 1-Lipschitz and the margin covers the grid's error), so a free capsule
    takes a few distance queries; a step shorter than _MIN_TRACE_STEP_M counts as closer (conservative)."""
    dx, dy, dz = bx - ax, by - ay, bz - az
    length = math.sqrt(dx * dx + dy * dy + dz * dz)
    s = 0.0
    while True:
        u = s / length if length > 0.0 else 0.0
        c = _sdf_local(kind, k, ax + u * dx, ay + u * dy, az + u * dz, param, gidx, g_origin, g_cell, g_dims, g_off,
                       g_data, g_band) - radius - margin
        if c < limit:
            return c
        step = c - limit
        if s + step >= length:
            return 1e9
        if step < _MIN_TRACE_STEP_M:
            return limit - _MIN_TRACE_STEP_M
        s += step


@njit(cache=True)
def _clearance_of_poses(poses, cap_link, cap_a, cap_b, cap_r, env_caps, pair_mask, o_kind, o_inv, o_param, o_center,
                        o_radius, o_margin, gidx, g_origin, g_cell, g_dims, g_off, g_data, g_band, pairs,
                        stop_below):  # pragma: no cover
    """Smallest clearance of the posed capsules. With stop_below = -inf it is exact; otherwise the answer to
    "is it below stop_below?" is exact, and a value above stop_below is only known to be above it (it may be
    any lower bound of the clearance, or 1e9)."""
    best = 1e9
    yes_no = stop_below > -1e300
    nc = env_caps.shape[0]
    wa = np.empty((cap_link.shape[0], 3))
    wb = np.empty((cap_link.shape[0], 3))
    for c in range(cap_link.shape[0]):
        T = poses[cap_link[c]]
        for r in range(3):
            wa[c, r] = T[r, 0] * cap_a[c, 0] + T[r, 1] * cap_a[c, 1] + T[r, 2] * cap_a[c, 2] + T[r, 3]
            wb[c, r] = T[r, 0] * cap_b[c, 0] + T[r, 1] * cap_b[c, 1] + T[r, 2] * cap_b[c, 2] + T[r, 3]
    for ci in range(nc):
        c = env_caps[ci]
        for k in range(o_kind.shape[0]):
            if pair_mask[ci, k] == 0:
                continue
            # bounding-sphere rejection
            mx = 0.5 * (wa[c, 0] + wb[c, 0]) - o_center[k, 0]
            my = 0.5 * (wa[c, 1] + wb[c, 1]) - o_center[k, 1]
            mz = 0.5 * (wa[c, 2] + wb[c, 2]) - o_center[k, 2]
            hx = 0.5 * (wb[c, 0] - wa[c, 0])
            hy = 0.5 * (wb[c, 1] - wa[c, 1])
            hz = 0.5 * (wb[c, 2] - wa[c, 2])
            lower = math.sqrt(mx * mx + my * my + mz * mz) - math.sqrt(hx * hx + hy * hy + hz * hz) - o_radius[k]
            lower -= cap_r[c] + o_margin[k]
            # (a yes/no question needs no distance above stop_below: the bound answers it)
            if lower >= best or lower > 0.5 or (yes_no and lower > stop_below):
                if lower < best:
                    best = lower
                continue
            M = o_inv[k]
            ax = M[0, 0] * wa[c, 0] + M[0, 1] * wa[c, 1] + M[0, 2] * wa[c, 2] + M[0, 3]
            ay = M[1, 0] * wa[c, 0] + M[1, 1] * wa[c, 1] + M[1, 2] * wa[c, 2] + M[1, 3]
            az = M[2, 0] * wa[c, 0] + M[2, 1] * wa[c, 1] + M[2, 2] * wa[c, 2] + M[2, 3]
            bx = M[0, 0] * wb[c, 0] + M[0, 1] * wb[c, 1] + M[0, 2] * wb[c, 2] + M[0, 3]
            by = M[1, 0] * wb[c, 0] + M[1, 1] * wb[c, 1] + M[1, 2] * wb[c, 2] + M[1, 3]
            bz = M[2, 0] * wb[c, 0] + M[2, 1] * wb[c, 1] + M[2, 2] * wb[c, 2] + M[2, 3]
            if yes_no:
                # a yes/no question: one distance at the capsule's middle bounds the whole capsule (1-Lipschitz)
                mid = _sdf_local(o_kind[k], k, 0.5 * (ax + bx), 0.5 * (ay + by), 0.5 * (az + bz), o_param, gidx,
                                 g_origin, g_cell, g_dims, g_off, g_data, g_band)
                bound = mid - math.sqrt(hx * hx + hy * hy + hz * hz) - cap_r[c] - o_margin[k]
                if bound > stop_below:
                    if bound < best:
                        best = bound
                    continue
                d = _segment_trace(ax, ay, az, bx, by, bz, cap_r[c], k, o_kind[k], o_param, o_margin[k], gidx,
                                   g_origin, g_cell, g_dims, g_off, g_data, g_band, stop_below)
                if d < stop_below:
                    return d
                continue
            d = _segment_obstacle_clearance(ax, ay, az, bx, by, bz, cap_r[c], k, o_kind[k], o_param, o_margin[k],
                                            gidx, g_origin, g_cell, g_dims, g_off, g_data, g_band, stop_below)
            if d < best:
                best = d
            if best < stop_below:
                return best
    # bounding spheres first (most pairs are far apart): centres and radii once per capsule, squared distances per pair
    n_caps = cap_link.shape[0]
    cen = np.empty((n_caps, 3))
    reach_c = np.empty(n_caps)
    for c in range(n_caps):
        hx = wb[c, 0] - wa[c, 0]
        hy = wb[c, 1] - wa[c, 1]
        hz = wb[c, 2] - wa[c, 2]
        cen[c, 0] = 0.5 * (wa[c, 0] + wb[c, 0])
        cen[c, 1] = 0.5 * (wa[c, 1] + wb[c, 1])
        cen[c, 2] = 0.5 * (wa[c, 2] + wb[c, 2])
        reach_c[c] = 0.5 * math.sqrt(hx * hx + hy * hy + hz * hz) + cap_r[c]
    for p in range(pairs.shape[0]):
        i = pairs[p, 0]
        j = pairs[p, 1]
        dx = cen[i, 0] - cen[j, 0]
        dy = cen[i, 1] - cen[j, 1]
        dz = cen[i, 2] - cen[j, 2]
        reach = reach_c[i] + reach_c[j]
        # a yes/no question is decided by pairs closer than stop_below; the exact minimum needs those closer than best
        cut = min(best, stop_below) if yes_no else best
        lim = reach + cut
        d2 = dx * dx + dy * dy + dz * dz
        if lim <= 0.0 or d2 >= lim * lim:
            continue  # (a yes/no answer then says only "not below stop_below", as documented)
        # the capsules' boxes (each segment's axis-aligned box grown by its radius) bound them too: long capsules
        # side by side (a hanging forearm beside the torso) pass the spheres' test but not this one
        gap2 = 0.0
        for r in range(3):
            g = max(min(wa[j, r], wb[j, r]) - max(wa[i, r], wb[i, r]), min(wa[i, r], wb[i, r]) - max(wa[j, r], wb[j, r]))
            g -= cap_r[i] + cap_r[j]
            if g > 0.0:
                gap2 += g * g
        if cut >= 0.0 and gap2 >= cut * cut and gap2 > 0.0:
            continue
        d = segment_segment_distance_xyz(wa[i, 0], wa[i, 1], wa[i, 2], wb[i, 0], wb[i, 1], wb[i, 2], wa[j, 0],
                                         wa[j, 1], wa[j, 2], wb[j, 0], wb[j, 1], wb[j, 2]) - cap_r[i] - cap_r[j]
        if d < best:
            best = d
        if best < stop_below:
            return best
    return best


@njit(cache=True)
def _clearance_batch(Q, base, parent, jtype, qidx, origin, axis, n_links, cap_link, cap_a, cap_b, cap_r, env_caps,
                     pair_mask, o_kind, o_inv, o_param, o_center, o_radius, o_margin, gidx, g_origin, g_cell, g_dims, g_off,
                     g_data, g_band, pairs, stop_below, out):  # pragma: no cover
    poses = np.empty((n_links, 4, 4))
    for i in range(Q.shape[0]):
        _fk_into(Q[i], base, parent, jtype, qidx, origin, axis, poses)
        out[i] = _clearance_of_poses(poses, cap_link, cap_a, cap_b, cap_r, env_caps, pair_mask, o_kind, o_inv, o_param,
                                     o_center,
                                     o_radius, o_margin, gidx, g_origin, g_cell, g_dims, g_off, g_data, g_band, pairs,
                                     stop_below)


@njit(cache=True)
def _collisions_at_bases(q, bases, parent, jtype, qidx, origin, axis, n_links, cap_link, cap_a, cap_b, cap_r,
                         env_caps, pair_mask, o_kind, o_inv, o_param, o_center, o_radius, o_margin, gidx, g_origin,
                         g_cell, g_dims, g_off, g_data, g_band, pairs, margin, first_only, out):  # pragma: no cover
    """out[i]: configuration q comes closer than margin with the robot at base pose i (N, 4, 4). Returns the first
    such index (-1 if none); with first_only it stops there (later entries of out are left as they were)."""
    poses = np.empty((n_links, 4, 4))
    first = -1
    for i in range(bases.shape[0]):
        _fk_into(q, bases[i], parent, jtype, qidx, origin, axis, poses)
        c = _clearance_of_poses(poses, cap_link, cap_a, cap_b, cap_r, env_caps, pair_mask, o_kind, o_inv, o_param,
                                o_center, o_radius, o_margin, gidx, g_origin, g_cell, g_dims, g_off, g_data, g_band,
                                pairs, margin)
        out[i] = c < margin
        if out[i] and first < 0:
            first = i
            if first_only:
                return first
    return first


@njit(cache=True)
def _first_collisions_on_floor(q, xy, yaw, z, margins, starts, parent, jtype, qidx, origin, axis, n_links, cap_link,
                               cap_a, cap_b, cap_r, env_caps, pair_mask, o_kind, o_inv, o_param, o_center, o_radius,
                               o_margin, gidx, g_origin, g_cell, g_dims, g_off, g_data, g_band, pairs,
                               ):  # pragma: no cover
    """For each sweep j (the poses starts[j] to starts[j + 1]), the first i of it, counted from its start, at which
    configuration q comes closer than margins[i] with the root at (xy[i], z) turned by yaw[i] about z (-1: none).
    The link poses are computed once in the root's frame and moved per pose; a pose whose body (the capsules'
    reach from the root on the floor) is farther from every obstacle's bounding sphere than its margin is not
    checked further (without self-collision pairs)."""
    rel = np.empty((n_links, 4, 4))
    _fk_into(q, np.eye(4), parent, jtype, qidx, origin, axis, rel)
    bearing = np.zeros(n_links, dtype=np.bool_)
    reach = 0.0  # of the capsules from the root's vertical axis
    for c in range(cap_link.shape[0]):
        k = cap_link[c]
        bearing[k] = True
        for end in (cap_a[c], cap_b[c]):
            px = rel[k, 0, 0] * end[0] + rel[k, 0, 1] * end[1] + rel[k, 0, 2] * end[2] + rel[k, 0, 3]
            py = rel[k, 1, 0] * end[0] + rel[k, 1, 1] * end[1] + rel[k, 1, 2] * end[2] + rel[k, 1, 3]
            reach = max(reach, math.sqrt(px * px + py * py) + cap_r[c])
    links = np.nonzero(bearing)[0]
    poses = rel.copy()
    first = np.full(starts.shape[0] - 1, -1, dtype=np.int64)
    j = 0
    for i in range(xy.shape[0]):
        while i >= starts[j + 1]:  # (into the sweep that holds pose i)
            j += 1
        if first[j] >= 0:  # this sweep is decided
            continue
        far = pairs.shape[0] == 0  # (a self-collision does not depend on where the body stands)
        for k in range(o_center.shape[0] if far else 0):
            dx = xy[i, 0] - o_center[k, 0]
            dy = xy[i, 1] - o_center[k, 1]
            if math.sqrt(dx * dx + dy * dy) - o_radius[k] - o_margin[k] <= reach + margins[i]:
                far = False
                break
        if far:
            continue
        cy = math.cos(yaw[i])
        sy = math.sin(yaw[i])
        for k in links:
            for col in range(4):
                r0 = rel[k, 0, col]
                r1 = rel[k, 1, col]
                poses[k, 0, col] = cy * r0 - sy * r1
                poses[k, 1, col] = sy * r0 + cy * r1
                poses[k, 2, col] = rel[k, 2, col]
            poses[k, 0, 3] += xy[i, 0]
            poses[k, 1, 3] += xy[i, 1]
            poses[k, 2, 3] += z
        d = _clearance_of_poses(poses, cap_link, cap_a, cap_b, cap_r, env_caps, pair_mask, o_kind, o_inv, o_param,
                                o_center, o_radius, o_margin, gidx, g_origin, g_cell, g_dims, g_off, g_data, g_band,
                                pairs, margins[i])
        if d < margins[i]:
            first[j] = i - starts[j]
    return first


@njit(cache=True)
def _first_collision(Q, base, parent, jtype, qidx, origin, axis, n_links, cap_link, cap_a, cap_b, cap_r, env_caps,
                     pair_mask, o_kind, o_inv, o_param, o_center, o_radius, o_margin, gidx, g_origin, g_cell, g_dims,
                     g_off, g_data, g_band, pairs, margin):  # pragma: no cover
    poses = np.empty((n_links, 4, 4))
    for i in range(Q.shape[0]):
        _fk_into(Q[i], base, parent, jtype, qidx, origin, axis, poses)
        c = _clearance_of_poses(poses, cap_link, cap_a, cap_b, cap_r, env_caps, pair_mask, o_kind, o_inv, o_param,
                                o_center, o_radius, o_margin, gidx, g_origin, g_cell, g_dims, g_off, g_data, g_band,
                                pairs, margin)
        if c < margin:
            return i
    return -1


@dataclass(frozen=True)
class ObstacleSet:
    """Obstacles packed into flat arrays for the compiled checker (see :meth:`from_obstacles`)."""

    obstacles: tuple[Obstacle, ...]
    kind: np.ndarray
    world_to_local: np.ndarray
    param: np.ndarray
    center: np.ndarray
    radius: np.ndarray
    margin: np.ndarray
    grid_index: np.ndarray
    grid_origin: np.ndarray
    grid_cell: np.ndarray
    grid_dims: np.ndarray
    grid_offset: np.ndarray
    grid_data: np.ndarray
    grid_band: np.ndarray

    @staticmethod
    def from_obstacles(obstacles: Sequence[Obstacle], grids: dict[int, SdfGrid] | None = None) -> ObstacleSet:
        """Pack obstacles; meshes and clouds are baked to grids unless ``grids`` (by position) gives them."""
        grids = dict(grids or {})
        n = len(obstacles)
        kind = np.zeros(n, np.int64)
        inv = np.zeros((n, 4, 4))
        param = np.zeros((n, 3))
        center = np.zeros((n, 3))
        radius = np.zeros(n)
        margin = np.zeros(n)
        gidx = np.full(n, -1, np.int64)
        g_list: list[SdfGrid] = []
        for k, o in enumerate(obstacles):
            inv[k] = o.world_to_local
            center[k], radius[k] = o.bounding_sphere()
            if isinstance(o, BoxObstacle):
                kind[k], param[k] = KIND_BOX, 0.5 * o.size_m
            elif isinstance(o, SphereObstacle):
                kind[k], param[k, 0] = KIND_SPHERE, o.radius_m
            elif isinstance(o, CylinderObstacle):
                kind[k], param[k, :2] = KIND_CYLINDER, (o.radius_m, 0.5 * o.height_m)
            else:
                grid = grids.get(k) or o.bake()
                kind[k], gidx[k] = KIND_GRID, len(g_list)
                margin[k] = grid.error_bound_m
                g_list.append(grid)
        g_dims = np.array([g.values.shape for g in g_list], dtype=np.int64).reshape(-1, 3)
        sizes = [g.values.size for g in g_list]
        offsets = np.cumsum([0] + sizes[:-1]).astype(np.int64) if g_list else np.zeros(0, np.int64)
        data = np.concatenate([g.values.ravel() for g in g_list]) if g_list else np.zeros(1)
        return ObstacleSet(tuple(obstacles), kind, inv, param, center, radius, margin, gidx,
                           np.array([g.origin for g in g_list]).reshape(-1, 3), np.array([g.cell_m for g in g_list]),
                           g_dims, offsets, data, np.array([g.band_m for g in g_list]))


class CollisionChecker:
    """Checks a robot at a fixed base pose against obstacles (and itself).

    Args:
        robot: the robot.
        obstacles: the scene's obstacles (or a prepacked :class:`ObstacleSet`).
        base_pose: world pose of the robot's root link (4x4).
        links: names of the links whose capsules are checked against the obstacles
            (default: every link with a capsule).
        self_collision: also check non-adjacent capsule pairs of the robot.
    """

    def __init__(self, robot: Robot, obstacles: Sequence[Obstacle] | ObstacleSet, base_pose: np.ndarray | None = None,
                 links: Sequence[str] | None = None, self_collision: bool = True) -> None:
        self.robot = robot
        self.obstacle_set = obstacles if isinstance(obstacles, ObstacleSet) else ObstacleSet.from_obstacles(obstacles)
        self.base_pose = np.ascontiguousarray(np.eye(4) if base_pose is None else base_pose, dtype=np.float64)
        if self.base_pose.shape != (4, 4):
            raise CollisionError(f"base_pose must be a 4x4 transform, got shape {self.base_pose.shape}")
        caps = robot.capsules
        if links is None:
            env = np.arange(len(caps), dtype=np.int64)
        else:
            wanted = {robot.tree.link_index(n) for n in links}
            env = np.array([c for c in range(len(caps)) if int(caps.link[c]) in wanted], dtype=np.int64)
        self.env_capsules = env
        # pair_mask[c, k] == 0 exempts checked capsule c from obstacle k (contact with a target)
        self.pair_mask = np.ones((len(env), len(self.obstacle_set.obstacles)), dtype=np.uint8)
        self.self_collision = self_collision
        pairs = robot.self_collision_pairs if self_collision else np.zeros((0, 2), np.int64)
        if links is not None:  # only the pairs in which a checked capsule takes part
            pairs = pairs[np.isin(pairs, env).any(axis=1)]
        self._pairs = np.ascontiguousarray(pairs)

    def with_contact(self, links: Sequence[str], obstacles: Sequence[int]) -> CollisionChecker:
        """The same checker except that the capsules of ``links`` may touch the obstacles at ``obstacles``
        (indices into the obstacle list): the contact an action such as a press is for."""
        other = object.__new__(CollisionChecker)
        other.__dict__.update(self.__dict__)
        wanted = {self.robot.tree.link_index(n) for n in links}
        mask = self.pair_mask.copy()
        for ci, c in enumerate(self.env_capsules):
            if int(self.robot.capsules.link[c]) in wanted:
                mask[ci, list(obstacles)] = 0
        other.pair_mask = mask
        return other

    def with_clearance(self, clearance_m: float) -> CollisionChecker:
        """The same checker, with every obstacle grown by ``clearance_m``: a configuration collides when it comes
        closer than that (capsules exempted by :meth:`with_contact` stay exempt). Room for servo sag."""
        other = object.__new__(CollisionChecker)
        other.__dict__.update(self.__dict__)
        other.obstacle_set = replace(self.obstacle_set, margin=self.obstacle_set.margin + max(clearance_m, 0.0))
        return other

    def at(self, base_pose: np.ndarray) -> CollisionChecker:
        """The same checker with the robot placed elsewhere (obstacles are not re-baked)."""
        other = object.__new__(CollisionChecker)
        other.__dict__.update(self.__dict__)
        other.base_pose = np.ascontiguousarray(base_pose, dtype=np.float64)
        return other

    # -- fast, compiled ---------------------------------------------------------------------
    def _run(self, Q: np.ndarray, stop_below: float) -> np.ndarray:
        tree, caps, o = self.robot.tree, self.robot.capsules, self.obstacle_set
        Q = np.ascontiguousarray(np.atleast_2d(Q), dtype=np.float64)
        if Q.shape[1] != tree.n_q:
            raise CollisionError(f"configurations have {Q.shape[1]} values; the robot has {tree.n_q} joints")
        out = np.empty(Q.shape[0])
        _clearance_batch(Q, self.base_pose, tree.parent_link, tree.joint_type, tree.q_index, tree.origin, tree.axis,
                         tree.n_links, caps.link, caps.a_in_link, caps.b_in_link, caps.radius_m, self.env_capsules,
                         self.pair_mask, o.kind, o.world_to_local, o.param, o.center, o.radius, o.margin, o.grid_index,
                         o.grid_origin, o.grid_cell, o.grid_dims, o.grid_offset, o.grid_data, o.grid_band, self._pairs,
                         stop_below, out)
        return out

    def kernel_args(self, margin_m: float = 0.0) -> tuple:  # type: ignore[type-arg]
        """Everything the compiled kernels need, as one tuple (see planner.blend_search)."""
        tree, caps, o = self.robot.tree, self.robot.capsules, self.obstacle_set
        return (self.base_pose, tree.parent_link, tree.joint_type, tree.q_index, tree.origin, tree.axis, tree.n_links,
                caps.link, caps.a_in_link, caps.b_in_link, caps.radius_m, self.env_capsules, self.pair_mask, o.kind,
                o.world_to_local, o.param, o.center, o.radius, o.margin, o.grid_index, o.grid_origin, o.grid_cell,
                o.grid_dims, o.grid_offset, o.grid_data, o.grid_band, self._pairs, float(margin_m))

    def first_collision(self, Q: np.ndarray, margin_m: float = 0.0) -> int:
        """Index of the first configuration (in the given order) that collides, -1 when none does; stops there."""
        tree, caps, o = self.robot.tree, self.robot.capsules, self.obstacle_set
        Q = np.ascontiguousarray(np.atleast_2d(Q), dtype=np.float64)
        return int(_first_collision(Q, self.base_pose, tree.parent_link, tree.joint_type, tree.q_index, tree.origin,
                                    tree.axis, tree.n_links, caps.link, caps.a_in_link, caps.b_in_link, caps.radius_m,
                                    self.env_capsules, self.pair_mask, o.kind, o.world_to_local, o.param, o.center,
                                    o.radius, o.margin, o.grid_index, o.grid_origin, o.grid_cell, o.grid_dims,
                                    o.grid_offset, o.grid_data, o.grid_band, self._pairs, margin_m))

    def _at_bases(self, q: np.ndarray, base_poses: np.ndarray, margin_m: float, first_only: bool,
                  ) -> tuple[int, np.ndarray]:
        tree, caps, o = self.robot.tree, self.robot.capsules, self.obstacle_set
        q = np.ascontiguousarray(q, dtype=np.float64)
        B = np.ascontiguousarray(base_poses, dtype=np.float64).reshape(-1, 4, 4)
        out = np.zeros(len(B), dtype=np.bool_)
        first = _collisions_at_bases(q, B, tree.parent_link, tree.joint_type, tree.q_index, tree.origin, tree.axis,
                                     tree.n_links, caps.link, caps.a_in_link, caps.b_in_link, caps.radius_m,
                                     self.env_capsules, self.pair_mask, o.kind, o.world_to_local, o.param, o.center,
                                     o.radius, o.margin, o.grid_index, o.grid_origin, o.grid_cell, o.grid_dims,
                                     o.grid_offset, o.grid_data, o.grid_band, self._pairs, margin_m, first_only, out)
        return int(first), out

    def first_collision_at(self, q: np.ndarray, base_poses: np.ndarray, margin_m: float = 0.0) -> int:
        """Index of the first base pose (N, 4, 4) at which configuration ``q`` collides, -1 when none does
        (a body swept along a path, e.g. a walk's root poses); stops there."""
        return self._at_bases(q, base_poses, margin_m, True)[0]

    def first_collision_on_floor(self, q: np.ndarray, root_xy_m: np.ndarray, root_yaw_rad: np.ndarray,
                                 root_z_m: float, margins_m: np.ndarray | float = 0.0) -> int:
        """Index of the first root placement on the floor, at (root_xy_m[i] (N, 2), root_z_m) turned by
        root_yaw_rad[i] about the vertical, at which configuration ``q`` comes closer than its margin (one per
        placement, or one for all); -1 when none does. As :meth:`first_collision_at` with those base poses, for a
        body swept along a walk, without its forward kinematics per pose."""
        n = np.size(root_yaw_rad)
        return int(self.first_collisions_on_floor(q, root_xy_m, root_yaw_rad, root_z_m, margins_m,
                                                  np.array([0, n]))[0])

    def first_collisions_on_floor(self, q: np.ndarray, root_xy_m: np.ndarray, root_yaw_rad: np.ndarray,
                                  root_z_m: float, margins_m: np.ndarray | float, starts: np.ndarray) -> np.ndarray:
        """:meth:`first_collision_on_floor` for several sweeps at once: sweep j holds the placements starts[j] to
        starts[j + 1] - 1 (``starts`` ascending from 0 to N); (len(starts) - 1,) indices counted from each sweep's
        start, -1 where the sweep is free."""
        tree, caps, o = self.robot.tree, self.robot.capsules, self.obstacle_set
        xy = np.ascontiguousarray(root_xy_m, dtype=np.float64).reshape(-1, 2)
        yaw = np.ascontiguousarray(root_yaw_rad, dtype=np.float64).reshape(-1)
        margins = (np.full(len(yaw), float(margins_m)) if np.ndim(margins_m) == 0
                   else np.ascontiguousarray(margins_m, dtype=np.float64))
        if margins.shape != yaw.shape or xy.shape[0] != len(yaw):
            raise CollisionError(f"first_collision_on_floor: {xy.shape[0]} positions, {len(yaw)} headings and "
                                 f"{margins.size} margins; give one of each per placement")
        bounds = np.ascontiguousarray(starts, dtype=np.int64)
        b = bounds.tolist()  # (a handful: checked in Python, cheaper than numpy on so few)
        if bounds.ndim != 1 or len(b) < 2 or b[0] != 0 or b[-1] != len(yaw) or any(x > y for x, y in itertools.pairwise(b)):
            raise CollisionError(f"first_collisions_on_floor: starts must ascend from 0 to the {len(yaw)} "
                                 f"placements, got {b}")
        return _first_collisions_on_floor(np.ascontiguousarray(q, dtype=np.float64), xy, yaw, float(root_z_m),
                                          margins, bounds, tree.parent_link, tree.joint_type, tree.q_index,
                                          tree.origin, tree.axis, tree.n_links, caps.link, caps.a_in_link,
                                          caps.b_in_link, caps.radius_m, self.env_capsules, self.pair_mask, o.kind,
                                          o.world_to_local, o.param, o.center, o.radius, o.margin, o.grid_index,
                                          o.grid_origin, o.grid_cell, o.grid_dims, o.grid_offset, o.grid_data,
                                          o.grid_band, self._pairs)

    def collides_at_each(self, q: np.ndarray, base_poses: np.ndarray, margin_m: float = 0.0) -> np.ndarray:
        """Boolean (N,): configuration ``q`` collides with the robot at each base pose (N, 4, 4)."""
        return self._at_bases(q, base_poses, margin_m, False)[1]

    def collides(self, q: np.ndarray, margin_m: float = 0.0) -> bool:
        """True when configuration ``q`` comes closer than ``margin_m`` to an obstacle or itself (fast checker)."""
        return bool(self._run(q, margin_m)[0] < margin_m)

    def collides_batch(self, Q: np.ndarray, margin_m: float = 0.0) -> np.ndarray:
        """Boolean (N,) for configurations (N, n_q)."""
        return self._run(Q, margin_m) < margin_m

    def clearance(self, Q: np.ndarray) -> np.ndarray:
        """Smallest clearance (m) per configuration; negative when colliding (fast checker)."""
        return self._run(Q, -math.inf)

    # -- exact -----------------------------------------------------------------------
    def exact_clearance(self, Q: np.ndarray) -> np.ndarray:
        """Smallest clearance per configuration from exact distance queries."""
        Q = np.atleast_2d(np.asarray(Q, dtype=float))
        tree, caps = self.robot.tree, self.robot.capsules
        poses = tree.fk_batch(Q, self.base_pose)
        a, b = caps.world_segments(poses)  # (N, C, 3)
        n = Q.shape[0]
        best = np.full(n, np.inf)
        env = self.env_capsules
        if env.size and self.obstacle_set.obstacles:
            ea, eb, er = a[:, env], b[:, env], caps.radius_m[env]
            length = np.linalg.norm(eb - ea, axis=-1).max()
            s = max(int(math.ceil(length / _EXACT_SPACING_M)) + 1, 2)
            t = np.linspace(0.0, 1.0, s)
            pts = ea[:, :, None, :] + t[None, None, :, None] * (eb - ea)[:, :, None, :]  # (N, E, S, 3)
            for k, obstacle in enumerate(self.obstacle_set.obstacles):
                d = obstacle.signed_distance(pts.reshape(-1, 3)).reshape(pts.shape[:3])
                d = np.where(self.pair_mask[None, :, k, None] == 0, np.inf, d)
                i_best = d.argmin(axis=2)
                lo = np.clip(t[np.maximum(i_best - 1, 0)], 0.0, 1.0)
                hi = np.clip(t[np.minimum(i_best + 1, s - 1)], 0.0, 1.0)
                dmin = d.min(axis=2)
                for _ in range(_REFINE_ITERATIONS):
                    m1, m2 = lo + (hi - lo) / 3.0, hi - (hi - lo) / 3.0
                    p1 = ea + m1[..., None] * (eb - ea)
                    p2 = ea + m2[..., None] * (eb - ea)
                    d1 = obstacle.signed_distance(p1.reshape(-1, 3)).reshape(m1.shape)
                    d2 = obstacle.signed_distance(p2.reshape(-1, 3)).reshape(m2.shape)
                    left = d1 < d2
                    hi = np.where(left, m2, hi)
                    lo = np.where(left, lo, m1)
                    dmin = np.minimum(dmin, np.minimum(d1, d2))
                best = np.minimum(best, (dmin - er[None, :]).min(axis=1))
        for i, j in self._pairs:
            for k in range(n):
                d = segment_segment_distance(a[k, i], b[k, i], a[k, j], b[k, j]) - caps.radius_m[i] - caps.radius_m[j]
                best[k] = min(best[k], d)
        return best

    def exact_collides(self, Q: np.ndarray) -> np.ndarray:
        return self.exact_clearance(Q) < 0.0
