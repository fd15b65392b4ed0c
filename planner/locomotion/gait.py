"""A walk the joints can follow: gaits checked against each joint's speed-torque line, the fastest chosen.

:func:`check_walk` says how close a walking pattern comes to its joints' limits: at every
(checked) sample, each joint's speed over what its drive allows at the torque it holds then
(:mod:`planner.model.drive`), and each joint's acceleration over what the torque left over
gives. :func:`choose_gait` tries gaits from the fastest period up — the pelvis lower or
higher, more or less double support, a lower or higher foot lift — on two reference walks
(straight at the longest step, and a quarter turn), and returns the first whose walks stay
within every limit: the walk is made within the limits, never slowed afterwards.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import PlannerError
from ..model.drive import JointDrive, acceleration_bounds, speed_torque_ratio, static_torques
from ..model.robot import Robot
from .footsteps import Footstep, footsteps_along
from .walking_pattern import Gait, WalkingPattern, generate_walk, load_shares

__all__ = ["WalkCheck", "check_walk", "choose_gait", "GAIT_SHAPES", "PERIODS_S", "CHECK_STRIDE", "retime_steps"]

# (pelvis drop m, double-support share, foot lift m), the preferred first; each tried at every period
GAIT_SHAPES = ((0.04, 0.1, 0.02), (0.035, 0.1, 0.02), (0.04, 0.15, 0.02), (0.045, 0.1, 0.015), (0.04, 0.2, 0.025))
PERIODS_S = tuple(round(0.45 + 0.05 * k, 2) for k in range(16))  # 0.45 .. 1.20 s
CHECK_STRIDE = 2  # every second sample (at 100 Hz) is checked
HOLD_START_S = 0.3  # the ZMP onto the first stance foot
HOLD_END_S = 0.4  # and back between the feet


@dataclass(frozen=True)
class WalkCheck:
    """How a walk uses its joints: the worst speed over its allowance (at the torque held then), and the worst
    acceleration over its allowance; ``ok`` when both are at most 1 and the legs reached every footstep."""

    speed_ratio: float
    speed_joint: str
    speed_t_s: float
    acceleration_ratio: float
    acceleration_joint: str
    reachable: bool

    @property
    def ok(self) -> bool:
        return self.within(1.0)

    def within(self, share: float) -> bool:
        """Reachable, and both ratios at most ``share``."""
        return self.reachable and self.speed_ratio <= share and self.acceleration_ratio <= share

    def describe(self) -> str:
        if not self.reachable:
            return "the legs cannot reach every footstep, or leave their joint limits"
        return (f"{self.speed_joint} at {self.speed_ratio:.2f} of the speed its drive allows (t={self.speed_t_s:.2f} s), "
                f"{self.acceleration_joint} at {self.acceleration_ratio:.2f} of its acceleration")


def check_walk(robot: Robot, walk: WalkingPattern, drive: JointDrive, stride: int = CHECK_STRIDE) -> WalkCheck:
    """Check ``walk`` against ``drive`` (see the module's docstring)."""
    names = robot.joint_names
    reachable = walk.ik_unreachable == 0 and walk.limit_violations == 0
    ks = np.arange(0, len(walk.t_s), max(1, stride))
    if len(ks) < 3:
        return WalkCheck(0.0, names[0], 0.0, 0.0, names[0], reachable)
    t, q = walk.t_s[ks], walk.q[ks]
    dt = np.diff(t)[:, None]
    v = np.diff(q, axis=0) / dt
    tau = static_torques(robot, q, walk.root_in_world[ks], load_shares(walk)[ks])
    tau_mid = 0.5 * (tau[1:] + tau[:-1])
    ratio = speed_torque_ratio(drive, v, tau_mid)
    k, j = np.unravel_index(int(np.argmax(ratio)), ratio.shape)
    a = np.diff(v, axis=0) / (0.5 * (dt[1:] + dt[:-1]))
    a_ratio = (np.abs(a) / acceleration_bounds(robot, drive, q.mean(axis=0), tau[1:-1])).max(axis=0)
    ja = int(np.argmax(a_ratio))
    return WalkCheck(float(ratio[k, j]), names[j], float(t[k]), float(a_ratio[ja]), names[ja], reachable)


def retime_steps(steps: list[Footstep], gait: Gait) -> list[Footstep]:
    """The same footsteps with the landing times of a walk with ``gait`` (:func:`generate_walk`'s): the first two
    are the stance; step k >= 2 lands ``hold_start_s + (k - 1)`` periods after it."""
    t0 = steps[1].t_s
    out = steps[:2]
    for k, s in enumerate(steps[2:], start=2):
        out.append(Footstep(s.side, s.x_m, s.y_m, s.yaw_rad, t0 + gait.hold_start_s + (k - 1) * gait.period_s))
    return out


def _reference_steps(robot: Robot) -> list[list[Footstep]]:
    assert robot.steps is not None
    n = 60
    s = np.linspace(0.0, 1.0, n)
    straight = np.column_stack([s * 5.0, 0.7 * s, np.zeros(n), np.zeros(n)])
    radius, turn = 0.35, math.pi / 2
    arc = np.column_stack([s * 5.0, radius * np.sin(turn * s), radius * (1 - np.cos(turn * s)), turn * s])
    return [footsteps_along(straight, robot.steps), footsteps_along(arc, robot.steps)]


def choose_gait(robot: Robot, drive: JointDrive, q_upper: np.ndarray | None = None,
                arm_cycle: np.ndarray | None = None) -> Gait:
    """The fastest gait (shortest period, then the shapes in :data:`GAIT_SHAPES` order) whose reference walks
    stay within every joint's limits. Raises :class:`PlannerError` when none does."""
    if robot.steps is None or len(robot.legs) != 2:
        raise PlannerError(f"robot {robot.name!r} has no legs and step limits to walk with")
    refs = _reference_steps(robot)
    worst = ""
    for period in PERIODS_S:
        for drop, ds, lift in GAIT_SHAPES:
            gait = Gait(period, ds, lift, drop, HOLD_START_S, HOLD_END_S)
            checks = [check_walk(robot, generate_walk(robot, retime_steps(steps, gait), q_upper, arm_cycle=arm_cycle,
                                                      gait=gait), drive) for steps in refs]
            if all(c.ok for c in checks):
                return gait
            worst = next(c.describe() for c in checks if not c.ok)
    raise PlannerError(f"robot {robot.name!r}: no gait up to a {PERIODS_S[-1]} s period keeps its joints within "
                       f"their drives' limits (slowest tried: {worst})")
