"""Procedural walking clips for the locomotion planner, written as BVH (CMU joint names).

Each clip follows a root path of constant curvature (straight or a turn of a given
radius) at a speed profile (steady, a start from rest or a stop), with footsteps
alternating along it: a foot is planted for its stance, then swings to its next
landing along a raised minimum-jerk arc. The legs are solved analytically (knee
forward), the pelvis bobs and sways with the steps, and the arms swing against the
legs. Deterministic under its seed.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from retarget.bvh import BvhMotion, matrices_to_euler, write_bvh

from .examples import BODY_TO_BVH, FPS, _bone_rotation, _min_jerk, skeleton

__all__ = ["WalkSpec", "walking_specs", "generate_walk", "write_walking_clips"]

THIGH_M, SHIN_M = 0.42, 0.42  # the skeleton's UpLeg -> Leg -> Foot offsets
HIP_HALF_WIDTH_M, HIP_DROP_M = 0.09, 0.05
ANKLE_HEIGHT_M = 0.07  # ankle above the floor with the foot flat
FOOT_LIFT_M = 0.07
DOUBLE_SUPPORT_SHARE = 0.2
BOB_M, SWAY_M = 0.012, 0.02
ARM_SWING_RAD = 0.25
WALK_HIP_HEIGHT_M = 0.915  # slightly crouched so the knee never locks
STANCE_STAGGER_M = 0.04  # standing feet are not exactly side by side (keeps the crossing test unambiguous)
PIVOT_RADIUS_M, PIVOT_SPEED_M_S, PIVOT_STEP_LENGTH_M = 0.2, 0.25, 0.28  # a turn on the spot: 0.7 rad per stride
# side-steps: the leading foot steps out this far, at this sideways speed, each landing this far ahead of the other
# foot, after and before standing this long
SIDE_STEP_M, SIDE_SPEED_M_S, SIDE_ADVANCE_M, SIDE_STAND_S = 0.25, 0.3, 0.03, 0.3


@dataclass(frozen=True)
class WalkSpec:
    name: str
    speed_m_s: float
    radius_m: float  # signed: > 0 turns left, 0 means straight
    duration_s: float
    profile: str  # "steady", "start" or "stop"
    step_length_m: float  # a stride's length (sideways: how far the leading foot steps out)
    sideways: float = 0.0  # +1 side-steps to the left, -1 to the right (speed is then the body's, sideways)


def walking_specs(seed: int = 2011) -> list[WalkSpec]:
    """Straight walks at three speeds, left and right turns of three radii, starts and stops, turns on the spot
    and side-steps either way."""
    rng = np.random.default_rng([seed, 99])
    out = []
    for v in (0.8, 1.1, 1.4):
        out.append(WalkSpec(f"walk_straight_{v:.1f}", v, 0.0, 3.0, "steady", 0.45 * v + 0.2))
    for r in (1.0, 2.0, 4.0):
        for side, sgn in (("left", 1.0), ("right", -1.0)):
            v = 0.9 + rng.uniform(-0.1, 0.1)
            out.append(WalkSpec(f"walk_turn_{side}_r{r:.0f}", v, sgn * r, 3.0, "steady", 0.45 * v + 0.2))
    out.append(WalkSpec("walk_start", 1.0, 0.0, 3.0, "start", 0.65))
    out.append(WalkSpec("walk_stop", 1.0, 0.0, 3.0, "stop", 0.65))
    # turning on the spot: short steps around a tight circle (the feet still pass each other, so the foot-crossing
    # segmentation cuts them into steps like any walk), about 40 degrees a step
    for side, sgn in (("left", 1.0), ("right", -1.0)):
        out.append(WalkSpec(f"walk_pivot_{side}", PIVOT_SPEED_M_S, sgn * PIVOT_RADIUS_M, 3.0, "steady",
                            PIVOT_STEP_LENGTH_M))
    # side-steps either way: the same four steps from standing to standing
    for side, sgn in (("left", 1.0), ("right", -1.0)):
        out.append(WalkSpec(f"walk_side_{side}", SIDE_SPEED_M_S, 0.0, 4 * SIDE_STEP_M / SIDE_SPEED_M_S, "steady",
                            SIDE_STEP_M, sgn))
    return out


def _speed(spec: WalkSpec, t: np.ndarray) -> np.ndarray:
    ramp = 1.2
    if spec.profile == "start":
        return spec.speed_m_s * _min_jerk(t / ramp)
    if spec.profile == "stop":
        return spec.speed_m_s * (1 - _min_jerk((t - (spec.duration_s - ramp)) / ramp))
    return np.full_like(t, spec.speed_m_s)


def _leg(hip: np.ndarray, ankle: np.ndarray, forward: np.ndarray) -> np.ndarray:
    """Knee position of a two-link leg with the knee toward ``forward`` (all (N, 3), body-world frame)."""
    d = ankle - hip
    D = np.minimum(np.linalg.norm(d, axis=-1, keepdims=True), 0.995 * (THIGH_M + SHIN_M))
    a = d / np.linalg.norm(d, axis=-1, keepdims=True)
    cos_al = (THIGH_M**2 + D**2 - SHIN_M**2) / (2 * THIGH_M * D)
    sin_al = np.sqrt(np.clip(1 - cos_al**2, 0.0, 1.0))
    perp = forward - np.sum(forward * a, axis=-1, keepdims=True) * a
    perp /= np.linalg.norm(perp, axis=-1, keepdims=True)
    return hip + a * THIGH_M * cos_al + perp * THIGH_M * sin_al


def _forward_path(spec: WalkSpec, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                                          list[tuple[str, float, np.ndarray]]]:
    """A walk along a path of constant curvature: speed, heading, root x and y per frame, and its footsteps."""
    v = _speed(spec, t)
    dist = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) / FPS)])
    kappa = 0.0 if spec.radius_m == 0 else 1.0 / spec.radius_m
    heading = kappa * dist
    # root path in the floor plane (body-world frame: x forward at t=0, y left, z up)
    hx = np.concatenate([[0.0], np.cumsum(np.cos(heading[:-1]) * np.diff(dist))])
    hy = np.concatenate([[0.0], np.cumsum(np.sin(heading[:-1]) * np.diff(dist))])

    def at(dist_m: float) -> tuple[np.ndarray, float]:
        x = np.interp(dist_m, dist, hx, right=hx[-1])
        y = np.interp(dist_m, dist, hy, right=hy[-1])
        return np.array([x, y]), float(kappa * dist_m)

    # footsteps: alternate sides every half stride of travelled distance (a standing stance at rest)
    half = 0.5 * spec.step_length_m
    steps: list[tuple[str, float, np.ndarray]] = []
    landing_d = 0.0
    side = "left"
    for s in ("right", "left"):  # both feet start planted beside the root, the right a little behind
        p, h = at(0.0)
        off = HIP_HALF_WIDTH_M * np.array([-np.sin(h), np.cos(h)]) * (1 if s == "left" else -1)
        back = (0.0 if s == "left" else -STANCE_STAGGER_M) * np.array([np.cos(h), np.sin(h)])
        steps.append((s, -1.0, p + off + back))
    while True:
        landing_d += half
        if landing_d > dist[-1] + half:
            break
        land_d = min(landing_d + 0.25 * half, dist[-1])
        land_t = float(np.interp(landing_d, dist, t))
        if land_t >= t[-1] - 1e-9:
            break
        p, h = at(land_d)
        off = HIP_HALF_WIDTH_M * np.array([-np.sin(h), np.cos(h)]) * (1 if side == "left" else -1)
        steps.append((side, land_t, p + off))
        side = "right" if side == "left" else "left"
    return v, heading, hx, hy, steps


def _side_path(spec: WalkSpec, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                                       list[tuple[str, float, np.ndarray]]]:
    """Side-stepping from standing to standing: the leading foot steps out by ``step_length_m``, the trailing
    foot closes by as much, facing +x all along. Each foot lands SIDE_ADVANCE_M ahead of the other, so the feet
    pass each other front to back at every step, as the foot-crossing segmentation of the motion graph needs (a
    side-step drifts forward a little, as a person's does when it leads somewhere)."""
    sgn = 1.0 if spec.sideways > 0 else -1.0
    lead, trail = ("left", "right") if sgn > 0 else ("right", "left")
    y = {lead: sgn * HIP_HALF_WIDTH_M, trail: -sgn * HIP_HALF_WIDTH_M}
    x = {lead: -SIDE_ADVANCE_M, trail: 0.0}  # the leading foot starts behind: its first step lands ahead
    steps: list[tuple[str, float, np.ndarray]] = [(s, -1.0, np.array([x[s], y[s]])) for s in ("right", "left")]
    step_s = 0.5 * spec.step_length_m / spec.speed_m_s  # a stride (out and in) moves the body one step length
    land_t = SIDE_STAND_S + step_s
    side = lead
    while land_t <= spec.duration_s - SIDE_STAND_S + 1e-9 or side == trail:  # (ends with the feet closed)
        other = trail if side == lead else lead
        x[side] = x[other] + SIDE_ADVANCE_M
        y[side] += sgn * spec.step_length_m
        steps.append((side, land_t, np.array([x[side], y[side]])))
        side = other
        land_t += step_s
    feet = _foot_tracks(steps, t)
    middle = 0.5 * (feet["left"][:, :2] + feet["right"][:, :2])
    hx, hy = middle[:, 0] - middle[0, 0], middle[:, 1] - middle[0, 1]
    v = np.concatenate([[0.0], np.hypot(np.diff(hx), np.diff(hy)) * FPS])
    return v, np.zeros_like(t), hx, hy, steps


def _foot_tracks(steps: list[tuple[str, float, np.ndarray]], t: np.ndarray) -> dict[str, np.ndarray]:
    """Each ankle's position per frame: planted, then swinging to its next landing along a raised min-jerk arc."""
    feet = {}
    for s in ("left", "right"):
        mine = [st for st in steps if st[0] == s]
        pos = np.zeros((len(t), 3))
        pos[:, :2] = mine[0][2]
        pos[:, 2] = ANKLE_HEIGHT_M
        for prev, nxt in itertools.pairwise(mine):
            t_land = nxt[1]
            swing = max(t_land - max(prev[1], 0.0), 1e-3) * (1 - DOUBLE_SUPPORT_SHARE)
            t_lift = t_land - swing
            tau = np.clip((t - t_lift) / swing, 0.0, 1.0)
            moving = t >= t_lift
            s_h = _min_jerk(tau)[:, None]
            xy = prev[2] * (1 - s_h) + nxt[2] * s_h
            pos[moving, :2] = xy[moving]
            pos[moving, 2] = ANKLE_HEIGHT_M + FOOT_LIFT_M * np.sin(np.pi * tau[moving])
        feet[s] = pos
    return feet


def generate_walk(spec: WalkSpec) -> tuple[BvhMotion, list[tuple[str, float, np.ndarray]]]:
    """The clip and its footsteps (side, landing time s, position in the floor plane (x, y))."""
    n = int(round(spec.duration_s * FPS)) + 1
    t = np.arange(n) / FPS
    v, heading, hx, hy, steps = _side_path(spec, t) if spec.sideways else _forward_path(spec, t)
    feet = _foot_tracks(steps, t)
    landings = np.array([st[1] for st in steps[2:]])
    # continuous step count: 0 before the first landing, k at the k-th landing
    phase = np.interp(t, landings, np.arange(1, len(landings) + 1), left=0.0) if len(landings) else np.zeros(n)
    moving_share = np.clip(v / max(float(v.max()) if spec.sideways else spec.speed_m_s, 1e-9), 0.0, 1.0)
    bob = -BOB_M * np.cos(2 * np.pi * phase) * moving_share
    sway = SWAY_M * np.sin(np.pi * phase) * moving_share
    lateral = np.stack([-np.sin(heading), np.cos(heading)], axis=1)
    root = np.zeros((n, 3))
    root[:, :2] = np.stack([hx, hy], axis=1) + sway[:, None] * lateral
    root[:, 2] = WALK_HIP_HEIGHT_M + bob

    joints = skeleton()
    names = [j.name for j in joints]
    col = {nm: sum(len(j.channels) for j in joints[:i]) for i, nm in enumerate(names)}
    values = np.zeros((n, sum(len(j.channels) for j in joints)))
    values[:, col["Hips"]: col["Hips"] + 3] = root @ BODY_TO_BVH.T
    c, s_ = np.cos(heading), np.sin(heading)
    R_root_body = np.zeros((n, 3, 3))
    R_root_body[:, 0, 0], R_root_body[:, 0, 1], R_root_body[:, 1, 0], R_root_body[:, 1, 1] = c, -s_, s_, c
    R_root_body[:, 2, 2] = 1.0
    R_root = BODY_TO_BVH @ R_root_body @ BODY_TO_BVH.T
    values[:, col["Hips"] + 3: col["Hips"] + 6] = matrices_to_euler("ZYX", R_root)
    forward = np.stack([c, s_, np.zeros(n)], axis=1)
    for side_name, sgn in (("Left", 1.0), ("Right", -1.0)):
        hip = root + HIP_HALF_WIDTH_M * sgn * np.stack([-s_, c, np.zeros(n)], axis=1) - np.array([0, 0, HIP_DROP_M])
        ankle = feet[side_name.lower()]
        knee = _leg(hip, ankle, forward)
        u = (knee - hip) @ BODY_TO_BVH.T
        f = (ankle - knee) @ BODY_TO_BVH.T
        axis = np.cross(forward, np.array([0.0, 0.0, 1.0])) @ BODY_TO_BVH.T  # knee hinge: the body's right
        d0 = np.array([0.0, -1.0, 0.0])
        n0 = np.array([-1.0, 0.0, 0.0])
        R_u = _bone_rotation(u, axis, d0, n0)
        R_f = _bone_rotation(f, axis, d0, n0)
        values[:, col[f"{side_name}UpLeg"]: col[f"{side_name}UpLeg"] + 3] = matrices_to_euler(
            "ZYX", np.swapaxes(R_root, -1, -2) @ R_u)
        values[:, col[f"{side_name}Leg"]: col[f"{side_name}Leg"] + 3] = matrices_to_euler(
            "ZYX", np.swapaxes(R_u, -1, -2) @ R_f)
        values[:, col[f"{side_name}Foot"]: col[f"{side_name}Foot"] + 3] = matrices_to_euler(
            "ZYX", np.swapaxes(R_f, -1, -2) @ R_root)  # the foot stays level, pointing along the heading
        # arms hang and swing against the same-side leg
        arm_swing = ARM_SWING_RAD * np.sin(np.pi * phase + (0.0 if sgn > 0 else np.pi)) * moving_share
        hang = np.stack([np.sin(arm_swing), np.zeros(n), -np.cos(arm_swing)], axis=1)  # in the root-yaw frame
        arm_dir = np.einsum("nij,nj->ni", R_root_body, hang) @ BODY_TO_BVH.T
        R_arm = _bone_rotation(arm_dir, np.broadcast_to(axis, arm_dir.shape), np.array([sgn, 0.0, 0.0]),
                               np.array([0.0, -sgn, 0.0]) if sgn > 0 else np.array([0.0, sgn, 0.0]))
        values[:, col[f"{side_name}Arm"]: col[f"{side_name}Arm"] + 3] = matrices_to_euler(
            "ZYX", np.swapaxes(R_root, -1, -2) @ R_arm)
    motion = BvhMotion(joints, 1.0 / FPS, values)
    return motion, steps


def write_walking_clips(out_dir: Path, seed: int = 2011, progress: Callable[[int, int], None] | None = None,
                        ) -> list[Path]:
    folder = out_dir / "walk"
    folder.mkdir(parents=True, exist_ok=True)
    for old in folder.glob("*.bvh"):
        old.unlink()
    specs = walking_specs(seed)
    paths, lines = [], ["# clip, footsteps (side:time_s:x_m:y_m in the clip's start frame, x forward, y left)"]
    for i, spec in enumerate(specs):
        motion, steps = generate_walk(spec)
        paths.append(write_bvh(folder / f"{spec.name}.bvh", motion, decimals=4))
        lines.append(spec.name + ", " + " ".join(f"{s}:{tt:.3f}:{p[0]:.3f}:{p[1]:.3f}" for s, tt, p in steps))
        if progress is not None:
            progress(i + 1, len(specs))
    (folder / "index.csv").write_text("\n".join(lines) + "\n")
    return paths
