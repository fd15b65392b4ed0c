"""Running a whole-body plan in phases, closing the loop at the hand-over.

The walk (and the stand-up) is streamed first; then the executor measures where the robot
actually stands (a :class:`blendwalk.placement.PlacementSource`), re-plans the action from
there (:func:`planner.whole_body.plan_action_at`: milliseconds) and streams it. When the
action cannot be planned from where the robot stands (out of reach, blocked), the original
action is streamed as planned and the log says why. Torque is held between the phases.
Every phase, the measured and planned placements and the re-plan go to the log.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

import planner
from drivers import DynamixelBus, Item, StreamHooks, StreamReport
from planner.whole_body import WholeBodyParams, plan_action_at
from retarget.servo_mapping import TimeScaling, to_servo_trajectory

from .action import upper_body_links
from .config import RobotConfig
from .databases import load_action_database
from .limits import joint_drive
from .log import TrajectoryLog
from .physics import PlannedMotion
from .placement import PlacementSource, planar_of

__all__ = ["Phase", "ExecutedRun", "ActionContext", "action_context", "run_phases"]


@dataclass(frozen=True)
class Phase:
    """A stretch of the motion streamed on its own: its samples (robot joint order) and root poses."""

    name: str  # "walk" or "action"
    t_s: np.ndarray
    q_rad: np.ndarray
    root_in_world: np.ndarray


@dataclass(frozen=True)
class ActionContext:
    """What re-planning the action needs: the database, the scene's checker, the target, the drives."""

    robot: planner.Robot
    database: planner.ActionDatabase
    upper_checker: planner.CollisionChecker
    target_in_world_m: np.ndarray
    drive: planner.model.drive.JointDrive
    params: WholeBodyParams


def action_context(cfg: RobotConfig, scene: planner.Scene) -> ActionContext:
    robot = cfg.robot
    arm = scene.target.arm or next(iter(robot.arms))
    db = load_action_database(robot, scene.target.action, arm)
    upper = planner.CollisionChecker(robot, scene.obstacles, links=upper_body_links(robot))
    return ActionContext(robot, db, upper, np.asarray(scene.target.position_in_world_m, dtype=float),
                         joint_drive(cfg), WholeBodyParams())


@dataclass
class ExecutedRun:
    """What was streamed, phase by phase, and what the closed loop did."""

    phases: list[tuple[Phase, StreamReport, TimeScaling]] = field(default_factory=list)
    planned_placement: planner.Placement | None = None
    measured_placement: planner.Placement | None = None
    source: str = ""
    replanned: bool = False
    replan_note: str = ""

    @property
    def completed(self) -> bool:
        return bool(self.phases) and all(r.completed for _, r, _ in self.phases)

    @property
    def report(self) -> StreamReport:
        """The last phase's report (the one that stopped, or the final one)."""
        return self.phases[-1][1]

    @property
    def stretch(self) -> float:
        return max(s.stretch for _, _, s in self.phases)

    @property
    def drift(self) -> tuple[float, float] | None:
        """(m, deg) between the planned and the measured placement at the hand-over."""
        if self.planned_placement is None or self.measured_placement is None:
            return None
        a, b = self.planned_placement, self.measured_placement
        return (math.hypot(b.x_m - a.x_m, b.y_m - a.y_m),
                abs(math.degrees((b.yaw_rad - a.yaw_rad + math.pi) % (2 * math.pi) - math.pi)))

    def executed_motion(self, robot: planner.Robot, scene: planner.Scene | None) -> PlannedMotion:
        """The motion as streamed, on the clock's time line (each phase from its trajectory's start), with the
        root poses each phase was planned for: what the body is judged against."""
        t, q, roots = [], [], []
        handover = 0.0
        for phase, report, scaling in self.phases:
            t0 = report.trajectory_start_s
            times = t0 + (phase.t_s - phase.t_s[0]) * scaling.stretch
            if phase.name == "action":
                handover = float(times[0])
            t.append(times)
            q.append(phase.q_rad)
            roots.append(phase.root_in_world)
        times = np.concatenate(t)
        keep = np.concatenate([[True], np.diff(times) > 1e-9])
        return PlannedMotion(robot, scene, times[keep], np.concatenate(q)[keep], np.concatenate(roots)[keep], handover)


def split_at_handover(motion: PlannedMotion) -> list[Phase]:
    """The walk (up to the hand-over) and the action (from it); one phase when there is no walk."""
    h = motion.handover_t_s
    if h <= motion.times_s[0] + 1e-9 or h >= motion.times_s[-1] - 1e-9:
        return [Phase("action", motion.times_s, motion.q_rad, motion.root_in_world)]
    walk = motion.times_s <= h + 1e-9
    act = motion.times_s >= h - 1e-9
    return [Phase("walk", motion.times_s[walk], motion.q_rad[walk], motion.root_in_world[walk]),
            Phase("action", motion.times_s[act], motion.q_rad[act], motion.root_in_world[act])]


def _present_posture(bus: DynamixelBus, cfg: RobotConfig) -> np.ndarray:
    robot, smap = cfg.robot, cfg.servo_map
    state = bus.read_items(list(smap.ids), (Item.PRESENT_POSITION,))
    q = robot.home()
    for spec in smap.servos:
        q[robot.joint_names.index(spec.joint)] = spec.tick_to_rad(state[spec.id][Item.PRESENT_POSITION])
    return q


def run_phases(bus: DynamixelBus, cfg: RobotConfig, motion: PlannedMotion, log: TrajectoryLog | None,
               stream: Callable[[DynamixelBus, Any, TrajectoryLog | None, str, StreamHooks | None], StreamReport],
               source: PlacementSource | None, context: ActionContext | None,
               hooks: StreamHooks | None = None) -> ExecutedRun:
    """Stream ``motion`` phase by phase on ``bus``; with a ``source`` and a ``context``, re-plan the action where the
    robot stands after the walk. ``stream(bus, trajectory, log, on_exit, hooks)`` plays one servo trajectory."""
    run = ExecutedRun()
    robot = cfg.robot
    phases = split_at_handover(motion)
    for k, phase in enumerate(phases):
        last = k == len(phases) - 1
        if phase.name == "action" and k > 0 and source is not None and context is not None:
            phase = _closed_loop(bus, cfg, phase, source, context, run, log)
        trajectory, scaling = to_servo_trajectory(phase.t_s, phase.q_rad, robot.joint_names, cfg.servo_map)
        if log is not None:
            log.write("/events", {"t_s": 0.0, "kind": "phase", "data": {
                "name": phase.name, "samples": len(phase.t_s), "duration_s": float(phase.t_s[-1] - phase.t_s[0]),
                "stretch": scaling.stretch, "limit": scaling.describe()}})
        report = stream(bus, trajectory, log, cfg.servo_map.bus.on_exit if last else "hold", hooks)
        run.phases.append((phase, report, scaling))
        if not report.completed:
            break
    return run


def _closed_loop(bus: DynamixelBus, cfg: RobotConfig, planned: Phase, source: PlacementSource,
                 context: ActionContext, run: ExecutedRun, log: TrajectoryLog | None) -> Phase:
    robot = cfg.robot
    run.planned_placement = planar_of(planned.root_in_world[0])
    measured = run.measured_placement = source.measure()
    run.source = source.name
    base = robot.base_pose(measured.x_m, measured.y_m, measured.yaw_rad)
    base[2, 3] = planned.root_in_world[0][2, 3]  # standing up to the height the action was planned at
    q_now = _present_posture(bus, cfg)
    timed = plan_action_at(robot, context.database, context.upper_checker, context.target_in_world_m, base,
                           q_now, context.drive, context.params)
    drift = run.drift
    if timed.plan.success:
        run.replanned = True
        run.replan_note = (f"re-planned from where the robot stands ({source.name}): "
                           f"{drift[0] * 1000:.0f} mm / {drift[1]:.1f} deg from the planned placement" if drift else "")
        phase = Phase("action", timed.t_s, timed.q, np.repeat(base[None], len(timed.t_s), axis=0))
    else:
        run.replan_note = f"not re-planned ({timed.plan.reason}): the action as planned"
        phase = planned
    if log is not None:
        log.write("/events", {"t_s": 0.0, "kind": "placement", "data": {
            "source": source.name, "planned": [run.planned_placement.x_m, run.planned_placement.y_m,
                                               run.planned_placement.yaw_rad],
            "measured": [measured.x_m, measured.y_m, measured.yaw_rad], "replanned": run.replanned,
            "note": run.replan_note}})
    return phase
