"""Whole-body planning: walk to where the action can be done, then act (the coordination of paper Fig. 3).

A* unrolls the motion graph from the start placement (:mod:`planner.locomotion`). Each
node whose end placement lies within the action's reach of the target becomes a
candidate: footsteps are laid along its root path within the step limits, the robot
stands where they end, and the action planner gets that placement (q_a: the standing
posture) with a fixed expansion budget. A failed action lets the search go on; an
overall time limit ends it with a reason. The winner's footsteps are turned into leg
joint trajectories (ZMP preview control, analytic leg IK) and the action is appended,
everything resampled to one fixed rate.

Executable timing (given the joints' drives, :class:`planner.model.drive.JointDrive`): the
walk is made with a gait the joints can follow (:mod:`planner.locomotion.gait`) and, when
one walk still asks a joint for more, re-made at a longer step period, never slowed after
the fact; the robot stands up for the action, its soles where the last steps put them (the
transition to the action's base pose: the root moves, the legs follow by IK); the transition
and the action are time-parameterized under the drives' limits
(:mod:`planner.model.timing`), slower only where they need to be. The action keeps
``clearance_m`` from every obstacle (room for the servos' sag), its hand excepted at the
target's own surface.
"""

from __future__ import annotations

import math
import re
import time
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from .actions.action_db import ActionDatabase
from .actions.action_planner import BODY_FORWARD, ActionPlan, PlannerParams, plan_action, shoulder_and_reach
from .actions.action_spec import action_spec
from .actions.joint_rrt import joint_path
from .actions.metrics import approach_error_deg
from .collision.collision import CollisionChecker
from .collision.obstacles import Obstacle, SphereObstacle
from .errors import PlannerError
from .locomotion.astar import (
    ReachRegion,
    SegmentPath,
    UnrollStats,
    WalkNode,
    on_the_spot_segments,
    sideways_segments,
    unroll,
    walk_root_path,
)
from .locomotion.floor_plan import build_floor_guide
from .locomotion.footsteps import Footstep, footsteps_along, step_limit_violations, within_step_limits
from .locomotion.gait import PERIODS_S, WalkCheck, check_walk, retime_steps
from .locomotion.leg_ik import leg_geometry, solve_leg_batch
from .locomotion.motion_graph import MotionGraph
from .locomotion.walking_pattern import Gait, WalkingPattern, generate_walk
from .model.drive import JointDrive
from .model.memo import IdentityCache
from .model.robot import Robot
from .model.timing import path_bounds, retime
from .model.transforms import invert_transform, make_transform, planar_poses, transform_points

__all__ = ["WholeBodyParams", "WholeBodyPlan", "plan_whole_body", "scene_conflicts", "FailureTally",
           "enclosing_obstacles", "arm_length_m",
           "OUTPUT_DT_S",
           "WHOLE_BODY_SCHEMA", "TimedAction", "plan_action_at", "STAND_DROP_M", "CorrectiveWalk", "corrective_walk",
           "walk_leg", "stand_up", "MIN_STAND_KNEE_RAD", "LEG_DRIVE_SHARE", "walk_samples", "hand_approach_error_deg",
           "stance_from_coverage"]

WHOLE_BODY_SCHEMA = 1
OUTPUT_DT_S = 0.01
STAND_UP_S = 0.5  # from the walk's last posture to the one the action starts from (before re-timing)
SLOWER_GAITS = 3  # a walk that asks too much of a joint is re-made at up to this many longer periods
# A leg re-laid from measured feet keeps the plan's gait and may ask up to this share of a joint's duty-derated line
# (the servo mapping then slows it uniformly to the servos' velocity limits: x1.10-1.11 in the shipped scenes); more,
# and it is refused. It is not re-made at a longer period: in the physics twin the slower gaits sag and fall
# (pour_table, bw_humanoid: legs at the gait's 0.6 s stand, re-made at 0.65 or 0.7 s they fall in the third leg;
# open loop, the whole walk at 1.0 s falls) while the uniformly slowed legs stand.
LEG_DRIVE_SHARE = 1.3
STAND_DROP_M = 0.005  # a legged robot acts with its root this far below its straight-legged height
# root-to-target distance on the floor from which each action is tried (pointing works from further away)


@dataclass(frozen=True)
class WholeBodyParams:
    # the search ends on its work budgets (walk expansions, placements tried), so that its outcome does not depend
    # on the machine's load; the wall clock is a guard against a search that runs away
    time_limit_s: float = 30.0
    max_placements: int = 200  # placements handed to the action planner at most
    action_n_max: int = 300  # the action planner's budget per placement
    sweep_margin_m: float = 0.05  # the route's clearance: room for the pelvis sway and the feet beside the route
    approach_margin_m: float = 0.01  # the same within APPROACH_M of the reach region
    max_expansions: int = 20000
    floor_guide: bool = True  # cost-to-go from a 2D floor plan around the obstacles (paper Fig. 2)
    action: PlannerParams = field(default_factory=PlannerParams)
    # when the action fails in the blending space at every placement tried (or half the time limit is spent),
    # re-plan it at the first FALLBACK_PLACEMENTS of them with the joint-space fallback (ActionPlan.fallback)
    joint_fallback: bool = True
    gait: Gait | None = None  # how the robot walks (default: its file's [robot.steps] timing)
    clearance_m: float = 0.01  # the action's (and the walk's) distance from every obstacle: room for servo sag
    walk_drift_allowance_m: float = 0.02  # the walk's extra distance: room to re-lay its legs from a drifted stance


@dataclass
class WholeBodyPlan:
    success: bool
    reason: str
    robot: str
    upper_body_only: bool
    t_s: np.ndarray  # (N,) at OUTPUT_DT_S
    q: np.ndarray  # (N, n_q): legs, arms, head
    root_in_world: np.ndarray  # (N, 4, 4)
    handover_t_s: float  # when the walk ends and the action starts
    footsteps: list[Footstep]
    root_path: np.ndarray  # (n, 4) t, x, y, yaw of the motion-graph walk
    placement: tuple[float, float, float]  # where the action is done: x, y, yaw
    action: ActionPlan | None
    walk: WalkingPattern | None
    stats: dict[str, float]
    placements_tried: int = 0
    segments: list[int] = field(default_factory=list)
    action_base: np.ndarray | None = None  # (4, 4) the root's pose during the action
    retiming: dict[str, float] = field(default_factory=dict)  # phase -> re-timed duration over planned
    approach_error_deg: float | None = None  # the hand's approach off the direction the target asks for (when it asks)


def _resample(t_src: np.ndarray, values: np.ndarray, t_out: np.ndarray) -> np.ndarray:
    flat = values.reshape(len(t_src), -1)
    out = np.stack([np.interp(t_out, t_src, flat[:, j]) for j in range(flat.shape[1])], axis=1)
    return out.reshape((len(t_out), *values.shape[1:]))


def walk_samples(walk: WalkingPattern) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t, q, roots) of ``walk`` every OUTPUT_DT_S from its start, as it is streamed."""
    t = np.arange(0.0, float(walk.t_s[-1]) + 1e-9, OUTPUT_DT_S)
    return t, _resample(walk.t_s, walk.q, t), _resample(walk.t_s, walk.root_in_world, t)


_WARM: set[tuple[str, str, str]] = set()


def warm_up_kernels(robot: Robot, db: ActionDatabase, body_checker: CollisionChecker) -> None:
    """Run every compiled kernel the whole-body planner uses once on a tiny problem, so that compiling them (first
    use on a machine; seconds) or loading them from numba's cache does not count against a planning time limit."""
    key = (robot.name, db.action, db.arm)
    if key in _WARM:
        return
    warm_up_collision_kernels(robot, body_checker)
    warm_up_action_kernels(robot, db)
    _WARM.add(key)


def warm_up_collision_kernels(robot: Robot, body_checker: CollisionChecker) -> None:
    """The collision kernels of the walk and the placements (the first part of :func:`warm_up_kernels`)."""
    q = robot.home()
    base = robot.base_pose()
    body_checker.first_collision_at(q, base[None])
    body_checker.collides_at_each(q, base[None])
    body_checker.collides_batch(q[None])


def warm_up_action_kernels(robot: Robot, db: ActionDatabase, search: bool = True, rest: bool = True) -> None:
    """The action planner's kernels (the second part of :func:`warm_up_kernels`): its search loop (``search``) and
    the rest (``rest``), which two processes can compile at the same time (blendwalk.precompile)."""
    _tiny_plans(robot, db, search, rest)


def _tiny_plans(robot: Robot, db: ActionDatabase, search: bool = True, rest: bool = True) -> ActionPlan | None:
    """Tiny plans that run the compiled parts of the action planner: ``rest``, one whose blend is free (the output
    passes) and one stopped where every example is blocked by a ball on an example's hand path; ``search``, the
    same ball searched anyway (the search loop, the longest to compile), whose plan is returned."""
    eef = robot.arm(db.arm).end_effector_link
    path = robot.tree.fk_batch(db.motions[0, : db.stroke_frame + 1])[:, eef, :3, 3]
    ball = CollisionChecker(robot, [SphereObstacle("warm-up", make_transform(path[len(path) // 2]), 0.02)])
    if rest:
        far = SphereObstacle("warm-up", make_transform(path[0] + np.array([0.0, 0.0, -10.0])), 0.02)
        plan_action(robot, db, CollisionChecker(robot, [far]), db.reached_m[0], params=PlannerParams(n_max=5))
        plan_action(robot, db, ball, db.reached_m[0], params=PlannerParams(n_max=5))
    if not search:
        return None
    return plan_action(robot, db, ball, db.reached_m[0], params=PlannerParams(n_max=5, stop_when_blocked=False))


_WARM_FALLBACK: set[tuple[str, str, str]] = set()


def warm_up_fallback(robot: Robot, db: ActionDatabase) -> float:
    """Compile (or load) the joint-space fallback's kernel, only when a plan first needs it (most never do, and
    it takes seconds on a fresh machine); the seconds it took, 0 when it was ready."""
    key = (robot.name, db.action, db.arm)
    if key in _WARM_FALLBACK:
        return 0.0
    t0 = time.perf_counter()
    plan = _tiny_plans(robot, db, rest=False)
    search = None if plan is None else plan.tree_source
    if search is not None:  # a path from a posture to itself
        q_ref = search.reference_posture()
        joint_path(search.kernels()[0], search.moving, robot.tree.lower, robot.tree.upper, q_ref, q_ref, q_ref)
    _WARM_FALLBACK.add(key)
    return time.perf_counter() - t0


APPROACH_M = 0.15
LEG_LIMIT_SLACK_RAD = 0.01  # a standing leg's IK past a joint limit by this much is held at the limit
MIN_STAND_KNEE_RAD = 0.15  # a standing knee's least bend (at STAND_DROP_M, bw_humanoid's is about 0.3 rad)
STAND_LOWER_STEP_M = 0.005  # the stand-up's root lowered by this much while a knee would straighten
STAND_LOWER_MAX_M = 0.06
FALLBACK_PLACEMENTS = 3  # placements re-planned with the joint-space fallback, when the blending space failed at all
FALLBACK_AFTER_SHARE = 0.5  # ... or once this share of the placement budget (or of the time guard) is spent
WALK_CHECK_STRIDE = 3  # walking samples checked (every third at 100 Hz)


def _walk_collision(checker: CollisionChecker, walk: WalkingPattern,
                    near: tuple[CollisionChecker, ReachRegion] | None = None) -> float | None:
    """The first time (s) at which the walking body collides, None when it never does (at the check stride);
    with ``near`` (a checker, a region), that checker within APPROACH_M of the region."""
    close = (near[1].distances_to(walk.root_in_world[:, :2, 3]) < APPROACH_M if near is not None
             else np.zeros(len(walk.t_s), dtype=bool))
    for k in range(0, len(walk.t_s), WALK_CHECK_STRIDE):
        c = near[0] if near is not None and close[k] else checker
        if c.at(walk.root_in_world[k]).collides(walk.q[k]):
            return float(walk.t_s[k])
    return None


def _slower(gait: Gait) -> Gait | None:
    """The same gait at the next longer period of the ladder, None past its end."""
    longer = [p for p in PERIODS_S if p > gait.period_s + 1e-9]
    return replace(gait, period_s=longer[0]) if longer else None


def _walk_within(robot: Robot, steps: list[Footstep], q_upper: np.ndarray, gait: Gait, drive: JointDrive | None,
                 arm_cycle: np.ndarray | None = None, share: float = 1.0, slower: int = SLOWER_GAITS
                 ) -> tuple[WalkingPattern, WalkCheck | None]:
    """The walk over ``steps`` with ``gait``, re-made at up to ``slower`` longer periods while it asks more of a
    joint than ``share`` of what ``drive`` allows (never stretched afterwards); with the last check (None without a
    drive)."""
    g: Gait | None = gait
    for _ in range(slower + 1):
        assert g is not None
        walk = generate_walk(robot, retime_steps(steps, g), q_upper, arm_cycle=arm_cycle, gait=g)
        check = check_walk(robot, walk, drive) if drive is not None else None
        if check is None or check.within(share) or not check.reachable:
            break
        g = _slower(g)
        if g is None:
            break
    return walk, check


def _stance_legs(robot: Robot, soles: np.ndarray, roots: np.ndarray, q: np.ndarray) -> np.ndarray:
    """``q`` (N, n_q) with the legs solved by IK for the root poses ``roots`` (N, 4, 4), the soles at ``soles``
    (one x, y, z, yaw per leg, in ``robot.legs`` order). A solution past a joint limit by at most
    LEG_LIMIT_SLACK_RAD (the IK's rounding at a limit) is held at the limit; further, :class:`PlannerError`: the
    legs cannot stand there."""
    out = q.copy()
    for k, name in enumerate(robot.legs):
        g = leg_geometry(robot, name)
        x, y, z, yaw = soles[k]
        at = np.repeat(planar_poses(np.array([x]), np.array([y]), float(z), np.array([yaw])), len(roots), axis=0)
        out[:, list(g.q_indices)] = solve_leg_batch(g, roots, at)[0]
    excess = np.maximum(robot.tree.lower - out, out - robot.tree.upper).max(axis=0)
    if excess.max() > LEG_LIMIT_SLACK_RAD:
        j = int(np.argmax(excess))
        raise PlannerError(f"the legs cannot stand there: {robot.joint_names[j]} would pass its limit by "
                           f"{excess[j]:.3f} rad")
    return np.clip(out, robot.tree.lower, robot.tree.upper)


def _transition(robot: Robot, soles: np.ndarray, q_last: np.ndarray, root_last: np.ndarray,
                q_action0: np.ndarray, base: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """(q, roots), ``n + 1`` samples from (``q_last``, ``root_last``) to ``q_action0``'s posture at ``base``: the
    root blends to ``base``, the legs follow by IK with the soles planted at ``soles``, the rest of the body blends
    in joint space."""
    u = np.linspace(0.0, 1.0, n + 1)
    s = u * u * (3 - 2 * u)
    q = (1 - s[:, None]) * q_last + s[:, None] * q_action0
    p = (1 - s[:, None]) * root_last[:3, 3] + s[:, None] * base[:3, 3]
    yaw0 = math.atan2(root_last[1, 0], root_last[0, 0])
    yaw1 = yaw0 + (math.atan2(base[1, 0], base[0, 0]) - yaw0 + math.pi) % (2 * math.pi) - math.pi
    roots = planar_poses(p[:, 0], p[:, 1], p[:, 2], (1 - s) * yaw0 + s * yaw1)
    return _stance_legs(robot, soles, roots, q), roots


@dataclass(frozen=True)
class TimedAction:
    """An action planned where the robot stands, as it is streamed: samples every OUTPUT_DT_S from its start."""

    plan: ActionPlan
    t_s: np.ndarray
    q: np.ndarray
    base: np.ndarray  # (4, 4) the root's pose it was planned for
    retiming: float  # re-timed duration over planned


def plan_action_at(robot: Robot, db: ActionDatabase, upper_checker: CollisionChecker, target_in_world_m: np.ndarray,
                   base: np.ndarray, q_stance: np.ndarray, drive: JointDrive | None = None,
                   params: WholeBodyParams | None = None, seed: int = 0,
                   approach_in_world: np.ndarray | None = None) -> TimedAction:
    """The action planned with the robot's root at ``base`` (where it was measured to stand) and the legs held at
    ``q_stance``'s, with the clearance of ``params``, re-timed under ``drive``: the closed loop at the hand-over
    (the action planner takes milliseconds). ``plan.success`` says whether it worked; with ``approach_in_world``
    (see :func:`plan_whole_body`) a motion approaching further off it than the action's tolerance fails."""
    p = params or WholeBodyParams()
    checker = upper_checker.with_clearance(p.clearance_m).at(base)
    target_in_root = transform_points(invert_transform(base), np.asarray(target_in_world_m, dtype=float)[None])[0]
    plan = plan_action(robot, db, checker, target_in_root, q_a=q_stance,
                       params=replace(p.action, n_max=p.action_n_max, joint_fallback=p.joint_fallback), seed=seed)
    plan = _kept_to_approach(robot, db, plan, base, _approach(db, approach_in_world))
    if not plan.success:
        return TimedAction(plan, np.zeros(0), np.zeros((0, robot.tree.n_q)), base, 1.0)
    q = plan.q.copy()
    legs = sorted(j for leg in robot.legs.values() for j in leg.q_indices)
    q[:, legs] = np.asarray(q_stance)[legs]
    roots = np.repeat(base[None], len(q), axis=0)
    if drive is None:
        t = np.arange(0.0, plan.times_s[-1] - plan.times_s[0] + 1e-9, OUTPUT_DT_S)
        return TimedAction(plan, t, _resample(plan.times_s - plan.times_s[0], q, t), base, 1.0)
    v_max, a_max = path_bounds(robot, drive, q, roots)
    r = retime(plan.times_s - plan.times_s[0], q, v_max, a_max, OUTPUT_DT_S)
    return TimedAction(plan, r.t_s, r.q, base, r.duration_ratio)


@dataclass(frozen=True)
class CorrectiveWalk:
    """A few steps from where the feet are to a placement, and the stand-up: samples every OUTPUT_DT_S."""

    t_s: np.ndarray
    q: np.ndarray
    root_in_world: np.ndarray
    footsteps: list[Footstep]
    base: np.ndarray  # (4, 4) the root's pose at the end (standing for the action)


def corrective_walk(robot: Robot, feet_now: list[tuple[float, float, float]], q_now: np.ndarray,
                    placement: tuple[float, float, float], gait: Gait, drive: JointDrive | None = None,
                    body_checker: CollisionChecker | None = None, clearance_m: float = 0.01,
                    root_now: np.ndarray | None = None) -> CorrectiveWalk:
    """The steps that take the robot from its feet (left, right: x, y, yaw on the floor, as measured) to stand at
    ``placement``, with ``gait``, then the stand-up with the soles planted, re-timed under ``drive``; checked
    against ``body_checker`` with ``clearance_m``. With ``root_now`` (the root where the robot stands), the steps
    begin with the crouch from there into the walk's first posture, the soles planted (the walk's pelvis is
    lower than a standing one's). Raises :class:`PlannerError` when the legs cannot walk it or
    the body would come too close to an obstacle."""
    if robot.steps is None or len(robot.legs) != 2:
        raise PlannerError(f"robot {robot.name!r} has no legs to step with")
    (lx, ly, lyaw), (rx, ry, ryaw) = feet_now
    x0, y0 = 0.5 * (lx + rx), 0.5 * (ly + ry)
    yaw0 = math.atan2(math.sin(lyaw) + math.sin(ryaw), math.cos(lyaw) + math.cos(ryaw))
    x1, y1, yaw1 = placement
    yaw1 = yaw0 + (yaw1 - yaw0 + math.pi) % (2 * math.pi) - math.pi
    n = 40
    u = np.linspace(0.0, 1.0, n)
    path = np.column_stack([u, x0 + (x1 - x0) * u, y0 + (y1 - y0) * u, yaw0 + (yaw1 - yaw0) * u])
    steps = footsteps_along(path, robot.steps)
    now = {"left": (lx, ly, lyaw), "right": (rx, ry, ryaw)}
    steps[:2] = [Footstep(f.side, *now[f.side], f.t_s) for f in steps[:2]]  # the stance: the feet as they are
    walk = _walk_from_feet(robot, steps, q_now, gait, drive, None, body_checker, clearance_m, "the corrective steps")
    steps = retime_steps(steps, walk.gait or gait)
    base = robot.base_pose(*_standing_placement(steps))
    base[2, 3] -= STAND_DROP_M
    _, q_w, r_w = walk_samples(walk)
    q_up, r_up, _ = _stand_up(robot, walk.feet_in_world[-1], q_w[-1], r_w[-1], q_now, base, drive)
    q = np.concatenate([q_w, q_up[1:]])
    roots = np.concatenate([r_w, r_up[1:]])
    if root_now is not None:
        q_down, r_down, _ = _stand_up(robot, walk.feet_in_world[0], q_now, root_now, q_w[0], r_w[0], drive,
                                      lower_ok=False)
        q, roots = np.concatenate([q_down, q[1:]]), np.concatenate([r_down, roots[1:]])
    return CorrectiveWalk(np.arange(len(q)) * OUTPUT_DT_S, q, roots, steps, base)


def walk_leg(robot: Robot, feet_now: list[tuple[float, float, float]], ahead: list[Footstep], q_upper: np.ndarray,
             gait: Gait, arm_cycle: np.ndarray | None = None, body_checker: CollisionChecker | None = None,
             clearance_m: float = 0.01, drive: JointDrive | None = None) -> WalkingPattern:
    """A walk from the feet as they are (left, right: x, y, yaw, measured) over the next planned footsteps
    ``ahead`` (world): each step placed within the step limits from the foot before it as actually placed, so a
    drift is taken back over the following steps; refused when it asks more of a joint than LEG_DRIVE_SHARE of
    what ``drive`` allows.
    Checked against ``body_checker`` with ``clearance_m``; raises
    :class:`PlannerError` when the legs cannot walk it or the body would come too close to an obstacle."""
    if robot.steps is None or len(robot.legs) != 2 or not ahead:
        raise PlannerError("a walk leg needs legs, step limits and at least one footstep ahead")
    now = {"left": feet_now[0], "right": feet_now[1]}
    first, other = ahead[0].side, "right" if ahead[0].side == "left" else "left"
    steps = [Footstep(first, *now[first], 0.0), Footstep(other, *now[other], 0.0)]
    for f in ahead:
        steps.append(within_step_limits(steps[-1], Footstep(f.side, f.x_m, f.y_m, f.yaw_rad, 0.0), robot.steps))
    return _walk_from_feet(robot, steps, q_upper, gait, drive, arm_cycle, body_checker, clearance_m, "the next steps")


def _walk_from_feet(robot: Robot, steps: list[Footstep], q_upper: np.ndarray, gait: Gait, drive: JointDrive | None,
                    arm_cycle: np.ndarray | None, body_checker: CollisionChecker | None, clearance_m: float,
                    what: str) -> WalkingPattern:
    """The walk over ``steps`` (the first two: the feet as they are) at ``gait``, within LEG_DRIVE_SHARE of
    ``drive`` (never re-made slower) and ``clearance_m`` from ``body_checker``'s obstacles; :class:`PlannerError`
    saying what ``what`` cannot do otherwise."""
    walk, check = _walk_within(robot, steps, q_upper, gait, drive, arm_cycle, LEG_DRIVE_SHARE, slower=0)
    if walk.ik_unreachable or walk.limit_violations:
        raise PlannerError(f"the legs cannot make {what} ({walk.ik_unreachable} samples out of reach, "
                           f"{walk.limit_violations} outside the joint limits)")
    if check is not None and not check.within(LEG_DRIVE_SHARE):
        raise PlannerError(f"{what} ask too much of a joint: {check.describe()}")
    if body_checker is not None:
        hit = _walk_collision(body_checker.with_clearance(clearance_m), walk)
        if hit is not None:
            raise PlannerError(f"{what} would come within {clearance_m * 1000:.0f} mm of an obstacle at t={hit:.2f} s")
    return walk


def stand_up(robot: Robot, walk: WalkingPattern, q_target: np.ndarray, base: np.ndarray,
             drive: JointDrive | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t, q, roots) every OUTPUT_DT_S from the end of ``walk`` to standing at ``base`` with the upper body in
    ``q_target``'s posture, the soles planted, re-timed under ``drive``."""
    q_last, root_last = walk.q[-1], walk.root_in_world[-1]
    q, roots, _ = _stand_up(robot, walk.feet_in_world[-1], q_last, root_last, q_target, base, drive)
    return np.arange(len(q)) * OUTPUT_DT_S, q, roots


def _standing_base(robot: Robot, soles: np.ndarray, base: np.ndarray, lower_ok: bool) -> np.ndarray:
    """``base``, or lower (by STAND_LOWER_STEP_M, at most STAND_LOWER_MAX_M) where ``soles`` stand so wide that a
    leg would straighten its knee past MIN_STAND_KNEE_RAD; :class:`PlannerError` when it would and ``lower_ok``
    is false (a planned stand-up: the action was planned at ``base``) or no height works."""
    out = base.copy()
    for _ in range(int(round(STAND_LOWER_MAX_M / STAND_LOWER_STEP_M)) + 1):
        knees = []
        for k, name in enumerate(robot.legs):
            g = leg_geometry(robot, name)
            x, y, z, yaw = soles[k]
            q_leg, ok = solve_leg_batch(g, out[None], planar_poses(np.array([x]), np.array([y]), float(z),
                                                                   np.array([yaw])))
            knees.append(float(abs(q_leg[0, 3])) if ok[0] else 0.0)
        if min(knees) >= MIN_STAND_KNEE_RAD:
            return out
        if not lower_ok:
            break
        out[2, 3] -= STAND_LOWER_STEP_M
    raise PlannerError(f"the legs cannot stand with the soles where the walk left them: a knee would straighten "
                       f"({min(knees):.2f} rad) at {out[2, 3]:.3f} m")


def _stand_up(robot: Robot, soles: np.ndarray, q_last: np.ndarray, root_last: np.ndarray, q_target: np.ndarray,
              base: np.ndarray, drive: JointDrive | None, lower_ok: bool = True
              ) -> tuple[np.ndarray, np.ndarray, float]:
    """(q, roots, re-timing) every OUTPUT_DT_S from (``q_last``, ``root_last``) to standing at ``base`` (lower
    when ``lower_ok`` and the soles stand wide, see :func:`_standing_base`) with the upper body in ``q_target``'s
    posture: the soles planted at ``soles`` (legs by IK), re-timed under ``drive`` when given. Also the crouch
    from standing into a walk's first posture."""
    base = _standing_base(robot, soles, base, lower_ok)
    n_up = int(round(STAND_UP_S / OUTPUT_DT_S))
    t_src = np.linspace(0.0, STAND_UP_S, n_up + 1)
    q_src, r_src = _transition(robot, soles, q_last, root_last, q_target, base, n_up)
    ratio = 1.0
    if drive is not None:
        v_max, a_max = path_bounds(robot, drive, q_src, r_src)
        r = retime(t_src, q_src, v_max, a_max, OUTPUT_DT_S)
        q_up, s_up, ratio = r.q, r.source_t_s, r.duration_ratio
    else:
        q_up, s_up = q_src, t_src
    r_up = _resample(t_src, r_src, s_up)
    return _stance_legs(robot, soles, r_up, q_up), r_up, ratio  # the soles exactly where they are


INSIDE_DEPTH_M = 0.005  # a press or reach target may lie on a surface; this deep inside a solid it cannot be touched
# an enclosed target: every straight line out of it, from ENCLOSURE_START_M to the arm's length, passes within
# ENCLOSURE_CLEARANCE_M of an obstacle (ENCLOSURE_RAYS directions, ENCLOSURE_SAMPLES points each): no hand gets in
ENCLOSURE_RAYS = 400
ENCLOSURE_SAMPLES = 24
ENCLOSURE_START_M = 0.03
ENCLOSURE_CLEARANCE_M = 0.01


def scene_conflicts(robot: Robot, body_checker: CollisionChecker, target_in_world_m: np.ndarray, action: str,
                    start: tuple[float, float, float]) -> list[tuple[str, str]]:
    """What makes a scene impossible before any search, as (the scene's field, words naming the obstacle): the
    robot standing at its start inside an obstacle (at rest; ``body_checker``: the whole robot against the scene), a
    press or reach target inside a solid obstacle, a target for the hand that is enclosed (no straight way out of it
    as long as the arm, :func:`enclosing_obstacles`)."""
    out = []
    obstacles: Sequence[Obstacle] = body_checker.obstacle_set.obstacles
    target = np.asarray(target_in_world_m, dtype=float)
    for o in obstacles:
        if action_spec(action).contact:  # a pointing or pouring target may lie inside what it names (a cup)
            depth = -float(o.signed_distance(target[None])[0])
            if depth > INSIDE_DEPTH_M:
                out.append(("target.position_m", f"the target {tuple(round(float(v), 3) for v in target)} lies "
                            f"{depth * 1000:.0f} mm inside obstacle {o.name!r}: a {action} target must be on its "
                            "surface or in free space"))
    if not action_spec(action).points and not out:  # (a target inside a solid is also closed in: said above)
        reach = arm_length_m(robot)
        walls = enclosing_obstacles(obstacles, target, reach)
        if walls:
            out.append(("target.position_m", f"the target {tuple(round(float(v), 3) for v in target)} is enclosed: "
                        f"every straight way out of it within {reach:.2f} m (the arm's length) meets "
                        f"{', '.join(repr(w) for w in walls)}, so no hand gets in: open a side or move the target"))
    base = robot.base_pose(*start)
    if body_checker.at(base).collides(robot.home()):  # name the obstacle nearest the body's joints and capsules
        poses = robot.tree.fk(robot.home(), base)
        points = np.concatenate([poses[:, :3, 3], robot.capsules.world_segments(poses)[0]])
        d = [float(o.signed_distance(points).min()) for o in obstacles]
        worst = obstacles[int(np.argmin(d))].name if obstacles else "?"
        out.append(("start.xy_m", f"the robot at its start ({start[0]:.2f}, {start[1]:.2f}) m stands inside "
                    f"obstacle {worst!r}: move the start"))
    return out


def arm_length_m(robot: Robot) -> float:
    """The longest arm's length: shoulder centre to end effector with the arm as it hangs at home."""
    poses = robot.tree.fk(robot.home())
    return max(float(np.linalg.norm(poses[a.end_effector_link, :3, 3] - poses[robot.shoulder_centre_link(name), :3, 3]))
               for name, a in robot.arms.items()) if robot.arms else 0.0


def _sphere_directions(n: int) -> np.ndarray:
    """(n, 3) unit vectors spread evenly over the sphere (a Fibonacci lattice)."""
    k = np.arange(n) + 0.5
    z = 1.0 - 2.0 * k / n
    phi = math.pi * (1.0 + math.sqrt(5.0)) * k
    r = np.sqrt(1.0 - z * z)
    return np.column_stack([r * np.cos(phi), r * np.sin(phi), z])


def enclosing_obstacles(obstacles: Sequence[Obstacle], target: np.ndarray, length_m: float) -> list[str]:
    """The names of the obstacles that close every straight way out of ``target`` within ``length_m`` (see
    ENCLOSURE_*), nearest first; [] when some way is open (or nothing is near)."""
    if not obstacles or length_m <= ENCLOSURE_START_M:
        return []
    dirs = _sphere_directions(ENCLOSURE_RAYS)
    steps = np.linspace(ENCLOSURE_START_M, length_m, ENCLOSURE_SAMPLES)
    points = (np.asarray(target, dtype=float)[None, None] + dirs[:, None] * steps[None, :, None]).reshape(-1, 3)
    d = np.stack([o.signed_distance(points) for o in obstacles])  # (n_obstacles, rays x samples)
    blocked = (d < ENCLOSURE_CLEARANCE_M).reshape(len(obstacles), ENCLOSURE_RAYS, ENCLOSURE_SAMPLES)
    if not blocked.any(axis=(0, 2)).all():
        return []
    # each ray's first blocking obstacle names a wall
    first = blocked.any(axis=0).argmax(axis=1)
    hit = blocked[:, np.arange(ENCLOSURE_RAYS), first]
    counts = hit.sum(axis=1)
    order = np.argsort(-counts)
    return [obstacles[i].name for i in order if counts[i] > 0]


COVERAGE_SLACK_M = 0.05  # how far beyond its examples' strokes a blend may still reach (blends are not hulls)
# A blend's fingertip is no farther from the shoulder's centre than the farthest example's where the shoulder's axes
# meet there (as on the shipped robots): the distance is then set by the elbow alone, whose blended angle lies between
# the examples'. This much is left for shoulders whose axes are a little apart.
RADIAL_SLACK_M = 0.005


def coverage_conflict(robot: Robot, db: ActionDatabase, target_in_world_m: np.ndarray, base_z_m: float,
                      start: tuple[float, float, float] | None = None) -> str:
    """Why no placement can bring the target within the examples' reach, or "": a press or reach target higher or
    lower than every example's stroke (the robot moves over the floor, not up or down); for a robot that cannot
    walk (``start`` given), one farther from the shoulder than every stroke (by RADIAL_SLACK_M)."""
    if not action_spec(db.action).contact or len(db.reached_m) == 0:
        return ""
    z = float(target_in_world_m[2]) - base_z_m
    lo, hi = float(db.reached_m[:, 2].min()), float(db.reached_m[:, 2].max())
    if not lo - COVERAGE_SLACK_M <= z <= hi + COVERAGE_SLACK_M:
        return (f"the target is {target_in_world_m[2]:.2f} m above the floor; the {db.arm} arm's {db.action} examples "
                f"reach from {lo + base_z_m:.2f} to {hi + base_z_m:.2f} m: no placement brings it within reach "
                "(add examples at that height, or move the target)")
    if start is not None:
        base = robot.base_pose(*start)
        base[2, 3] = base_z_m
        local = transform_points(invert_transform(base), np.asarray(target_in_world_m, dtype=float)[None])[0]
        aim = local + action_spec(db.action).contact_depth_m * BODY_FORWARD  # (where a contact action aims)
        shoulder = shoulder_and_reach(robot, db)[0]
        farthest = float(np.linalg.norm(db.reached_m - shoulder, axis=1).max())
        d = float(np.linalg.norm(aim - shoulder))
        if d > farthest + RADIAL_SLACK_M:
            return (f"the target is {d * 1000:.0f} mm from the {db.arm} shoulder, {(d - farthest) * 1000:.0f} mm "
                    f"beyond the farthest of its {db.action} strokes ({farthest * 1000:.0f} mm), and the robot cannot "
                    "walk: move the target or the robot")
    return ""


STANCE_HEIGHT_BAND_M = 0.06  # the strokes within this of a position target's height say where to stand for it
STANCE_SLACK_M = 0.03  # the stance ring reaches this far beyond the nearest and the farthest of them
STANCE_BAND_MIN_STROKES = 4  # fewer strokes in the band: the nearest in height instead


def stance_from_coverage(robot: Robot, db: ActionDatabase, target_in_world_m: np.ndarray,
                         base_z_m: float) -> tuple[float, float]:
    """[nearest, farthest] root-to-target distances on the floor from which the examples reach the target, measured
    on the database. A position target: the horizontal distances of the strokes at about its height (within
    STANCE_HEIGHT_BAND_M; at least the STANCE_BAND_MIN_STROKES nearest in height), widened by STANCE_SLACK_M, within
    the action's ``stance_m`` where they overlap. A
    pointing target: from where the ray to it leaves the shoulder no steeper (up or down) than the examples' steepest
    strokes, for as wide a ring as the action's ``stance_m``; no nearer than its nearest."""
    spec = action_spec(db.action)
    z = float(target_in_world_m[2]) - base_z_m  # the target's height in the root frame
    if spec.points:
        shoulder = shoulder_and_reach(robot, db)[0]
        rel = db.reached_m - shoulder
        elevation = np.arctan2(rel[:, 2], np.hypot(rel[:, 0], rel[:, 1]))
        h = z - float(shoulder[2])
        steepest = float(elevation.max() if h >= 0.0 else -elevation.min())
        lo = abs(h) / math.tan(steepest) if steepest > 0.0 else math.inf  # from the shoulder, on the floor
        near = max(spec.stance_m[0], lo + float(shoulder[0]))
        return near, near + spec.stance_m[1] - spec.stance_m[0]
    height_off = np.abs(db.reached_m[:, 2] - z)
    band = height_off <= STANCE_HEIGHT_BAND_M
    if band.sum() < STANCE_BAND_MIN_STROKES:
        band = np.zeros(len(height_off), bool)
        band[np.argsort(height_off)[:STANCE_BAND_MIN_STROKES]] = True
    d = np.hypot(db.reached_m[band, 0], db.reached_m[band, 1])
    lo, hi = max(0.0, float(d.min()) - STANCE_SLACK_M), float(d.max()) + STANCE_SLACK_M
    # within the action's stance_m, where they overlap
    bounded = max(lo, spec.stance_m[0]), min(hi, spec.stance_m[1])
    return bounded if bounded[0] < bounded[1] else (lo, hi)


class FailureTally:
    """Why the placements failed, counted by kind (the reason's words before its figures), with, for inverse
    blending, the smallest residual of each kind, and for an approach off the target's direction, the smallest
    angle."""

    def __init__(self) -> None:
        self.counts: Counter[str] = Counter()
        self.best_residual_m: dict[str, float] = {}
        self.best_approach_deg: dict[str, float] = {}

    def add(self, reason: str, residual_m: float | None = None) -> None:
        kind = re.split(r" \(| at t=|: \d| \d", reason, maxsplit=1)[0].strip().rstrip(":,") or reason
        self.counts[kind] += 1
        if residual_m is not None and kind.startswith("inverse blending") and math.isfinite(residual_m):
            self.best_residual_m[kind] = min(self.best_residual_m.get(kind, math.inf), residual_m)
        angle = re.search(r"\((\d+) deg; at most", reason)
        if angle:
            self.best_approach_deg[kind] = min(self.best_approach_deg.get(kind, math.inf), float(angle.group(1)))

    def describe(self) -> str:
        parts = []
        for kind, n in self.counts.most_common():
            best = self.best_residual_m.get(kind)
            angle = self.best_approach_deg.get(kind)
            parts.append(f"{n}: {kind}" + (f", best {best * 1000:.0f} mm short" if best is not None else "")
                         + (f", best {angle:.0f} deg off" if angle is not None else ""))
        return "; ".join(parts)


APPROACH_HORIZONTAL_SHARE = 0.5  # an approach more vertical than this (a button pressed from above) sets no placement


def _approach(db: ActionDatabase, approach_in_world: np.ndarray | None) -> np.ndarray | None:
    """The unit approach direction, checked against the action (PlannerError when the action takes none)."""
    if approach_in_world is None:
        return None
    spec = action_spec(db.action)
    if not spec.takes_orientation:
        raise PlannerError(f"a {db.action!r} target takes no orientation (it sets the direction the hand moves into "
                           "the target, for actions with an approach_tolerance_deg)")
    a = np.asarray(approach_in_world, dtype=float)
    n = float(np.linalg.norm(a))
    if a.shape != (3,) or not math.isfinite(n) or n < 1e-9:
        raise PlannerError(f"the approach direction must be a non-zero 3-vector, got {a.tolist()}")
    return a / n


def hand_approach_error_deg(robot: Robot, arm: str, plan: ActionPlan, base: np.ndarray, approach: np.ndarray) -> float:
    """Degrees between ``approach`` (world) and the hand's travel over its last APPROACH_PATH_M before the stroke of
    ``plan`` done with the root at ``base``."""
    poses = robot.tree.fk_batch(plan.q[: plan.stroke_index + 1])
    hand = poses[:, robot.arm(arm).end_effector_link, :3, 3]
    return approach_error_deg(hand, base[:3, :3].T @ np.asarray(approach, dtype=float))


TURN_ON_THE_SPOT_RAD = math.radians(90.0)  # a walk may start by turning on the spot when its target is further round
SIDE_STEP_NEAR_M = 0.25  # a walk side-steps only within this of where it may stand (planner.locomotion.astar.unroll)
_SIDEWAYS: IdentityCache[set[int]] = IdentityCache()


def _sideways(paths: list[SegmentPath]) -> set[int]:
    """The side-stepping segments among ``paths`` (kept per list)."""
    return _SIDEWAYS.get((paths,), None, lambda: sideways_segments(paths))


def _start_segments(robot: Robot, graph: MotionGraph, paths: list[SegmentPath], start: tuple[float, float, float],
                    target: np.ndarray) -> list[int] | None:
    """The segments a walk may start with: any (None) when the target lies more than TURN_ON_THE_SPOT_RAD off the
    start's heading; otherwise all but the turns on the spot (a walk sets off toward a target it already faces)."""
    off = abs((math.atan2(float(target[1]) - start[1], float(target[0]) - start[0]) - start[2] + math.pi)
              % (2 * math.pi) - math.pi)
    if off > TURN_ON_THE_SPOT_RAD or "left" not in robot.legs:
        return None
    legs = leg_geometry(robot, "left")
    spots = on_the_spot_segments(paths, legs.thigh_m + legs.shank_m)
    return [i for i in graph.kept.tolist() if i not in spots]


def _kept_to_approach(robot: Robot, db: ActionDatabase, plan: ActionPlan, base: np.ndarray,
                      approach: np.ndarray | None) -> ActionPlan:
    """``plan``, failed when its hand approaches the target further off ``approach`` (checked by :func:`_approach`)
    than the action's tolerance; as it is without an approach or when it failed already."""
    if approach is None or not plan.success:
        return plan
    err = hand_approach_error_deg(robot, db.arm, plan, base, approach)
    tolerance = action_spec(db.action).approach_tolerance_deg
    assert tolerance is not None  # _approach checked it
    if err <= tolerance:
        return plan
    return replace(plan, success=False, reason=f"the hand approaches the target too far off the direction it asks "
                   f"for ({err:.0f} deg; at most {tolerance:g})")


def _standing_placement(steps: list[Footstep]) -> tuple[float, float, float]:
    a, b = steps[-1], steps[-2]
    yaw = math.atan2(math.sin(a.yaw_rad) + math.sin(b.yaw_rad), math.cos(a.yaw_rad) + math.cos(b.yaw_rad))
    return 0.5 * (a.x_m + b.x_m), 0.5 * (a.y_m + b.y_m), yaw


def plan_whole_body(robot: Robot, db: ActionDatabase, body_checker: CollisionChecker, upper_checker: CollisionChecker,
                    target_in_world_m: np.ndarray, start: tuple[float, float, float], graph: MotionGraph | None,
                    paths: list[SegmentPath] | None, transforms: dict[tuple[int, int], np.ndarray] | None,
                    params: WholeBodyParams | None = None, seed: int = 0,
                    progress: Callable[[str], None] | None = None,
                    successors: dict[int, list[int]] | None = None,
                    arm_cycle: np.ndarray | None = None, drive: JointDrive | None = None,
                    approach_in_world: np.ndarray | None = None) -> WholeBodyPlan:
    """Plan walking and acting. ``body_checker``: the whole robot (for the walk's swept volume and the standing
    placement); ``upper_checker``: the links that move in the action (with contact exemptions made inside);
    ``arm_cycle``: the arms' swing over one gait cycle, from a walking clip (see :func:`generate_walk`);
    ``drive``: the joints' actuators, for executable timing (see the module's docstring; without it the motion is
    timed as planned); ``approach_in_world``: the direction the hand moves in at the stroke (a press into its
    surface, the target's orientation), for actions that take one: placements are chosen behind the target along
    it and a motion whose last APPROACH_PATH_M runs further off it than the action's tolerance is refused."""
    p = params or WholeBodyParams()
    warm_up_kernels(robot, db, body_checker)  # compiling the kernels is not planning: the time limit starts after
    t_begin = time.perf_counter()
    target = np.asarray(target_in_world_m, dtype=float)
    stats: dict[str, float] = {"expansions": 0, "placements_tried": 0, "ms_walk_search": 0.0, "ms_actions": 0.0,
                               "ms_pattern": 0.0}
    action_params = replace(p.action, n_max=p.action_n_max)
    q_stand = robot.home()
    approach = _approach(db, approach_in_world)
    gait = p.gait if p.gait is not None or not robot.legged or robot.steps is None else Gait.of(robot)
    upper_checker = upper_checker.with_clearance(p.clearance_m)
    # the walk keeps room for the drift a closed-loop execution takes back over its legs; its last steps (within
    # APPROACH_M of the reach region) the clearance alone: there the execution steps to the placement anew
    walk_checker = body_checker.with_clearance(p.clearance_m + p.walk_drift_allowance_m)
    approach_checker = body_checker.with_clearance(p.clearance_m)
    # a legged robot stands up where the walk put it, just short of straight knees (the feet stand wider than the
    # hips: fully straight legs would not reach them)
    stance_drop = STAND_DROP_M if robot.legged else 0.0

    def action_base(xyyaw: tuple[float, float, float]) -> np.ndarray:
        base = robot.base_pose(*xyyaw)
        base[2, 3] -= stance_drop
        return base

    def act_at(xyyaw: tuple[float, float, float], fallback: bool = False) -> tuple[ActionPlan, np.ndarray]:
        base = action_base(xyyaw)
        target_in_root = transform_points(invert_transform(base), target[None])[0]
        t0 = time.perf_counter()
        plan = plan_action(robot, db, upper_checker.at(base), target_in_root, q_a=q_stand,
                           params=replace(action_params, joint_fallback=True) if fallback else action_params, seed=seed)
        stats["ms_actions"] += (time.perf_counter() - t0) * 1e3
        stats["placements_tried"] += 1
        return _kept_to_approach(robot, db, plan, base, approach), base

    retimed: dict[str, float] = {}

    def timed(t_src: np.ndarray, q_src: np.ndarray, roots: np.ndarray, phase: str,
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """A phase at OUTPUT_DT_S from its own time 0, re-timed under the drives when they are given: (times,
        postures, the planned time of each sample)."""
        t0 = t_src - t_src[0]
        if drive is None:
            t_out = np.arange(0.0, t0[-1] + 1e-9, OUTPUT_DT_S)
            return t_out, _resample(t0, q_src, t_out), t_out
        v_max, a_max = path_bounds(robot, drive, q_src, roots)
        r = retime(t0, q_src, v_max, a_max, OUTPUT_DT_S)
        retimed[phase] = r.duration_ratio
        return r.t_s, r.q, r.source_t_s

    def finish(plan: ActionPlan, base: np.ndarray, steps: list[Footstep], root_path: np.ndarray,
               walk: WalkingPattern | None, segments: list[int]) -> WholeBodyPlan:
        retimed.clear()
        if walk is None:
            t, q, _ = timed(plan.times_s, plan.q, np.repeat(base[None], len(plan.q), axis=0), "action")
            roots = np.repeat(base[None], len(t), axis=0)
            handover = 0.0
        else:
            t_walk_end = float(walk.t_s[-1])
            _, q_w, r_w = walk_samples(walk)
            q_up, r_up, retimed["stand"] = _stand_up(robot, walk.feet_in_world[-1], q_w[-1], r_w[-1], plan.q[0],
                                                       base, drive, lower_ok=False)
            legs = sorted(j for leg in robot.legs.values() for j in leg.q_indices)
            q_act = plan.q.copy()
            q_act[:, legs] = q_up[-1, legs]  # the action's legs are the stance's
            t_a, q_a, _ = timed(plan.times_s, q_act, np.repeat(base[None], len(q_act), axis=0), "action")
            handover = t_walk_end + (len(q_up) - 1) * OUTPUT_DT_S
            q = np.concatenate([q_w, q_up[1:], q_a[1:]])
            roots = np.concatenate([r_w, r_up[1:], np.repeat(base[None], len(q_a) - 1, axis=0)])
            t = np.arange(len(q)) * OUTPUT_DT_S
        stats["ms_total"] = (time.perf_counter() - t_begin) * 1e3
        xyyaw = (float(base[0, 3]), float(base[1, 3]), float(math.atan2(base[1, 0], base[0, 0])))
        return WholeBodyPlan(True, "", robot.name, walk is None and not robot.legged, t, q, roots, handover, steps,
                             root_path, xyyaw, plan, walk, stats, int(stats["placements_tried"]), segments,
                             base.copy(), dict(retimed),
                             None if approach is None else hand_approach_error_deg(robot, db.arm, plan, base, approach))

    def failure(reason: str, last: ActionPlan | None = None) -> WholeBodyPlan:
        stats["ms_total"] = (time.perf_counter() - t_begin) * 1e3
        return WholeBodyPlan(False, reason, robot.name, not robot.legged, np.zeros(0), np.zeros((0, robot.tree.n_q)),
                             np.zeros((0, 4, 4)), 0.0, [], np.zeros((0, 4)), start, last, None, stats,
                             int(stats["placements_tried"]))

    conflicts = [why for _, why in scene_conflicts(robot, body_checker, target, db.action, start)]
    out_of_reach = coverage_conflict(robot, db, target, robot.base_height_m - stance_drop,
                                     None if robot.legged and robot.steps is not None else start)
    if out_of_reach:
        conflicts.append(out_of_reach)
    if conflicts:  # nothing to search for
        return failure("; ".join(conflicts))
    tally = FailureTally()
    if not robot.legged or robot.steps is None:  # a robot on a stand acts from where it is
        plan, base = act_at(start)
        if not plan.success and p.joint_fallback and plan.fallback_applies:
            warm_up_fallback(robot, db)
            plan, base = act_at(start, fallback=True)
        if not plan.success:
            return failure(f"the action failed from the robot's placement: {plan.reason}", plan)
        return finish(plan, base, [], np.zeros((0, 4)), None, [])
    if graph is None or paths is None or transforms is None:
        return failure("a legged robot needs a motion graph to walk with")
    lo, hi = stance_from_coverage(robot, db, target, robot.base_height_m - stance_drop)
    region = ReachRegion((float(target[0]), float(target[1])), lo, hi)
    if approach is not None and math.hypot(approach[0], approach[1]) > APPROACH_HORIZONTAL_SHARE:
        # the body faces along the approach: the examples push straight ahead of it
        tolerance = action_spec(db.action).approach_tolerance_deg
        assert tolerance is not None
        h = math.hypot(approach[0], approach[1])
        region = replace(region, approach_xy=(float(approach[0]) / h, float(approach[1]) / h),
                         max_approach_error_rad=math.radians(tolerance))
    deadline_at = t_begin + p.time_limit_s

    # the route keeps the walk's own room (its clearance and drift allowance) beyond the sway and the feet
    route_margin = p.sweep_margin_m + p.walk_drift_allowance_m
    approach_margin = p.approach_margin_m + p.clearance_m

    base_z = robot.base_height_m

    def sweeps_collide(poses_xyyaw: np.ndarray, bounds: np.ndarray) -> np.ndarray:
        """Whether each segment's sweep (poses bounds[j] to bounds[j + 1] - 1) collides."""
        # (the check skips poses whose body is farther from every obstacle's bounding sphere than the margin)
        # the final approach may pass closer (slow steps next to the action's obstacles); the walk is checked anyway
        near = region.distances_to(poses_xyyaw[:, :2]) < APPROACH_M
        margins = np.where(near, approach_margin, route_margin)
        return body_checker.first_collisions_on_floor(q_stand, poses_xyyaw[:, :2], poses_xyyaw[:, 2], base_z,
                                                      margins, bounds) >= 0

    def sweep_collides(poses_xyyaw: np.ndarray) -> bool:
        return bool(sweeps_collide(poses_xyyaw, np.array([0, len(poses_xyyaw)]))[0])

    last: ActionPlan | None = None
    # placements where the action failed in the blending space (for the fallback): place, steps, root path, segments
    fallback_places: list[tuple[tuple[float, float, float], list[Footstep], np.ndarray, list[int]]] = []
    # the start placement itself, when it is already within reach
    if region.contains(*start):
        plan, base = act_at(start)
        if plan.success:
            return finish(plan, base, [], np.zeros((0, 4)), None, [])
        if plan.fallback_applies:
            fallback_places.append((start, [], np.zeros((0, 4)), []))
        tally.add(plan.reason, plan.residual_m)
        last = plan

    def walk_there(plan: ActionPlan, base: np.ndarray, steps: list[Footstep], root_path: np.ndarray,
                   segments: list[int]) -> tuple[WholeBodyPlan | None, ActionPlan]:
        """The whole-body plan when the walk to the placement works; otherwise the action plan, failed, saying why."""
        if not steps:
            return finish(plan, base, [], root_path, None, []), plan
        t0 = time.perf_counter()
        assert gait is not None
        walk, check = _walk_within(robot, steps, q_stand, gait, drive, arm_cycle)
        why = "" if check is None or check.ok else (f"the walk asks too much of a joint even at a "
                                                     f"{walk.gait.period_s if walk.gait else 0:.2f} s step: "
                                                     f"{check.describe()}")
        stats["ms_pattern"] += (time.perf_counter() - t0) * 1e3
        # the legs, the sway of the pelvis and the feet beside the route: the walk itself is checked
        if walk.ik_unreachable or walk.limit_violations:
            why = (f"the legs cannot walk there ({walk.ik_unreachable} samples out of reach, "
                   f"{walk.limit_violations} outside the joint limits)")
        elif check is not None and not check.ok:
            pass  # why says it
        else:
            hit = _walk_collision(walk_checker, walk, (approach_checker, region))
            if hit is None:
                try:
                    return finish(plan, base, retime_steps(steps, walk.gait or gait), root_path, walk,
                                  segments), plan
                except PlannerError as exc:  # the stand-up at the placement
                    why = str(exc)
            else:
                why = f"the walk there collides at t={hit:.2f} s"
        stats["walks_rejected"] = stats.get("walks_rejected", 0) + 1
        return None, replace(plan, success=False, reason=why)
    fallback_at = t_begin + FALLBACK_AFTER_SHARE * p.time_limit_s
    fallback_after = max(1, int(FALLBACK_AFTER_SHARE * p.max_placements))
    budget_spent = False

    def try_fallbacks(last: ActionPlan | None) -> tuple[WholeBodyPlan | None, ActionPlan | None]:
        """The action with the joint-space fallback at the placements where the blending search failed (each once,
        the nearest first); the whole-body plan of the first that works, and the last action plan."""
        nonlocal deadline_at
        if p.joint_fallback and fallback_places:
            deadline_at += warm_up_fallback(robot, db)  # compiling is not planning (see warm_up_kernels)
        while p.joint_fallback and fallback_places and time.perf_counter() <= deadline_at:
            place, steps, root_path, segments = fallback_places.pop(0)
            plan, base = act_at(place, fallback=True)
            if plan.success:
                done, plan = walk_there(plan, base, steps, root_path, segments)
                if done is not None:
                    stats["joint_fallback"] = 1
                    return done, plan
            tally.add(f"in joint space: {plan.reason}")
            last = plan
        return None, last

    ustats = UnrollStats()
    t_search = time.perf_counter()
    guide = build_floor_guide(body_checker, q_stand, robot.base_height_m, region, (start[0], start[1])) \
        if p.floor_guide else None
    stats["ms_floor_guide"] = (time.perf_counter() - t_search) * 1e3
    node: WalkNode
    for node in unroll(graph, paths, transforms, start, region, sweep_collides, max_expansions=p.max_expansions,
                       stats=ustats, deadline=lambda: time.perf_counter() > deadline_at, guide=guide,
                       successors=successors, start_segments=_start_segments(robot, graph, paths, start, target),
                       near_only=_sideways(paths), near_m=SIDE_STEP_NEAR_M, sweeps_collide=sweeps_collide):
        stats["ms_walk_search"] += (time.perf_counter() - t_search) * 1e3
        root_path = walk_root_path(node, paths)
        steps = footsteps_along(root_path, robot.steps)
        place = _standing_placement(steps)
        base = robot.base_pose(*place)
        if body_checker.at(base).collides(q_stand) or not region.contains(*place) \
                or step_limit_violations(steps, robot.steps):
            t_search = time.perf_counter()
            continue
        if progress is not None:
            progress(f"placement {int(stats['placements_tried']) + 1}: ({place[0]:.2f}, {place[1]:.2f}) m, "
                     f"{math.degrees(place[2]):.0f} deg after {len(steps) - 2} steps")
        plan, base = act_at(place)
        stats["expansions"] = ustats.expansions
        segments = [n.segment for n in node.chain()]
        if plan.success:
            done, plan = walk_there(plan, base, steps, root_path, segments)
            if done is not None:
                return done
        elif plan.fallback_applies and len(fallback_places) < FALLBACK_PLACEMENTS:
            fallback_places.append((place, steps, root_path, segments))
        tally.add(plan.reason, plan.residual_m)
        last = plan
        if stats["placements_tried"] >= p.max_placements:
            budget_spent = True
            break
        if time.perf_counter() > deadline_at:
            break
        if stats["placements_tried"] >= fallback_after or time.perf_counter() > fallback_at:
            # half the budget is spent: the placements found so far, in joint space
            fallback_at, fallback_after = math.inf, p.max_placements + 1
            done, last = try_fallbacks(last)
            if done is not None:
                return done
        t_search = time.perf_counter()
    stats["expansions"] = ustats.expansions
    done, last = try_fallbacks(last)
    if done is not None:
        return done
    why = f" ({tally.describe()})" if tally.counts else ""
    if budget_spent:
        return failure(f"the placement budget ({p.max_placements}) was spent after {ustats.expansions} walk "
                       f"expansions{why}", last)
    if time.perf_counter() > deadline_at:
        return failure(f"time limit of {p.time_limit_s:.1f} s reached after {ustats.expansions} walk expansions and "
                       f"{int(stats['placements_tried'])} placements tried{why}", last)
    if stats["placements_tried"] == 0:
        return failure(f"no collision-free walk reaches within {lo:.2f}-{hi:.2f} m of the target "
                       f"({ustats.expansions} walk expansions, {ustats.swept_rejected} segments blocked)", last)
    searched = (f" the walk search found within its {p.max_expansions} expansions (the budget, --max-expansions)"
                if ustats.expansions >= p.max_expansions else " within reach")
    return failure(f"the action failed at all {int(stats['placements_tried'])} placements{searched}{why}", last)
