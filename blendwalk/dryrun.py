"""Running a joint trajectory on a bus: the simulated one (dry run) or a real port, with a log."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

import planner
import sim
from drivers import Clock, DynamixelBus, Item, ManualClock, ServoLimits, Streamer, StreamHooks, StreamReport
from planner.locomotion.walking_pattern import Gait
from retarget.servo_map import ServoMap
from retarget.servo_mapping import ServoTrajectory, TimeScaling, to_servo_trajectory

from .body_log import write_body
from .config import RobotConfig
from .execution import ExecutedRun, action_context, run_phases
from .log import TrajectoryLog, write_footsteps
from .physics import BodyVerdict, PlannedMotion, build_twin, judge
from .placement import PlacementSource, TwinPlacement, odometry_for_plan

__all__ = ["servo_limits", "DryRunResult", "stream_to_bus", "dry_run", "dry_run_plan", "plan_message", "limb_groups",
           "sim_session", "goal_violations"]

DEFAULT_RATE_HZ = 100.0


def servo_limits(servo_map: ServoMap) -> list[ServoLimits]:
    """Tick limits of every servo from the servo map (position limits and velocity limit)."""
    out = []
    for s in servo_map.servos:
        a, b = s.rad_to_tick(s.min_position_rad), s.rad_to_tick(s.max_position_rad)
        out.append(ServoLimits(s.id, min(a, b), max(a, b), s.max_velocity_rad_s / s.model.rad_per_tick))
    return out


@dataclass(frozen=True)
class DryRunResult:
    report: StreamReport
    trajectory: ServoTrajectory | None  # the one streamed (None for a run in phases: see ``run``)
    scaling: TimeScaling  # the largest of its phases'
    limit_violations: int  # goals the (simulated) servos received outside limits or above the velocity limit
    twin: sim.PhysicsTwin | None = None  # the body behind the bus, with what it did (its trace)
    run: ExecutedRun | None = None  # phase by phase, and what the closed loop at the hand-over did


def _hooks(log: TrajectoryLog | None, t0: float) -> StreamHooks:
    if log is None:
        return StreamHooks()

    def command(t: float, goals: Mapping[int, int]) -> None:
        log.write("/joint_commands", {"t_s": t - t0, "goals": {str(k): int(v) for k, v in goals.items()}},
                  log.stamp(t - t0))

    def state(t: float, servos: Mapping[int, Mapping[Item, int]]) -> None:
        log.write("/joint_states", {"t_s": t - t0, "servos": {str(k): {i.value: int(v) for i, v in row.items()}
                                                              for k, row in servos.items()}}, log.stamp(t - t0))

    def event(t: float, kind: str, data: Mapping[str, Any]) -> None:
        log.write("/events", {"t_s": t - t0, "kind": kind, "data": json_safe(data)}, log.stamp(t - t0))

    return StreamHooks(command, state, event)


def json_safe(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


def _chained(*hooks: StreamHooks | None) -> StreamHooks:
    """One StreamHooks calling each of ``hooks`` in turn."""
    hs = [h for h in hooks if h is not None]

    def fan(name: str) -> Any:
        fns = [getattr(h, name) for h in hs if getattr(h, name) is not None]
        if not fns:
            return None

        def call(*args: Any) -> None:
            for fn in fns:
                fn(*args)
        return call

    return StreamHooks(fan("on_command"), fan("on_state"), fan("on_event"))


def stream_to_bus(bus: DynamixelBus, trajectory: ServoTrajectory, servo_map: ServoMap, log: TrajectoryLog | None,
                  clock: Clock | None = None, rate_hz: float = DEFAULT_RATE_HZ, on_exit: str | None = None,
                  extra_hooks: StreamHooks | None = None, t0: float | None = None) -> StreamReport:
    """Play one servo trajectory with the streamer, into ``log`` (times from ``t0``, default: now); ``on_exit``
    overrides the servo map's (``hold`` between the phases of one run)."""
    if log is not None:  # what the review needs to name joints and check limits
        log.write("/events", {"t_s": 0.0, "kind": "servo_map", "data": {
            "rate_hz": rate_hz, "servos": [{"id": s.id, "joint": s.joint, "model": s.model.name,
                                            "min_tick": lim.min_tick, "max_tick": lim.max_tick,
                                            "max_ticks_per_s": lim.max_ticks_per_s,
                                            "rad_per_tick": s.model.rad_per_tick}
                                           for s, lim in zip(servo_map.servos, servo_limits(servo_map), strict=True)]}})
    start = t0 if t0 is not None else (clock.now() if clock is not None else 0.0)
    streamer = Streamer(bus, servo_limits(servo_map), rate_hz, clock=clock, on_exit=on_exit or servo_map.bus.on_exit,
                        on_fault=servo_map.bus.on_fault, hooks=_chained(_hooks(log, start), extra_hooks),
                        state_items=(Item.PRESENT_POSITION, Item.PRESENT_VELOCITY, Item.PRESENT_CURRENT,
                                     Item.PRESENT_TEMPERATURE)
                        if all(bus.table(s.id).has(Item.PRESENT_CURRENT) for s in servo_map.servos)
                        else (Item.PRESENT_POSITION, Item.PRESENT_TEMPERATURE))
    return streamer.play(trajectory)


@contextlib.contextmanager
def sim_session(servo_map: ServoMap, twin: sim.PhysicsTwin | None, name: str, p_gain: int | None = None,
                faults: sim.Faults | None = None) -> Iterator[tuple[DynamixelBus, ManualClock, sim.SimBus]]:
    """A simulated bus with the servo map's servos (driving ``twin`` when given) in simulated time, and the driver's
    bus open on it through the real SDK. ``p_gain``: every X-series servo's Position P Gain instead of its default
    (a stiffer or softer servo than the model: a robustness check); ``faults``: what the bus injects (times in
    simulated seconds from the start)."""
    clock = ManualClock()
    simbus = sim.SimBus([(s.id, s.model.name) for s in servo_map.servos], servo_map.bus.protocol,
                        servo_map.bus.baud_rate, clock=clock, body=twin)
    if faults is not None:
        simbus.faults = faults
    if p_gain is not None:
        for servo in simbus.servos.values():
            if servo.table.has(Item.POSITION_P_GAIN):
                servo.write_item(Item.POSITION_P_GAIN, int(p_gain))
    url = sim.register(name, simbus)
    bus = DynamixelBus(url, servo_map.bus.protocol, servo_map.bus.baud_rate,
                       models={s.id: s.model.name for s in servo_map.servos}).open()
    try:
        yield bus, clock, simbus
    finally:
        bus.close()
        sim.unregister(name)


def goal_violations(simbus: sim.SimBus, servo_map: ServoMap, rate_hz: float) -> int:
    """Goals the simulated servos received outside their limits or above their velocity limit."""
    limits = {lim.id: lim for lim in servo_limits(servo_map)}
    violations = 0
    last: dict[int, int] = {}
    for _, dxl_id, goal in simbus.goal_log:
        lim = limits[dxl_id]
        if not lim.min_tick <= goal <= lim.max_tick:
            violations += 1
        if dxl_id in last and abs(goal - last[dxl_id]) > max(1, int(lim.max_ticks_per_s / rate_hz)):
            violations += 1
        last[dxl_id] = goal
    return violations


def dry_run(times_s: np.ndarray, q: np.ndarray, joint_names: Sequence[str], servo_map: ServoMap,
            log: TrajectoryLog | None = None, rate_hz: float = DEFAULT_RATE_HZ, name: str = "dryrun",
            twin: sim.PhysicsTwin | None = None) -> DryRunResult:
    """Stream one trajectory to a simulated bus holding the servo map's servos, in simulated time; with ``twin``
    the servos drive its body (see :mod:`blendwalk.physics`)."""
    trajectory, scaling = to_servo_trajectory(times_s, q, joint_names, servo_map)
    with sim_session(servo_map, twin, name) as (bus, clock, simbus):
        report = stream_to_bus(bus, trajectory, servo_map, log, clock, rate_hz)
    return DryRunResult(report, trajectory, scaling, goal_violations(simbus, servo_map, rate_hz), twin)


def limb_groups(robot: planner.Robot) -> dict[str, list[str]]:
    """The robot's joints by limb ("left arm", "right leg", "head", ...), for pictures that group them."""
    groups = {f"{name} arm": list(a.joint_names) for name, a in robot.arms.items()}
    groups.update({f"{name} leg": list(leg.joint_names) for name, leg in robot.legs.items()})
    grouped = {j for js in groups.values() for j in js}
    rest = [j for j in robot.joint_names if j not in grouped]
    if rest:
        groups["head and the rest" if robot.head is not None else "other"] = rest
    return groups


def plan_message(summary: Mapping[str, Any], motion: PlannedMotion) -> dict[str, Any]:
    """The ``/plan`` message: the plan's summary, its joints (and their limbs), times and angles, root poses,
    hand-over time, and the planned root and hand paths at 20 Hz (for the review's planned-versus-simulated
    picture)."""
    robot = motion.robot
    every = max(1, int(round(0.05 / max(float(np.median(np.diff(motion.times_s))), 1e-3)))) \
        if len(motion.times_s) > 1 else 1
    eef = robot.arm(motion.arm).end_effector_link
    ks = range(0, len(motion.times_s), every)
    hand = [robot.tree.fk(motion.q_rad[k], motion.root_in_world[k])[eef, :3, 3] for k in ks]
    return {"summary": json_safe(dict(summary)), "joint_names": list(robot.joint_names), "limbs": limb_groups(robot),
            "times_s": [float(t) for t in motion.times_s], "q_rad": [[float(v) for v in row] for row in motion.q_rad],
            "root_in_world": [[round(float(v), 6) for v in T.ravel()] for T in motion.root_in_world],
            "handover_t_s": float(motion.handover_t_s),
            "target_m": None if motion.scene is None else [float(v) for v in motion.scene.target.position_in_world_m],
            "planned_track": {"t_s": [round(float(motion.times_s[k]), 4) for k in ks],
                              "root_xy": [[round(float(motion.root_in_world[k][0, 3]), 4),
                                           round(float(motion.root_in_world[k][1, 3]), 4)] for k in ks],
                              "hand_m": [[round(float(v), 4) for v in h] for h in hand]}}


def dry_run_plan(cfg: RobotConfig, motion: PlannedMotion, footsteps: np.ndarray, log_path: Path,
                 summary: Mapping[str, Any], rate_hz: float = DEFAULT_RATE_HZ, physics: bool = True,
                 name: str = "dryrun", placement_from: str = "twin", p_gain: int | None = None,
                 faults: sim.Faults | None = None, feedforward: bool = True) -> tuple[DryRunResult, BodyVerdict | None]:
    """Dry-run a plan on the simulated bus — with the physics twin's body behind it unless ``physics`` is False —
    into an MCAP log, in phases: after the walk the action is re-planned where the robot stands, measured from
    ``placement_from`` ("twin", "odometry" or "none"), with ``faults`` injected by the bus, and with the servos' sag
    fed forward unless ``feedforward`` is False; returns the run and the body's verdict."""
    if placement_from not in ("twin", "odometry", "none"):
        raise ValueError(f"placement_from must be twin, odometry or none, got {placement_from!r}")
    twin = build_twin(cfg, motion) if physics else None
    gait = summary.get("gait") if isinstance(summary.get("gait"), dict) else None
    odometry = odometry_for_plan(cfg, footsteps, gait) if placement_from == "odometry" else None
    source: PlacementSource | None = odometry if odometry is not None else (
        TwinPlacement(twin) if twin is not None and placement_from == "twin" else None)
    context = action_context(cfg, motion.scene, Gait(**gait) if gait else None) \
        if source is not None and motion.scene is not None else None
    hooks = StreamHooks(on_state=odometry.on_state, on_event=odometry.on_event) if odometry is not None else None
    with TrajectoryLog(log_path) as log:
        log.write("/plan", plan_message(summary, motion), log.stamp(0.0))
        write_footsteps(log, footsteps)
        with sim_session(cfg.servo_map, twin, name, p_gain, faults) as (bus, clock, simbus):

            def stream(b: DynamixelBus, trajectory: Any, lg: TrajectoryLog | None, on_exit: str,
                       extra: StreamHooks | None) -> StreamReport:
                return stream_to_bus(b, trajectory, cfg.servo_map, lg, clock, rate_hz, on_exit, extra, t0=0.0)

            run = run_phases(bus, cfg, motion, log, stream, source, context, hooks, footsteps, feedforward)
        result = DryRunResult(run.report, None, max((s for _, _, s in run.phases), key=lambda s: s.stretch),
                              goal_violations(simbus, cfg.servo_map, rate_hz), twin, run)
        verdict = None
        if twin is not None:
            executed = run.executed_motion(motion.robot, motion.scene)
            verdict = judge(executed, twin, float(executed.times_s[0]), 1.0, run)
            write_body(log, twin, executed, footsteps, verdict)
    return result, verdict
