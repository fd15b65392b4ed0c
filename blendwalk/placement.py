"""Where the robot actually stands after a walk: one interface, several sources.

* :class:`TwinPlacement`: the physics twin's root (a dry run: the truth of the simulation).
* :class:`LegOdometry`: the servos' present positions, read as the streamer reads them, through
  the stance foot's kinematics: while a foot is down it stays where it landed; when the swing
  foot lands, its pose is the stance foot's composed with the legs' measured geometry. It
  sees what the joints did (a short step, a sagging stance), not a foot that slips; with an
  IMU (``yaw_source``) the heading comes from it instead.
* :class:`GivenPlacement`: a pose the user measured (motion capture, a fiducial).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Protocol

import numpy as np

import planner
import sim
from drivers import Item, control_table
from retarget.servo_map import ServoMap

from .config import RobotConfig

__all__ = ["PlacementSource", "TwinPlacement", "GivenPlacement", "LegOdometry", "planar_of", "PLACEMENT_SOURCES",
           "odometry_for_plan", "servo_lag_s"]

PLACEMENT_SOURCES = ("twin", "odometry", "given")


def planar_of(T: np.ndarray) -> planner.Placement:
    """The floor placement (x, y, heading) of a 4x4 pose."""
    return planner.Placement(float(T[0, 3]), float(T[1, 3]), math.atan2(float(T[1, 0]), float(T[0, 0])))


class PlacementSource(Protocol):
    name: str

    def measure(self) -> planner.Placement: ...


class TwinPlacement:
    """The physics twin's root placement."""

    name = "physics twin"

    def __init__(self, twin: sim.PhysicsTwin) -> None:
        self.twin = twin

    def measure(self) -> planner.Placement:
        return planar_of(self.twin.root_in_world())


@dataclass(frozen=True)
class GivenPlacement:
    """A placement measured outside (motion capture, a fiducial)."""

    placement: planner.Placement
    name: str = "given"

    def measure(self) -> planner.Placement:
        return self.placement


class LegOdometry:
    """Stance-foot kinematics over the servos' present positions (see the module's docstring).

    Feed it every state the streamer reads (:meth:`on_state`, as a StreamHooks callback) and the time the
    walk's trajectory started (:meth:`on_event`); ``support(t)`` gives the planned (left, right) feet on the
    floor at walk time ``t``; ``first_feet`` the soles' world poses at the start."""

    name = "leg odometry"

    def __init__(self, robot: planner.Robot, servo_map: ServoMap, support: Callable[[float], tuple[bool, bool]],
                 first_feet: np.ndarray, yaw_source: Callable[[], float] | None = None) -> None:
        self.robot = robot
        self.servo_map = servo_map
        self.support = support
        self.feet = [np.array(T, dtype=float) for T in first_feet]  # world poses of the left and right soles
        self.sole_links = [leg.sole_link for leg in robot.legs.values()]
        self.yaw_source = yaw_source
        self.t_start: float | None = None
        self.q = robot.home()
        self._was = (True, True)
        self.newest: int | None = None  # the foot that landed last
        self.landings = 0

    def on_event(self, t: float, kind: str, data: Mapping[str, object]) -> None:
        if kind == "trajectory_start":
            self.t_start = t

    def expect(self, t_s: np.ndarray, down: np.ndarray, lag_s: float = 0.0) -> None:
        """The trajectory streamed next: its feet on the floor (``down``, (N, 2) left and right) at its times ``t_s``
        from its start, as the servos reach them ``lag_s`` later. A walk streamed in legs, a stand-up or a
        corrective walk each has its own timeline: the support is followed per trajectory, not by the plan's."""
        times = np.asarray(t_s, dtype=float) - float(t_s[0])
        flags = np.asarray(down, dtype=bool)

        def support(t: float) -> tuple[bool, bool]:
            k = int(np.clip(np.searchsorted(times, t - lag_s, side="right") - 1, 0, len(times) - 1))
            return bool(flags[k, 0]), bool(flags[k, 1])

        self.support = support

    def _angles(self, servos: Mapping[int, Mapping[Item, int]]) -> np.ndarray:
        q = self.q.copy()
        names = self.robot.joint_names
        for spec in self.servo_map.servos:
            row = servos.get(spec.id)
            if row is not None and Item.PRESENT_POSITION in row:
                q[names.index(spec.joint)] = spec.tick_to_rad(row[Item.PRESENT_POSITION])
        return q

    def on_state(self, t: float, servos: Mapping[int, Mapping[Item, int]]) -> None:
        self.q = self._angles(servos)
        if self.t_start is None:
            return
        now = self.support(t - self.t_start)
        for k in (0, 1):
            if now[k] and not self._was[k]:
                self.newest = k
                self.landings += 1
        if now[0] and now[1] and self.newest is not None:
            # both feet down: the newest one is where the legs put it from the other, measured as long as both stay
            # down (the lagging swing leg has then settled), frozen when the other lifts
            poses = self.robot.tree.fk(self.q)
            k = self.newest
            rel = np.linalg.inv(poses[self.sole_links[1 - k]]) @ poses[self.sole_links[k]]
            self.feet[k] = _flat(self.feet[1 - k] @ rel)
        self._was = now

    def root_in_world(self) -> np.ndarray:
        """The root's pose from the foot that is down (both: their mean), through the measured legs."""
        poses = self.robot.tree.fk(self.q)
        roots = [self.feet[k] @ np.linalg.inv(poses[self.sole_links[k]]) for k in (0, 1) if self._was[k]] or \
            [self.feet[0] @ np.linalg.inv(poses[self.sole_links[0]])]
        T = roots[0].copy()
        if len(roots) == 2:
            T[:3, 3] = 0.5 * (roots[0][:3, 3] + roots[1][:3, 3])
            a = math.atan2(roots[0][1, 0] + roots[1][1, 0], roots[0][0, 0] + roots[1][0, 0])
            T[:2, :2] = [[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]]
        return T

    def measure(self) -> planner.Placement:
        p = planar_of(self.root_in_world())
        if self.yaw_source is not None:
            return planner.Placement(p.x_m, p.y_m, float(self.yaw_source()))
        return p


def _flat(T: np.ndarray) -> np.ndarray:
    """A sole's pose put flat on the floor: its heading kept, z = 0, no tilt."""
    yaw = math.atan2(T[1, 0], T[0, 0])
    out = np.eye(4)
    out[:2, :2] = [[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]]
    out[:2, 3] = T[:2, 3]
    return out


def servo_lag_s(cfg: RobotConfig) -> float:
    """How long the leg servos trail a moving goal: their back-EMF damping over their position gain (the
    firmware's default, e-manual) -- a P-controlled motor is a first-order lag of that time constant."""
    import math

    lags = []
    for leg in cfg.robot.legs.values():
        for joint in leg.joint_names:
            spec = cfg.servo_map.by_joint(joint)
            m = sim.motor_spec(spec.model.name)
            if m.controller != "pid":
                continue
            table = control_table(spec.model.name)
            kp = table.entry(Item.POSITION_P_GAIN).default / 128.0 * m.stall_torque_nm / 885.0 / (2 * math.pi / 4096)
            lags.append((m.back_emf_damping_nm_s_rad + m.damping_nm_s_rad) / kp)
    return float(np.median(lags)) if lags else 0.0


def odometry_for_plan(cfg: RobotConfig, footsteps: np.ndarray, gait: dict[str, float] | None) -> LegOdometry | None:
    """Leg odometry over a plan's footsteps (rows side, x, y, yaw, landing time) and its gait's timing (the plan
    file's summary), the feet's contacts delayed by the servos' lag; None without legs, steps or gait."""
    robot = cfg.robot
    if not robot.legged or len(footsteps) < 3 or gait is None:
        return None
    ds = float(gait["double_support_ratio"]) * float(gait["period_s"])
    period = float(gait["period_s"])
    swings = [(int(side), float(t) - period + ds, float(t)) for side, _x, _y, _yaw, t in footsteps[2:]]
    t0 = float(footsteps[1][4])

    lag = servo_lag_s(cfg)  # the legs reach the plan this much later: so do the feet's contacts

    def support(t: float) -> tuple[bool, bool]:
        down = [True, True]
        for side, lift, land in swings:
            if lift <= t - lag + t0 < land:
                down[side] = False
        return down[0], down[1]

    first = np.zeros((2, 4, 4))
    for side, x, y, yaw, _t in footsteps[:2]:
        first[int(side)] = robot.base_pose(float(x), float(y), float(yaw))
        first[int(side)][2, 3] = 0.0
    return LegOdometry(robot, cfg.servo_map, support, first)
