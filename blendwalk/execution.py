"""Running a whole-body plan in phases, closing the loop at the hand-over.

The walk (and the stand-up) is streamed first; then the executor measures where the robot
actually stands (a :class:`blendwalk.placement.PlacementSource`), re-plans the action from
there (:func:`planner.whole_body.plan_action_at`: milliseconds) and streams it. When the
action cannot be planned from where the robot stands (out of reach, blocked), it streams a
few corrective steps toward the planned placement first and measures again (at most
:data:`MAX_CORRECTIONS` times); failing that, the original action is streamed as planned
and the log says why. Torque is held between the phases.
Every phase, the measured and planned placements and the re-plan go to the log.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

import planner
from drivers import DynamixelBus, Item, StreamHooks, StreamReport
from planner.locomotion.walking_pattern import Gait
from planner.whole_body import (
    WholeBodyParams,
    corrective_walk,
    plan_action_at,
    stand_up,
    walk_leg,
    walk_samples,
)
from retarget.servo_mapping import TimeScaling, to_servo_trajectory

from .action import upper_body_links
from .compliance import (
    COMPENSATION_SHARE,
    ServoStiffness,
    compensated_goals,
    read_stiffness,
    sole_positions,
    soles_down,
)
from .config import RobotConfig
from .databases import load_action_database
from .limits import joint_drive
from .locomotion import walking_for
from .log import TrajectoryLog
from .physics import PlannedMotion
from .placement import LegOdometry, PlacementSource, planar_of, servo_lag_s

__all__ = ["Phase", "ExecutedRun", "ActionContext", "action_context", "run_phases", "root_over_soles"]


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
    gait: Gait | None = None  # for the walk's legs and corrective steps
    body_checker: planner.CollisionChecker | None = None  # the whole body, for the walk's legs and corrective steps
    arm_cycle: np.ndarray | None = None  # the arms' swing while walking
    approach_in_world: np.ndarray | None = None  # the direction the hand moves into the target, when it asks for one


def action_context(cfg: RobotConfig, scene: planner.Scene, gait: Gait | None = None) -> ActionContext:
    robot = cfg.robot
    arm = scene.target.arm or next(iter(robot.arms))
    db = load_action_database(robot, scene.target.action, arm)
    body = planner.CollisionChecker(robot, scene.obstacles, self_collision=False)
    upper = planner.CollisionChecker(robot, body.obstacle_set, links=upper_body_links(robot))
    walking = walking_for(robot)
    return ActionContext(robot, db, upper, np.asarray(scene.target.position_in_world_m, dtype=float),
                         joint_drive(cfg), WholeBodyParams(), gait, body, walking.arm_cycle if walking else None,
                         scene.target.approach_in_world)


@dataclass
class ExecutedRun:
    """What was streamed, phase by phase, and what the closed loop did."""

    phases: list[tuple[Phase, StreamReport, TimeScaling]] = field(default_factory=list)
    planned_placement: planner.Placement | None = None
    measured_placement: planner.Placement | None = None
    source: str = ""
    replanned: bool = False
    replan_note: str = ""
    stand_root_z_m: float | None = None  # the root's height where the last stand-up put it (None: as planned)
    skipped: str = ""  # why a planned phase was not streamed at all (the run is then not complete)

    @property
    def completed(self) -> bool:
        return bool(self.phases) and all(r.completed for _, r, _ in self.phases) and not self.skipped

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
               hooks: StreamHooks | None = None, footsteps: np.ndarray | None = None,
               feedforward: bool = True) -> ExecutedRun:
    """Stream ``motion`` phase by phase on ``bus``; with a ``source`` and a ``context``, close the loop: walk the
    planned ``footsteps`` in legs of WALK_LEG_STEPS, each laid from where the feet were measured to be, stand up
    where the robot is, and re-plan the action there. ``stream(bus, trajectory, log, on_exit, hooks)`` plays one
    servo trajectory. With ``feedforward``, each phase's goals carry the servos' sag under the motion's load
    (:mod:`blendwalk.compliance`, with the gains the servos report at the start)."""
    run = ExecutedRun()
    stiffness = read_stiffness(bus, cfg) if feedforward else None
    if log is not None and stiffness is not None:
        log.write("/events", {"t_s": 0.0, "kind": "feedforward", "data": {
            "share": COMPENSATION_SHARE, "kp_nm_per_rad": {n: round(float(k), 3) for n, k, ok in zip(
                cfg.robot.joint_names, stiffness.kp_nm_per_rad, stiffness.known, strict=True) if ok}}})

    odometry = source if isinstance(source, LegOdometry) else None
    lag_s = 0.0 if stiffness is not None else servo_lag_s(cfg)  # the feed-forward's back-EMF term takes the lag

    def streamed(ph: Phase, on_exit: str = "hold") -> bool:
        return _stream_phase(bus, cfg, ph, log, stream, on_exit, hooks, run, stiffness,
                             None if odometry is None else lambda times: odometry.expect(
                                 times, soles_down(sole_positions(cfg.robot, ph.q_rad, ph.root_in_world)[:, :, 2]), lag_s))

    phases = split_at_handover(motion)
    if (len(phases) == 2 and source is not None and context is not None and context.gait is not None
            and cfg.robot.legged and footsteps is not None and len(footsteps) > 2):
        if not _walk_in_legs(bus, cfg, motion, phases[0], footsteps, source, context, run, log, streamed):
            return run
        phases = phases[1:]
    for k, phase in enumerate(phases):
        last = k == len(phases) - 1
        if phase.name == "action" and run.phases and source is not None and context is not None:
            closed = _closed_loop(bus, cfg, phase, source, context, run, log, streamed)
            if closed is None:  # a corrective walk stopped, or the action cannot be run from where the robot is
                return run
            phase = closed
        if not streamed(phase, cfg.servo_map.bus.on_exit if last else "hold"):
            break
    return run


def _stream_phase(bus: DynamixelBus, cfg: RobotConfig, phase: Phase, log: TrajectoryLog | None,
                  stream: Callable[[DynamixelBus, Any, TrajectoryLog | None, str, StreamHooks | None], StreamReport],
                  on_exit: str, hooks: StreamHooks | None, run: ExecutedRun,
                  stiffness: ServoStiffness | None = None,
                  before_streaming: Callable[[np.ndarray], None] | None = None) -> bool:
    """Map one phase to servo units and stream it (its goals with the servos' sag fed forward when ``stiffness`` is
    given: the legs, :func:`blendwalk.compliance.compensated_goals`), after ``before_streaming`` is told its times as
    streamed; True when it completed. The run keeps the phase as planned: the body is judged against the plan."""
    goals = phase.q_rad if stiffness is None else \
        compensated_goals(cfg, stiffness, phase.t_s, phase.q_rad, phase.root_in_world)
    trajectory, scaling = to_servo_trajectory(phase.t_s, goals, cfg.robot.joint_names, cfg.servo_map)
    if log is not None:
        offset = np.abs(goals - phase.q_rad)
        j = int(np.argmax(offset.max(axis=0)))
        log.write("/events", {"t_s": 0.0, "kind": "phase", "data": {
            "name": phase.name, "samples": len(phase.t_s), "duration_s": float(phase.t_s[-1] - phase.t_s[0]),
            "stretch": scaling.stretch, "limit": scaling.describe(),
            "feedforward_max_rad": round(float(offset[:, j].max()), 4),
            "feedforward_joint": cfg.robot.joint_names[j] if stiffness is not None else ""}})
    if before_streaming is not None:  # (the phase's times as streamed: the servo mapping may have stretched them)
        before_streaming((phase.t_s - phase.t_s[0]) * scaling.stretch)
    report = stream(bus, trajectory, log, on_exit, hooks)
    run.phases.append((phase, report, scaling))
    return report.completed


WALK_LEG_STEPS = 5  # the walk is streamed in legs of this many steps, each laid from the measured feet
LEG_CLEARANCE_FALLBACK_SHARE = 0.5  # a leg that cannot keep the plans' clearance from a drifted stance keeps this share
MAX_CORRECTIONS = 2  # corrective walks tried when the action cannot be planned from where the robot stands
REPLAN_CLEARANCE_FALLBACK_SHARE = 0.5  # an action not re-planned at the full clearance is tried at this share
AS_PLANNED_MAX_DRIFT_M = 0.05  # farther than this from its placement, an action not re-planned is not run at all
# corrective steps keep the plans' clearance: next to the obstacle an action reaches around, a body that already
# drifted sways into it (measured in the twin with half of it), so none is made there and the action runs as planned
CORRECTION_CLEARANCE_SHARE = 1.0


def feet_on_floor(robot: planner.Robot, q: np.ndarray, root_in_world: np.ndarray) -> list[tuple[float, float, float]]:
    """(x, y, heading) of each sole (left, right) in posture ``q`` with the root at ``root_in_world``."""
    poses = robot.tree.fk(q, root_in_world)
    out = []
    for leg in robot.legs.values():
        T = poses[leg.sole_link]
        out.append((float(T[0, 3]), float(T[1, 3]), math.atan2(float(T[1, 0]), float(T[0, 0]))))
    return out


def _walk_in_legs(bus: DynamixelBus, cfg: RobotConfig, motion: PlannedMotion, planned_walk: Phase,
                  footsteps: np.ndarray, source: PlacementSource, context: ActionContext, run: ExecutedRun,
                  log: TrajectoryLog | None, stream_phase: Callable[[Phase], bool]) -> bool:
    """The planned footsteps walked in legs, then the stand-up where the robot is; False when a leg stopped or
    could not be laid (the robot then holds where it stands)."""
    robot = cfg.robot
    assert context.gait is not None
    steps = [planner.Footstep("left" if int(side) == 0 else "right", float(x), float(y), float(yaw), float(t))
             for side, x, y, yaw, t in footsteps]
    q_upper = planned_walk.q_rad[0]
    stand_height = float(planned_walk.root_in_world[-1][2, 3])
    j, walk = 2, None
    while j < len(steps):
        n = WALK_LEG_STEPS if len(steps) - (j + WALK_LEG_STEPS) > 2 else len(steps) - j
        feet = _measured_feet(bus, cfg, source)
        leg = None
        for share in (1.0, LEG_CLEARANCE_FALLBACK_SHARE, 0.0):  # a leg laid from a drifted stance may pass closer
            try:
                leg = walk_leg(robot, feet, steps[j:j + n], q_upper, context.gait, context.arm_cycle,
                               context.body_checker, share * context.params.clearance_m, context.drive)
                break
            except planner.PlannerError as exc:
                why = str(exc)
        if leg is None and walk is None:
            run.replan_note = f"the walk could not start: {why}"
            _log_note(log, run.replan_note)
            return False
        if leg is None:  # the robot stands in double support: it stands up here, the closed loop steps on from here
            _log_note(log, f"the last {len(steps) - j} planned steps could not be laid from where the feet are "
                           f"({why}); standing up after {j - 2} steps")
            break
        walk = leg
        if not stream_phase(Phase("walk", *walk_samples(walk))):
            return False
        j += n
    assert walk is not None
    measured = source.measure()
    base = robot.base_pose(measured.x_m, measured.y_m, measured.yaw_rad)
    base[2, 3] = stand_height
    try:
        t, q, roots = stand_up(robot, walk, motion.q_rad[np.searchsorted(motion.times_s, motion.handover_t_s)],
                               base, context.drive)
    except planner.PlannerError as exc:
        run.replan_note = f"the robot cannot stand up where the walk ended: {exc}"
        _log_note(log, run.replan_note)
        return False
    run.stand_root_z_m = float(roots[-1][2, 3])
    return stream_phase(Phase("stand", t, q, roots))


def _measured_feet(bus: DynamixelBus, cfg: RobotConfig, source: PlacementSource) -> list[tuple[float, float, float]]:
    """The soles on the floor now: the measured root through the present posture (its height does not matter)."""
    m = source.measure()
    return feet_on_floor(cfg.robot, _present_posture(bus, cfg), cfg.robot.base_pose(m.x_m, m.y_m, m.yaw_rad))


def _log_note(log: TrajectoryLog | None, note: str) -> None:
    if log is not None:
        log.write("/events", {"t_s": 0.0, "kind": "closed_loop", "data": {"note": note}})


def _closed_loop(bus: DynamixelBus, cfg: RobotConfig, planned: Phase, source: PlacementSource,
                 context: ActionContext, run: ExecutedRun, log: TrajectoryLog | None,
                 stream_phase: Callable[[Phase], bool]) -> Phase | None:
    """The action re-planned where the robot stands; when it cannot be, corrective steps toward the planned
    placement first (at most MAX_CORRECTIONS); the action as planned (the legs as they stand) when nothing works and
    the robot stands within AS_PLANNED_MAX_DRIFT_M of its placement. None when a corrective walk stopped (a fault)
    or the action is not run (``run.skipped`` says why)."""
    robot = cfg.robot
    run.planned_placement = planar_of(planned.root_in_world[0])
    first = None
    for attempt in range(MAX_CORRECTIONS + 1):
        measured = source.measure()
        first = first or measured
        q_now = _present_posture(bus, cfg)
        # where the root is over the soles as the legs stand now (their sag leans the body): the action is re-planned
        # from that pose; the height the robot stood up to without legs (lower than planned where the soles stand wide)
        base = root_over_soles(robot, q_now, measured) if robot.legged else None
        if base is None:
            base = robot.base_pose(measured.x_m, measured.y_m, measured.yaw_rad)
            base[2, 3] = run.stand_root_z_m if run.stand_root_z_m is not None else planned.root_in_world[0][2, 3]
        # the full clearance first; then half of it: the action as planned, the fallback, would pass closer still
        for share in (1.0, REPLAN_CLEARANCE_FALLBACK_SHARE):
            params = replace(context.params, clearance_m=share * context.params.clearance_m)
            timed = plan_action_at(robot, context.database, context.upper_checker, context.target_in_world_m, base,
                                   q_now, context.drive, params, approach_in_world=context.approach_in_world)
            if timed.plan.success:
                break
        _log_placement(log, source.name, run.planned_placement, measured, timed.plan.success, attempt)
        if timed.plan.success:
            run.measured_placement, run.source, run.replanned = first, source.name, True
            drift = run.drift
            run.replan_note = (f"re-planned from where the robot stands ({source.name})"
                               + (f" after {attempt} corrective walk(s)" if attempt else "")
                               + (f" at {params.clearance_m * 1000:.0f} mm clearance" if share < 1.0 else "")
                               + (f": the walk ended {drift[0] * 1000:.0f} mm / {drift[1]:.1f} deg from the planned "
                                  "placement" if drift else ""))
            return Phase("action", timed.t_s, timed.q, np.repeat(base[None], len(timed.t_s), axis=0))
        if attempt == MAX_CORRECTIONS or context.gait is None or not robot.legged:
            break
        p = run.planned_placement
        root_now = robot.base_pose(measured.x_m, measured.y_m, measured.yaw_rad)
        root_now[2, 3] = base[2, 3]
        try:
            walk = corrective_walk(robot, feet_on_floor(robot, q_now, root_now), q_now, (p.x_m, p.y_m, p.yaw_rad),
                                   context.gait, context.drive, context.body_checker,
                                   CORRECTION_CLEARANCE_SHARE * context.params.clearance_m, root_now)
        except planner.PlannerError as exc:
            run.replan_note = f"no corrective walk ({exc})"
            break
        if not stream_phase(Phase("correction", walk.t_s, walk.q, walk.root_in_world)):
            return None
        run.stand_root_z_m = float(walk.root_in_world[-1][2, 3])
    run.measured_placement, run.source = first, source.name
    why = run.replan_note or f"not re-planned ({timed.plan.reason})"
    p = run.planned_placement
    off_m = math.hypot(measured.x_m - p.x_m, measured.y_m - p.y_m)  # where it stands now, after any correction
    if off_m > AS_PLANNED_MAX_DRIFT_M:
        run.replan_note = why
        run.skipped = (f"the action was not run: the robot stands {off_m * 1000:.0f} mm from the planned placement "
                       f"(more than {AS_PLANNED_MAX_DRIFT_M * 1000:.0f} mm) and it could not be re-planned there")
        if log is not None:
            log.write("/events", {"t_s": 0.0, "kind": "phase_skipped", "data": {"name": "action", "why": run.skipped}})
        return None
    run.replan_note = why + ": the action as planned, the legs as they stand"
    q = planned.q_rad.copy()
    legs = sorted(j for leg in robot.legs.values() for j in leg.q_indices)
    q[:, legs] = _present_posture(bus, cfg)[legs]  # the planned stance's legs would shift the body where it stands
    return Phase(planned.name, planned.t_s, q, planned.root_in_world)


def root_over_soles(robot: planner.Robot, q: np.ndarray, placement: planner.Placement) -> np.ndarray | None:
    """The root's pose in the world with both soles flat on the floor in posture ``q`` (the servos' present angles)
    and its floor placement ``placement``: its height and tilt are the legs' (what their joints give under the load
    leans the body), its position and heading on the floor the placement's. None without two legs."""
    if len(robot.legs) != 2:
        return None
    poses = robot.tree.fk(q)  # root frame
    tilts, heights = [], []
    for leg in robot.legs.values():
        R_sole, p_sole = poses[leg.sole_link][:3, :3], poses[leg.sole_link][:3, 3]
        R_root = R_sole.T  # the root's orientation in the sole's (floor-aligned) frame
        tilts.append(R_root)
        heights.append(-(R_root @ p_sole)[2])
    R = tilts[0] + tilts[1]
    u, _, vt = np.linalg.svd(R)  # the mean of the two rotations
    R = u @ vt
    yaw_now = math.atan2(R[1, 0], R[0, 0])
    c, s = math.cos(placement.yaw_rad - yaw_now), math.sin(placement.yaw_rad - yaw_now)
    T = np.eye(4)
    T[:3, :3] = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ R
    T[:3, 3] = (placement.x_m, placement.y_m, float(np.mean(heights)))
    return T


def _log_placement(log: TrajectoryLog | None, source: str, planned: planner.Placement, measured: planner.Placement,
                   replanned: bool, attempt: int) -> None:
    if log is not None:
        log.write("/events", {"t_s": 0.0, "kind": "placement", "data": {
            "source": source, "planned": [planned.x_m, planned.y_m, planned.yaw_rad],
            "measured": [measured.x_m, measured.y_m, measured.yaw_rad], "replanned": replanned,
            "corrective_walks_before": attempt}})
