"""The dry run's body: a physics twin behind the simulated bus for a plan, and the verdict on what the body did.

:func:`build_twin` puts the robot's MuJoCo body in the plan's scene at the plan's first
posture and placement (its soles on the floor), each joint driven by a model of its
servo. After the dry run, :func:`judge` compares what the body did with what the plan
said: whether it fell (torso below 60 % of its height at the start, or tilted more than
45°), the placement error at the hand-over and at the end, foot slip, the hand's error at
the stroke (press, reach, pour) or the pointing ray's miss angle (point), every contact
with the scene (told apart from the target contact a press or a reach intends), joint
tracking error and torque saturation.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

import planner
import sim

from .config import RobotConfig

__all__ = ["PlannedMotion", "BodyVerdict", "build_twin", "judge", "FALL_HEIGHT_SHARE", "FALL_TILT_DEG",
           "STROKE_WINDOW_S", "format_verdict", "verdict_from_dict"]

FALL_HEIGHT_SHARE = 0.6  # fell: the root below this share of its height at the start...
FALL_TILT_DEG = 45.0  # ...or tilted more than this
STROKE_WINDOW_S = 0.25  # the hand's error is its smallest within this much of the executed stroke time
_STANCE_MIN_SAMPLES = 5  # a foot's floor contact shorter than this many records is not a stance
_WORST = 3  # joints named in the verdict's tracking and saturation figures
_SATURATED_DUTY = 0.999


@dataclass(frozen=True)
class PlannedMotion:
    """What a plan says the robot does: joint angles in the robot's order, root poses, the hand-over time."""

    robot: planner.Robot
    scene: planner.Scene | None
    times_s: np.ndarray  # (N,)
    q_rad: np.ndarray  # (N, n_q), the robot's joint order
    root_in_world: np.ndarray  # (N, 4, 4)
    handover_t_s: float

    @property
    def arm(self) -> str:
        if self.scene is not None and self.scene.target.arm:
            return self.scene.target.arm
        return next(iter(self.robot.arms))


def _planar(T: np.ndarray) -> tuple[float, float, float]:
    return float(T[0, 3]), float(T[1, 3]), math.atan2(float(T[1, 0]), float(T[0, 0]))


def _wrap_deg(a_rad: float) -> float:
    return abs(math.degrees((a_rad + math.pi) % (2 * math.pi) - math.pi))


def build_twin(cfg: RobotConfig, motion: PlannedMotion) -> sim.PhysicsTwin:
    """The body of ``cfg``'s robot in the plan's scene, at the plan's first posture and placement."""
    servos = cfg.servo_map.servos
    motors = {s.joint: sim.motor_spec(s.model.name) for s in servos}
    body = sim.build_body(cfg.robot, motors, motion.scene)
    q0 = motion.q_rad[0]
    root0 = sim.on_the_floor(cfg.robot, q0, motion.root_in_world[0])
    twin_servos = [sim.TwinServo(s.id, s.joint, s.model.name, s.zero_offset_ticks, s.direction) for s in servos]
    return sim.PhysicsTwin(body, twin_servos, q0, root0)


@dataclass
class BodyVerdict:
    """What the body did against what the plan said. Times are from the trajectory's start, as executed."""

    engine: str
    fell: bool
    fell_at_s: float | None
    placement_error_m: float | None  # at the hand-over (None without a walk)
    heading_error_deg: float | None
    end_placement_error_m: float
    end_heading_error_deg: float
    foot_slip_m: float | None
    hand_error_m: float | None  # press, reach, pour: the hand's smallest distance to the target near the stroke
    pointing_error_deg: float | None  # point: the ray's miss angle near the stroke
    target_contacts: list[dict[str, Any]] = field(default_factory=list)
    unplanned_contacts: list[dict[str, Any]] = field(default_factory=list)
    max_tracking_error_rad: float = 0.0
    worst_tracking: dict[str, float] = field(default_factory=dict)  # joint -> max |goal - present| (rad)
    saturation: dict[str, float] = field(default_factory=dict)  # joint -> share of the run at full duty
    planned_s: float = 0.0
    executed_s: float = 0.0
    # the closed loop at the hand-over: the walk's drift from the planned placement (before the re-plan), where the
    # placement was measured from, and whether the action was re-planned there
    open_loop_drift_m: float | None = None
    open_loop_heading_deg: float | None = None
    placement_source: str = ""
    replanned: bool = False

    @property
    def ok(self) -> bool:
        """The body stood and touched nothing it should not."""
        return not self.fell and not self.unplanned_contacts

    def as_dict(self) -> dict[str, Any]:
        out = asdict(self)
        out["ok"] = self.ok
        return out


def _hand_links(robot: planner.Robot, arm: str) -> set[str]:
    """The acting hand: its end-effector link and the links up to the first that carries a collision shape."""
    tree = robot.tree
    link = robot.arm(arm).end_effector_link
    bearing = {int(c) for c in robot.capsules.link}
    names = {tree.link_names[link]}
    while link > 0 and link not in bearing:
        link = tree.parent_of_link(link)
        names.add(tree.link_names[link])
    return names


def _stroke_index(motion: PlannedMotion) -> int | None:
    """The planned stroke: the sample of the action where the hand is nearest the target (point: best aimed)."""
    if motion.scene is None:
        return None
    robot, target = motion.robot, np.asarray(motion.scene.target.position_in_world_m, dtype=float)
    arm = robot.arm(motion.arm)
    act = np.nonzero(motion.times_s >= motion.handover_t_s - 1e-9)[0]
    if len(act) == 0:
        return None
    best, best_k = math.inf, int(act[0])
    for k in act:
        poses = robot.tree.fk(motion.q_rad[k], motion.root_in_world[k])
        tip = poses[arm.end_effector_link, :3, 3]
        if planner.action_spec(motion.scene.target.action).points:
            shoulder = poses[robot.shoulder_centre_link(motion.arm), :3, 3]
            score = _angle_deg(tip - shoulder, target - shoulder)
        else:
            score = float(np.linalg.norm(tip - target))
        if score < best:
            best, best_k = score, int(k)
    return best_k


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    c = float(np.dot(a, b) / max(np.linalg.norm(a) * np.linalg.norm(b), 1e-12))
    return math.degrees(math.acos(min(1.0, max(-1.0, c))))


def _foot_slip_m(trace: dict[str, np.ndarray], feet: list[int]) -> float | None:
    on = trace["feet_on_floor"]
    if not feet or on.size == 0:
        return None
    worst = 0.0
    for k, body in enumerate(feet):
        xy = trace["body_pos"][:, body, :2]
        contact = on[:, k]
        start = None
        for i in range(len(contact) + 1):
            c = bool(contact[i]) if i < len(contact) else False
            if c and start is None:
                start = i
            elif not c and start is not None:
                if i - start >= _STANCE_MIN_SAMPLES:
                    worst = max(worst, float(np.linalg.norm(xy[start:i] - xy[start], axis=1).max()))
                start = None
    return worst


def judge(motion: PlannedMotion, twin: sim.PhysicsTwin, trajectory_start_s: float, stretch: float,
          run: Any = None) -> BodyVerdict:
    """The verdict on a dry run: ``trajectory_start_s`` is when the trajectory's first sample was streamed (the
    twin's clock), ``stretch`` the servo mapping's uniform re-timing (plan time -> executed time). With ``run`` (a
    :class:`blendwalk.execution.ExecutedRun`), the closed loop at the hand-over is reported too: the open-loop
    drift, where the placement was measured from, whether the action was re-planned; ``motion`` is then the
    motion as executed, on the twin's clock."""
    import mujoco

    tr = twin.trace.arrays()
    if len(tr["t_s"]) == 0:
        raise ValueError("the twin recorded nothing: was the dry run streamed?")
    t = tr["t_s"]
    robot = motion.robot
    t0_plan = float(motion.times_s[0])

    def executed(tau: float) -> float:
        return trajectory_start_s + (tau - t0_plan) * stretch

    def sample_at(time_s: float) -> int:
        return int(np.clip(np.searchsorted(t, time_s), 0, len(t) - 1))

    roots = tr["root_in_world"]
    z0 = float(roots[0, 2, 3])
    tilt = np.degrees(np.arccos(np.clip(roots[:, 2, 2], -1.0, 1.0)))
    down = np.nonzero((roots[:, 2, 3] < FALL_HEIGHT_SHARE * z0) | (tilt > FALL_TILT_DEG))[0] if robot.legged \
        else np.zeros(0, dtype=int)
    fell = bool(down.size)
    fell_at = float(t[down[0]] - trajectory_start_s) if fell else None

    def placement_error(tau: float, k_twin: int) -> tuple[float, float]:
        k_plan = int(np.clip(np.searchsorted(motion.times_s, tau), 0, len(motion.times_s) - 1))
        px, py, pyaw = _planar(motion.root_in_world[k_plan])
        sx, sy, syaw = _planar(roots[k_twin])
        return float(math.hypot(sx - px, sy - py)), _wrap_deg(syaw - pyaw)

    walked = motion.handover_t_s > t0_plan + 1e-9
    hand_pe = hand_he = None
    if walked:
        hand_pe, hand_he = placement_error(motion.handover_t_s, sample_at(executed(motion.handover_t_s)))
    end_pe, end_he = placement_error(float(motion.times_s[-1]), len(t) - 1)

    hand_error = pointing_error = None
    stroke = _stroke_index(motion)
    if stroke is not None and motion.scene is not None:
        target = np.asarray(motion.scene.target.position_in_world_m, dtype=float)
        t_s = executed(float(motion.times_s[stroke]))
        window = np.nonzero(np.abs(t - t_s) <= STROKE_WINDOW_S)[0]
        if window.size == 0:
            window = np.array([sample_at(t_s)])
        arm = robot.arm(motion.arm)
        tip_body = twin.body.body_of_link[robot.tree.link_names[arm.end_effector_link]]
        shoulder_body = twin.body.body_of_link[robot.tree.link_names[robot.shoulder_centre_link(motion.arm)]]
        tips = tr["body_pos"][window, tip_body]
        if planner.action_spec(motion.scene.target.action).points:
            shoulders = tr["body_pos"][window, shoulder_body]
            pointing_error = min(_angle_deg(tp - sh, target - sh) for tp, sh in zip(tips, shoulders, strict=True))
        else:
            hand_error = float(np.linalg.norm(tips - target, axis=1).min())

    hand = _hand_links(robot, motion.arm)
    action = motion.scene.target.action if motion.scene is not None else ""
    target_contacts: list[dict[str, Any]] = []
    unplanned: list[dict[str, Any]] = []
    for ev in twin.trace.contacts:
        row = ev.as_dict()
        row["start_s"] = round(ev.start_s - trajectory_start_s, 4)
        row["end_s"] = round(ev.end_s - trajectory_start_s, 4)
        intended = (bool(action) and planner.action_spec(action).contact and ev.target and ev.link in hand
                    and ev.start_s >= executed(motion.handover_t_s) - 1e-9)
        (target_contacts if intended else unplanned).append(row)

    err = np.abs(tr["goal_rad"] - tr["q_rad"])
    after = t >= trajectory_start_s
    err_run = err[after] if after.any() else err
    per_joint = err_run.max(axis=0)
    order = np.argsort(per_joint)[::-1][:_WORST]
    sat = (np.abs(tr["duty"]) >= _SATURATED_DUTY).mean(axis=0)
    sat_order = [i for i in np.argsort(sat)[::-1][:_WORST] if sat[i] > 0]
    feet = [twin.body.body_of_link[f] for f in twin.body.foot_links]
    drift = run.drift if run is not None else None
    return BodyVerdict(
        open_loop_drift_m=None if drift is None else drift[0], open_loop_heading_deg=None if drift is None else drift[1],
        placement_source=run.source if run is not None else "", replanned=bool(run.replanned) if run else False,
        engine=f"mujoco {mujoco.__version__}", fell=fell, fell_at_s=fell_at,
        placement_error_m=hand_pe, heading_error_deg=hand_he, end_placement_error_m=end_pe,
        end_heading_error_deg=end_he, foot_slip_m=_foot_slip_m(tr, feet) if robot.legged else None,
        hand_error_m=hand_error, pointing_error_deg=pointing_error, target_contacts=target_contacts,
        unplanned_contacts=unplanned, max_tracking_error_rad=float(per_joint.max()),
        worst_tracking={robot.joint_names[i]: round(float(per_joint[i]), 4) for i in order},
        saturation={robot.joint_names[i]: round(float(sat[i]), 3) for i in sat_order},
        planned_s=float(motion.times_s[-1] - t0_plan), executed_s=float(t[-1] - trajectory_start_s))


def format_verdict(v: BodyVerdict) -> str:
    """The verdict in a few lines, the way a person reads it."""
    def mm(x: float | None) -> str:
        return "n/a" if x is None else f"{x * 1000:.1f} mm"

    def deg(x: float | None) -> str:
        return "n/a" if x is None else f"{x:.1f}°"

    head = (f"FELL at {v.fell_at_s:.2f} s" if v.fell else "stood") + (
        f", {len(v.unplanned_contacts)} unplanned contact(s)" if v.unplanned_contacts else ", no unplanned contact")
    lines = [f"body ({v.engine}): {head}; ran {v.executed_s:.1f} s for {v.planned_s:.1f} s planned",
             f"  placement error at the hand-over {mm(v.placement_error_m)} / {deg(v.heading_error_deg)}, at the end "
             f"{mm(v.end_placement_error_m)} / {deg(v.end_heading_error_deg)}; foot slip {mm(v.foot_slip_m)}"]
    if v.open_loop_drift_m is not None:
        lines.append(f"  the walk ended {mm(v.open_loop_drift_m)} / {deg(v.open_loop_heading_deg)} from the planned "
                     f"placement ({v.placement_source}); the action was "
                     + ("re-planned from there" if v.replanned else "not re-planned (as planned)"))
    if v.hand_error_m is not None:
        lines.append(f"  hand to target at the stroke: {mm(v.hand_error_m)}"
                     + (f"; touched the target {len(v.target_contacts)} time(s)" if v.target_contacts else ""))
    if v.pointing_error_deg is not None:
        lines.append(f"  pointing ray misses the target by {deg(v.pointing_error_deg)}")
    for c in v.unplanned_contacts[:5]:
        lines.append(f"  contact: {c['link']} with {c['other']} at {c['start_s']:.2f}-{c['end_s']:.2f} s, "
                     f"{c['max_depth_mm']:.1f} mm deep, {c['max_force_n']:.1f} N")
    if len(v.unplanned_contacts) > 5:
        lines.append(f"  ... and {len(v.unplanned_contacts) - 5} more contacts (see the log)")
    worst = ", ".join(f"{j} {math.degrees(e):.1f}°" for j, e in v.worst_tracking.items())
    sat = ", ".join(f"{j} {share * 100:.0f} %" for j, share in v.saturation.items()) or "none"
    lines.append(f"  tracking error (worst): {worst}; at full torque: {sat}")
    return "\n".join(lines)


def verdict_from_dict(data: dict[str, Any]) -> BodyVerdict:
    """A verdict read back from a log (:meth:`BodyVerdict.as_dict`); fields it does not know are ignored."""
    known = {f for f in BodyVerdict.__dataclass_fields__}
    return BodyVerdict(**{k: v for k, v in data.items() if k in known})
