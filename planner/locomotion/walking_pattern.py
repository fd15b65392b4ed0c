"""Walking pattern: footsteps -> ZMP reference -> CoM (preview control) -> feet and pelvis -> leg joints.

Timeline: the first two footsteps are the initial stance; step k >= 2 lands at its time
t_k. In the period before it lands, a double-support phase (the gait's
``double_support_ratio`` of the period) moves the ZMP reference from the previous stance
foot to the new one, then the foot of step k swings from its previous footstep (step k-2)
to its new one, lifting by ``foot_lift_m``. The pelvis follows the CoM (its offset from the
root held constant) at a constant height ``pelvis_drop_m`` below standing, so the knees
stay bent, heading midway between the feet. Legs come from the analytic IK; arms and head
are held (the arms swing with the steps when given a cycle). The timing is the
:class:`Gait`'s; :mod:`planner.locomotion.gait` chooses one the joints can follow.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import PlannerError
from ..model.robot import Robot
from ..model.transforms import planar_poses
from .footsteps import Footstep
from .leg_ik import leg_geometry, solve_leg_batch
from .zmp import DEFAULT_PREVIEW_S, PreviewController

__all__ = ["WalkingPattern", "Gait", "generate_walk", "sole_rectangle", "zmp_support_margins", "load_shares", "DT_S"]

DT_S = 0.01


@dataclass(frozen=True)
class Gait:
    """How the robot walks: the step period and its double-support share, the swing foot's lift, how far the
    pelvis walks below its standing height (bent knees: lower joint speeds, see DESIGN 6c), and the holds
    before the first step and after the last (the ZMP moving onto and off the feet)."""

    period_s: float
    double_support_ratio: float
    foot_lift_m: float
    pelvis_drop_m: float = 0.02
    hold_start_s: float = 0.6
    hold_end_s: float = 1.0

    @staticmethod
    def of(robot: Robot) -> Gait:
        """The robot file's own timing (``[robot.steps]``)."""
        if robot.steps is None:
            raise PlannerError(f"robot {robot.name!r} has no [robot.steps] to walk with")
        lim = robot.steps
        return Gait(lim.period_s, lim.double_support_ratio, lim.foot_lift_m)

    def swing_s(self) -> float:
        return self.period_s * (1.0 - self.double_support_ratio)


@dataclass(frozen=True)
class WalkingPattern:
    t_s: np.ndarray  # (N,)
    q: np.ndarray  # (N, n_q) the whole body
    com_xy_m: np.ndarray  # (N, 2)
    zmp_xy_m: np.ndarray  # (N, 2) of the cart-table model
    zmp_ref_xy_m: np.ndarray  # (N, 2)
    support: np.ndarray  # (N, 2) bool: left, right foot on the floor
    feet_in_world: np.ndarray  # (N, 2, 4): x, y, z, yaw of the left and right soles
    root_in_world: np.ndarray  # (N, 4, 4)
    landings: tuple[tuple[int, int], ...]  # (footstep index, sample index at which it is down)
    ik_unreachable: int  # samples where a leg had to stretch beyond reach
    limit_violations: int  # samples with a joint outside the robot's joint limits
    gait: Gait | None = None  # the timing it was made with


def sole_rectangle(robot: Robot, leg_name: str) -> tuple[np.ndarray, np.ndarray]:
    """The foot's support rectangle in the sole frame: centre (2,) and half sizes (2,), from the foot's collision box
    or mesh bounds (the link carrying the sole, or its parent), as seen from above."""
    leg = robot.legs[leg_name]
    tree = robot.tree
    poses = tree.fk(np.zeros(tree.n_q))
    sole_pose = poses[leg.sole_link]
    candidates = [leg.sole_link, tree.parent_of_link(leg.sole_link)]
    links = {link.name: link for link in robot.model.links}
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float)
    for li in candidates:
        link = links.get(tree.link_names[li])
        for shape in link.collisions if link else ():
            if shape.kind == "box":
                lo, hi = -0.5 * np.array(shape.size_m), 0.5 * np.array(shape.size_m)
            elif shape.kind == "mesh" and robot.mesh_bounds and shape.mesh_path in robot.mesh_bounds:
                b = robot.mesh_bounds[shape.mesh_path]
                lo, hi = b[0] * np.array(shape.size_m), b[1] * np.array(shape.size_m)
            else:
                continue
            corners = 0.5 * (lo + hi) + signs * 0.5 * (hi - lo)
            in_link = corners @ shape.origin_in_link[:3, :3].T + shape.origin_in_link[:3, 3]
            world = in_link @ poses[li][:3, :3].T + poses[li][:3, 3]
            in_sole = (world - sole_pose[:3, 3]) @ sole_pose[:3, :3]
            a, b2 = in_sole[:, :2].min(axis=0), in_sole[:, :2].max(axis=0)
            return 0.5 * (a + b2), 0.5 * (b2 - a)
    raise PlannerError(f"leg {leg_name!r}: no box or mesh collision on the sole link or its parent to take the foot's "
                       "size from")


def zmp_support_margins(zmp_xy: np.ndarray, feet: np.ndarray, support: np.ndarray,
                        rects: list[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
    """Per sample, the signed distance (m) of the ZMP inside the support polygon (convex hull of the feet down);
    negative outside."""
    from scipy.spatial import ConvexHull

    out = np.empty(len(zmp_xy))
    cache: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}
    for k in range(len(zmp_xy)):
        corners = []
        for side in range(2):
            if not support[k, side]:
                continue
            c, h = rects[side]
            x, y, _, yaw = feet[k, side]
            cy, sy = math.cos(yaw), math.sin(yaw)
            for dx, dy in ((h[0], h[1]), (h[0], -h[1]), (-h[0], -h[1]), (-h[0], h[1])):
                px, py = c[0] + dx, c[1] + dy
                corners.append((x + cy * px - sy * py, y + sy * px + cy * py))
        pts = np.round(np.array(corners), 9)
        key = pts.tobytes()
        if key not in cache:
            hull = ConvexHull(pts)
            cache[key] = (hull.equations[:, :2], hull.equations[:, 2])
        normals, offsets = cache[key]
        out[k] = float(-(normals @ zmp_xy[k] + offsets).max())
    return out


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def generate_walk(robot: Robot, steps: list[Footstep], q_upper: np.ndarray | None = None,
                  preview_s: float = DEFAULT_PREVIEW_S, dt_s: float = DT_S,
                  arm_cycle: np.ndarray | None = None, gait: Gait | None = None) -> WalkingPattern:
    """The whole-body joint trajectory of walking over ``steps`` (the first two: the initial stance) with ``gait``
    (default: the robot file's timing, :meth:`Gait.of`).

    ``arm_cycle`` (P, n_q): one gait cycle of arm postures from a walking clip (phase 0 at the start of a step of
    the first stepping foot, two steps per cycle); its deviation from its mean swings the arms in phase with the
    steps, faded in over the first step and out over the last one, so the walk starts and ends in ``q_upper``.
    """
    if robot.steps is None or len(robot.legs) != 2:
        raise PlannerError(f"robot {robot.name!r} has no legs and step limits to walk with")
    if len(steps) < 3 or {steps[0].side, steps[1].side} != {"left", "right"}:
        raise PlannerError("a walk needs the initial stance (a left and a right footstep) and at least one step")
    timing = gait or Gait.of(robot)
    period, ds = timing.period_s, timing.double_support_ratio * timing.period_s
    q0 = robot.home() if q_upper is None else np.asarray(q_upper, dtype=float)
    legs = {name: leg_geometry(robot, name) for name in ("left", "right")}
    side_index = {"left": 0, "right": 1}
    t0 = steps[1].t_s
    t_first = t0 + timing.hold_start_s
    # landing times: step k (k >= 2) lands at t_first + (k - 1) * period
    land_t = [t0, t0] + [t_first + (k - 1) * period for k in range(2, len(steps))]
    t_end = land_t[-1] + ds + timing.hold_end_s
    t = np.arange(0.0, t_end - t0 + 1e-9, dt_s) + t0
    N = len(t)
    feet = np.zeros((N, 2, 4))
    support = np.ones((N, 2), dtype=bool)
    ref = np.zeros((N, 2))
    # feet and ZMP reference, phase by phase
    for k in range(N):
        tk = t[k]
        # the step being taken: the first k >= 2 with tk < land_t[k]
        j = next((i for i in range(2, len(steps)) if tk < land_t[i]), None)
        if j is None:  # after the last landing: feet where they are, ZMP moves to their midpoint
            a, b = steps[-1], steps[-2]
            pos = {a.side: a, b.side: b}
            u = min(max((tk - land_t[-1]) / ds, 0.0), 1.0) if ds > 0 else 1.0
            mid = 0.5 * (a.xy + b.xy)
            u = u * u * (3 - 2 * u)
            ref[k] = (1 - u) * b.xy + u * mid  # from the last stance foot to between the feet
            for s, fs in pos.items():
                feet[k, side_index[s]] = (fs.x_m, fs.y_m, 0.0, fs.yaw_rad)
            continue
        swing, stance = steps[j], steps[j - 1]
        prev_swing = steps[j - 2]
        # (from the previous landing, never below 0: land_t[j] - period and land_t[j - 1] may differ by a rounding)
        phase_t = max(tk - (land_t[j] - period), 0.0)
        stance_from = 0.5 * (steps[0].xy + steps[1].xy) if j == 2 else prev_swing.xy
        if j == 2 and tk < land_t[j] - period:  # the initial hold
            ref[k] = 0.5 * (steps[0].xy + steps[1].xy)
            fs_ = {steps[0].side: steps[0], steps[1].side: steps[1]}
            for s, fs in fs_.items():
                feet[k, side_index[s]] = (fs.x_m, fs.y_m, 0.0, fs.yaw_rad)
            continue
        if phase_t < ds:
            u = phase_t / ds
            u = u * u * (3 - 2 * u)
            ref[k] = (1 - u) * stance_from + u * stance.xy
            feet[k, side_index[swing.side]] = (prev_swing.x_m, prev_swing.y_m, 0.0, prev_swing.yaw_rad)
        else:
            ref[k] = stance.xy
            u = (phase_t - ds) / (period - ds)
            # minimum-jerk along the floor and a lift with zero velocity and acceleration at lift-off and touch-down
            s = u * u * u * (10 - 15 * u + 6 * u * u)
            yaw = prev_swing.yaw_rad + _wrap(swing.yaw_rad - prev_swing.yaw_rad) * s
            z = timing.foot_lift_m * 64.0 * (u * (1 - u)) ** 3
            feet[k, side_index[swing.side]] = (prev_swing.x_m + (swing.x_m - prev_swing.x_m) * s,
                                               prev_swing.y_m + (swing.y_m - prev_swing.y_m) * s, z, yaw)
            support[k, side_index[swing.side]] = False
        feet[k, side_index[stance.side]] = (stance.x_m, stance.y_m, 0.0, stance.yaw_rad)
    # the soles' support rectangle is offset from the sole point: the ZMP reference goes to the rectangle's centre
    rects = [sole_rectangle(robot, "left"), sole_rectangle(robot, "right")]
    base_root = robot.base_pose()
    com_in_root = (np.linalg.inv(base_root) @ np.append(robot.center_of_mass(q0, base_root), 1.0))[:3]
    z_c = float(robot.base_height_m - timing.pelvis_drop_m + com_in_root[2])
    ctrl = PreviewController.design(dt_s, z_c, preview_s)
    # the heading midway between the feet: the pelvis turns with it, and the ZMP reference is shifted by it toward
    # the support rectangles' centres
    yaw = np.arctan2(np.sin(feet[:, :, 3]).mean(1), np.cos(feet[:, :, 3]).mean(1))
    c, s = np.cos(yaw), np.sin(yaw)
    off = 0.5 * (rects[0][0] + rects[1][0])
    ref_c = ref + np.stack([c * off[0] - s * off[1], s * off[0] + c * off[1]], axis=1)
    com, zmp = ctrl.track(ref_c)
    # pelvis and legs
    q = np.tile(q0, (N, 1))
    if arm_cycle is not None and len(arm_cycle) > 1:
        arm_cols = sorted({j for arm in robot.arms.values() for j in arm.q_indices})
        cycle = np.asarray(arm_cycle, dtype=float)[:, arm_cols]
        cycle = cycle - cycle.mean(axis=0)
        t_step0 = t_first - period  # the first step's period starts here
        t_last = land_t[-1]
        phase = np.clip((t - t_step0) / (2 * period), 0.0, None) % 1.0
        at = phase * len(cycle)
        i0 = np.floor(at).astype(int) % len(cycle)
        f = (at - np.floor(at))[:, None]
        offset = cycle[i0] * (1 - f) + cycle[(i0 + 1) % len(cycle)] * f
        ramp_in = np.clip((t - t_step0) / period, 0.0, 1.0)
        ramp_out = np.clip((t_last - t) / period, 0.0, 1.0)
        w = ramp_in * ramp_out
        w = w * w * (3 - 2 * w)
        q[:, arm_cols] = np.clip(q[:, arm_cols] + w[:, None] * offset, robot.tree.lower[arm_cols],
                                 robot.tree.upper[arm_cols])  # the swing's shape stays inside the arms' limits
    unreachable = 0
    roots = planar_poses(com[:, 0] - (c * com_in_root[0] - s * com_in_root[1]),
                         com[:, 1] - (s * com_in_root[0] + c * com_in_root[1]), robot.base_height_m - timing.pelvis_drop_m,
                         yaw)
    for name, g in legs.items():
        f = feet[:, side_index[name]]
        qs, ok = solve_leg_batch(g, roots, planar_poses(f[:, 0], f[:, 1], f[:, 2], f[:, 3]))
        unreachable += int((~ok).sum())
        q[:, list(g.q_indices)] = qs
    landings = tuple((i, int(np.searchsorted(t, land_t[i] - 1e-9))) for i in range(2, len(steps)))
    outside = int(((q < robot.tree.lower - 1e-9) | (q > robot.tree.upper + 1e-9)).any(axis=1).sum())
    return WalkingPattern(t - t0, q, com, zmp, ref_c, support, feet, roots, landings, unreachable, outside, timing)


def load_shares(walk: WalkingPattern) -> np.ndarray:
    """(N, 2) the share of the weight on the left and the right foot: all on the foot that is down in single
    support; in double support, by where the ZMP lies between the two soles."""
    left, right = walk.feet_in_world[:, 0, :2], walk.feet_in_world[:, 1, :2]
    d = left - right
    u = np.clip(np.einsum("ni,ni->n", walk.zmp_xy_m - right, d) / np.maximum(np.einsum("ni,ni->n", d, d), 1e-12),
                0.0, 1.0)
    share = np.stack([u, 1.0 - u], axis=1)
    single_left = walk.support[:, 0] & ~walk.support[:, 1]
    single_right = walk.support[:, 1] & ~walk.support[:, 0]
    share[single_left] = (1.0, 0.0)
    share[single_right] = (0.0, 1.0)
    return share
