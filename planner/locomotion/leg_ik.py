"""Analytic inverse kinematics of a 6-DOF leg (hip yaw, roll, pitch; knee; ankle pitch, roll).

The closed form of Kajita's "Introduction to Humanoid Robotics" (section 2.5) holds when
the hip's three axes meet in one point (or the yaw axis passes through the roll/pitch
point) and the ankle's two axes meet in one point, with thigh and shank along the leg's
axis at zero posture. The geometry (hip centre in the root frame, thigh and shank
lengths, ankle-to-sole offset, joint axis signs) is read off the robot's own kinematic
tree, and :func:`leg_geometry` refuses a leg that does not have this structure.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import RobotModelError
from ..model.robot import Robot

AXIS_TOLERANCE_M = 1e-3  # 1 mm: a maker's URDF rounds its offsets to 0.1 mm

__all__ = ["AXIS_TOLERANCE_M", "LegGeometry", "leg_geometry", "solve_leg", "solve_leg_batch"]


@dataclass(frozen=True)
class LegGeometry:
    name: str
    q_indices: tuple[int, ...]  # hip yaw, roll, pitch, knee, ankle pitch, roll
    hip_in_root_m: np.ndarray  # (3,) the hip's roll/pitch centre
    thigh_m: float
    shank_m: float
    sole_in_ankle_m: np.ndarray  # (3,) the sole point from the ankle centre, foot frame
    signs: np.ndarray  # (6,) +1 / -1: the robot's joint axis against the closed form's (z, x, y, y, y, x)


def _axes_meet(p_a: np.ndarray, u_a: np.ndarray, p_b: np.ndarray, u_b: np.ndarray) -> tuple[np.ndarray, float]:
    """Where two joint axes (point, unit direction) meet: the midpoint of their closest points, and the gap."""
    n = np.cross(u_a, u_b)
    if np.linalg.norm(n) < 1e-9:  # parallel: no single point
        return p_a, float("inf")
    d = p_b - p_a
    t = float(np.cross(d, u_b) @ n / (n @ n))
    s = float(np.cross(d, u_a) @ n / (n @ n))
    a, b = p_a + t * u_a, p_b + s * u_b
    return 0.5 * (a + b), float(np.linalg.norm(a - b))


def _on_axis_nearest(p: np.ndarray, u: np.ndarray, x: np.ndarray) -> np.ndarray:
    """The point of the axis (point ``p``, unit ``u``) nearest ``x``."""
    return p + float((x - p) @ u) * u


def leg_geometry(robot: Robot, leg_name: str) -> LegGeometry:
    """The leg's closed-form geometry. Axes need only meet as lines, not at the joints' frame origins (a maker's
    URDF often puts each frame at its servo's horn): the hip centre is where the roll and pitch axes cross, the
    ankle centre where the ankle's axes cross, the knee the point of its axis in the hip's sagittal plane. Axes
    that miss each other by up to ``AXIS_TOLERANCE_M`` are taken to meet (the sole is then placed that much off)."""
    if leg_name not in robot.legs:
        raise RobotModelError(f"no leg {leg_name!r}; the robot has: {', '.join(robot.legs) or 'none'}")
    leg = robot.legs[leg_name]
    tree = robot.tree
    poses = tree.fk(np.zeros(tree.n_q))
    joints = [tree.tree_joint_names.index(n) for n in leg.joint_names]
    origin = [poses[j + 1, :3, 3] for j in joints]  # each joint's child link origin = a point of the joint's axis
    axes = [poses[j + 1, :3, :3] @ tree.axis[j] for j in joints]
    sole = poses[leg.sole_link, :3, 3]
    wanted = [np.array([0.0, 0, 1]), np.array([1.0, 0, 0]), np.array([0.0, 1, 0]), np.array([0.0, 1, 0]),
              np.array([0.0, 1, 0]), np.array([1.0, 0, 0])]
    signs = np.array([float(np.sign(a @ w)) for a, w in zip(axes, wanted, strict=True)])
    if np.any([abs(abs(a @ w) - 1.0) > 1e-6 for a, w in zip(axes, wanted, strict=True)]):
        raise RobotModelError(f"leg {leg_name!r} has no closed-form IK: joint axes are not yaw (z), roll (x), "
                              "pitch (y), pitch, pitch, roll (x) at zero")
    problems = []
    hip, gap_hip = _axes_meet(origin[1], axes[1], origin[2], axes[2])
    ankle, gap_ankle = _axes_meet(origin[4], axes[4], origin[5], axes[5])
    knee = _on_axis_nearest(origin[3], axes[3], hip)
    tol = AXIS_TOLERANCE_M
    if gap_hip > tol or gap_ankle > tol:
        problems.append(f"hip roll/pitch or ankle pitch/roll axes do not meet (they miss by "
                        f"{gap_hip * 1e3:.1f} and {gap_ankle * 1e3:.1f} mm)")
    if np.linalg.norm(np.cross(hip - origin[0], [0.0, 0, 1])) > tol:
        problems.append("the hip yaw axis does not pass through the hip centre")
    if np.linalg.norm((knee - hip)[:2]) > tol or np.linalg.norm((ankle - knee)[[0]]) > tol \
            or abs(float((ankle - hip)[1])) > tol:
        problems.append("thigh and shank are not vertical at zero")
    if min(float(np.linalg.norm(knee - hip)), float(np.linalg.norm(ankle - knee))) < tol:
        problems.append("the thigh or the shank has no length")
    if problems:
        raise RobotModelError(f"leg {leg_name!r} has no closed-form IK: " + "; ".join(problems))
    root_inv = np.linalg.inv(poses[0])
    hip_in_root = (root_inv @ np.append(hip, 1.0))[:3]
    return LegGeometry(leg_name, tuple(leg.q_indices), hip_in_root, float(np.linalg.norm(knee - hip)),
                       float(np.linalg.norm(ankle - knee)), sole - ankle, signs)


def _rx(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])


def _ry(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1.0, 0], [-s, 0, c]])


def solve_leg(g: LegGeometry, root_in_world: np.ndarray, sole_in_world: np.ndarray) -> tuple[np.ndarray, bool]:
    """Six joint angles (the robot's signs) putting the sole at ``sole_in_world`` (4x4) with the root at
    ``root_in_world`` (4x4); the flag is False when the target was out of reach (the leg is then stretched)."""
    R1, p1 = root_in_world[:3, :3], root_in_world[:3, 3]
    R7 = sole_in_world[:3, :3]
    p7 = sole_in_world[:3, 3] - R7 @ g.sole_in_ankle_m  # the ankle centre
    p2 = p1 + R1 @ g.hip_in_root_m
    r = R7.T @ (p2 - p7)
    C = float(np.linalg.norm(r))
    A, B = g.thigh_m, g.shank_m
    c5 = (C * C - A * A - B * B) / (2.0 * A * B)
    reachable = -1.0 <= c5 <= 1.0
    q_knee = math.acos(min(max(c5, -1.0), 1.0))
    q_anka = math.asin(min(max(A / max(C, 1e-9) * math.sin(math.pi - q_knee), -1.0), 1.0))
    q_roll_a = math.atan2(r[1], r[2])
    if q_roll_a > math.pi / 2:
        q_roll_a -= math.pi
    elif q_roll_a < -math.pi / 2:
        q_roll_a += math.pi
    q_pitch_a = -math.atan2(r[0], math.copysign(1.0, r[2]) * math.hypot(r[1], r[2])) - q_anka
    R = R1.T @ R7 @ _rx(-q_roll_a) @ _ry(-q_pitch_a - q_knee)
    q_yaw = math.atan2(-R[0, 1], R[1, 1])
    cz, sz = math.cos(q_yaw), math.sin(q_yaw)
    q_roll_h = math.atan2(R[2, 1], -R[0, 1] * sz + R[1, 1] * cz)
    q_pitch_h = math.atan2(-R[2, 0], R[2, 2])
    q = np.array([q_yaw, q_roll_h, q_pitch_h, q_knee, q_pitch_a, q_roll_a]) * g.signs
    return q, reachable


def solve_leg_batch(g: LegGeometry, roots_in_world: np.ndarray, soles_in_world: np.ndarray,
                    ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`solve_leg` for stacks of poses (N, 4, 4): joint angles (N, 6) and the reachable flags (N,)."""
    R1, p1 = roots_in_world[:, :3, :3], roots_in_world[:, :3, 3]
    R7 = soles_in_world[:, :3, :3]
    p7 = soles_in_world[:, :3, 3] - R7 @ g.sole_in_ankle_m
    p2 = p1 + R1 @ g.hip_in_root_m
    r = np.einsum("nji,nj->ni", R7, p2 - p7)
    C = np.linalg.norm(r, axis=1)
    A, B = g.thigh_m, g.shank_m
    c5 = (C * C - A * A - B * B) / (2.0 * A * B)
    reachable = (c5 >= -1.0) & (c5 <= 1.0)
    q_knee = np.arccos(np.clip(c5, -1.0, 1.0))
    q_anka = np.arcsin(np.clip(A / np.maximum(C, 1e-9) * np.sin(np.pi - q_knee), -1.0, 1.0))
    q_roll_a = np.arctan2(r[:, 1], r[:, 2])
    q_roll_a = np.where(q_roll_a > np.pi / 2, q_roll_a - np.pi, np.where(q_roll_a < -np.pi / 2, q_roll_a + np.pi,
                                                                          q_roll_a))
    q_pitch_a = -np.arctan2(r[:, 0], np.sign(r[:, 2]) * np.hypot(r[:, 1], r[:, 2])) - q_anka
    cr, sr = np.cos(-q_roll_a), np.sin(-q_roll_a)
    Rx = np.zeros((len(C), 3, 3))
    Rx[:, 0, 0] = 1.0
    Rx[:, 1, 1], Rx[:, 1, 2], Rx[:, 2, 1], Rx[:, 2, 2] = cr, -sr, sr, cr
    a = -q_pitch_a - q_knee
    ca, sa = np.cos(a), np.sin(a)
    Ry = np.zeros((len(C), 3, 3))
    Ry[:, 1, 1] = 1.0
    Ry[:, 0, 0], Ry[:, 0, 2], Ry[:, 2, 0], Ry[:, 2, 2] = ca, sa, -sa, ca
    R = np.transpose(R1, (0, 2, 1)) @ R7 @ Rx @ Ry
    q_yaw = np.arctan2(-R[:, 0, 1], R[:, 1, 1])
    cz, sz = np.cos(q_yaw), np.sin(q_yaw)
    q_roll_h = np.arctan2(R[:, 2, 1], -R[:, 0, 1] * sz + R[:, 1, 1] * cz)
    q_pitch_h = np.arctan2(-R[:, 2, 0], R[:, 2, 2])
    q = np.stack([q_yaw, q_roll_h, q_pitch_h, q_knee, q_pitch_a, q_roll_a], axis=1) * g.signs
    return q, reachable
