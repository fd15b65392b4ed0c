"""Servo limits with a source: each joint's drive (its servo's speed-torque line) and the limits derived from it.

Per servo model (``sim.motors``, figures from the e-manual at the rated voltage): the
no-load speed and the stall torque span its speed-torque line. A plan may use
:data:`DUTY_SHARE` of the motor's duty, the rest left to the position controller for
corrections; so, per joint:

* the velocity bound the servo map holds (the streamer's hard limit) is ``DUTY_SHARE`` x the
  no-load speed;
* at every sample the planner keeps the joint's speed under the line at the torque the joint
  holds then (quasi-static inverse dynamics on the robot model, ``planner.model.drive``);
* the acceleration the torque left over gives the rotor's inertia through the gear and the
  links it carries; no acceleration limit beyond that: with Profile Velocity and Profile
  Acceleration at 0 (as the streamer leaves them), the X-series firmware imposes none.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

import planner
import sim
from planner.model.drive import JointDrive, acceleration_bounds, static_torques, velocity_bounds

from .config import RobotConfig

__all__ = ["DUTY_SHARE", "joint_drive", "DerivedLimit", "derived_limits", "velocity_limit_source"]

DUTY_SHARE = 0.8


def joint_drive(cfg: RobotConfig) -> JointDrive:
    """The drive of every joint of ``cfg``'s robot, from its servo's model."""
    specs = [sim.motor_spec(cfg.servo_map.by_joint(j).model.name) for j in cfg.robot.joint_names]
    return JointDrive(np.array([m.no_load_speed_rad_s for m in specs]), np.array([m.stall_torque_nm for m in specs]),
                      np.array([m.armature_kg_m2 for m in specs]), DUTY_SHARE)


def velocity_limit_source(model: str) -> str:
    """Where a servo map's velocity limit for a servo of ``model`` comes from, in words."""
    m = sim.motor_spec(model)
    return (f"{DUTY_SHARE:g} x {m.no_load_speed_rad_s:.2f} rad/s, the {model}'s no-load speed at {m.voltage_v:g} V "
            f"(e-manual), the rest of the duty left to the controller")


@dataclass(frozen=True)
class DerivedLimit:
    """One joint's limits: the servo map's velocity bound, and what it can do holding the robot up."""

    joint: str
    model: str
    stall_torque_nm: float
    no_load_speed_rad_s: float
    max_velocity_rad_s: float  # DUTY_SHARE x no-load: the streamer's bound
    holding_torque_nm: float  # the most it holds standing and in single support (quasi-static)
    velocity_at_load_rad_s: float  # the speed the line allows at that torque
    acceleration_at_load_rad_s2: float  # the torque left over over the inertia it drives


CROUCH_SHARE = 0.06  # the walking height: the hips this share of the leg's length below straight legs


def _crouch(robot: planner.Robot, q0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The home posture with the hips lowered to the walking height, the soles where they were (leg IK: whatever
    the signs of the robot's joint axes)."""
    base = robot.base_pose()
    poses = robot.tree.fk(q0, base)
    crouch = q0.copy()
    geometries = [planner.leg_geometry(robot, name) for name in robot.legs]
    drop_m = CROUCH_SHARE * max(g.thigh_m + g.shank_m for g in geometries)
    lowered = base.copy()
    lowered[2, 3] -= drop_m
    for g, leg in zip(geometries, robot.legs.values(), strict=True):
        q_leg, _ = planner.solve_leg(g, lowered, poses[leg.sole_link])
        crouch[list(g.q_indices)] = np.clip(q_leg, robot.tree.lower[list(g.q_indices)],
                                            robot.tree.upper[list(g.q_indices)])
    return crouch, lowered


def _reference_postures(robot: planner.Robot) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Postures a plan holds: the rest, a crouch (walking height) on both feet and on each foot alone, the arms
    raised forward and sideways; with their roots and load shares."""
    q0 = robot.home()
    rows: list[np.ndarray] = [q0]
    roots: list[np.ndarray] = [robot.base_pose()]
    shares: list[np.ndarray | None] = [None]
    if robot.legged:
        crouch, lowered = _crouch(robot, q0)
        rows += [crouch, crouch, crouch]
        roots += [lowered, lowered, lowered]
        shares += [None, np.array([1.0, 0.0]), np.array([0.0, 1.0])]
    for arm in robot.arms.values():
        for k, angle in ((0, 1.57), (1, 1.57)):  # shoulder pitch forward, shoulder roll out
            q = q0.copy()
            j = arm.q_indices[k]
            q[j] = np.clip(angle, robot.tree.lower[j], robot.tree.upper[j])
            rows.append(q)
            roots.append(robot.base_pose())
            shares.append(None)
    n_legs = max(len(robot.legs), 1)
    share = np.array([s if s is not None else np.full(n_legs, 1.0 / n_legs) for s in shares])
    q = np.array(rows)
    return q, np.array(roots), share


def derived_limits(cfg: RobotConfig) -> list[DerivedLimit]:
    """The limits of every joint (see the module's docstring), in the robot's joint order."""
    robot = cfg.robot
    drive = joint_drive(cfg)
    q, roots, share = _reference_postures(robot)
    tau = np.abs(static_torques(robot, q, roots, share if robot.legged else None)).max(axis=0)
    vel = velocity_bounds(drive, tau)
    acc = acceleration_bounds(robot, drive, q[0], tau)
    out = []
    for k, joint in enumerate(robot.joint_names):
        spec = cfg.servo_map.by_joint(joint)
        out.append(DerivedLimit(joint, spec.model.name, float(drive.stall_torque_nm[k]),
                                float(drive.no_load_speed_rad_s[k]), float(drive.max_speed_rad_s[k]), float(tau[k]),
                                float(vel[k]), float(acc[k])))
    return out
