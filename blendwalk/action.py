"""Planning a scene: walk to a placement near the target and act there (the whole-body planner, paper Fig. 3).

For a legged robot the motion graph of the walking clips is unrolled from the scene's
start placement and every placement within the action's reach is handed to the action
planner (:func:`planner.plan_whole_body`); a robot on a stand acts from where it is.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

import planner
from planner.actions.action_planner import ActionPlan, PlanStats
from planner.model.drive import JointDrive
from planner.whole_body import WholeBodyParams, WholeBodyPlan, plan_whole_body

from .databases import DEFAULT_SKELETON_MAP, load_action_database
from .locomotion import DEFAULT_THRESHOLD, cached_graph, gait_for, walking_for

__all__ = ["PlacedPlan", "acted_with", "plan_scene_action", "upper_body_links"]


def upper_body_links(robot: planner.Robot) -> list[str]:
    """Links that move during an action: both arms (from the shoulder down) and the head."""
    names = set()
    for arm in robot.arms.values():
        first = robot.tree.tree_joint_names.index(arm.joint_names[0]) + 1
        for k in range(first, robot.tree.n_links):
            j = k
            while j > 0 and j != first:
                j = robot.tree.parent_of_link(j)
            if j == first:
                names.add(robot.tree.link_names[k])
    if robot.head is not None:
        names.add(robot.tree.link_names[robot.head.camera_link])
        names.add("head")
    bearing = {robot.tree.link_names[int(i)] for i in robot.capsules.link}
    return sorted(n for n in names if n in bearing)


@dataclass(frozen=True)
class PlacedPlan:
    """A scene's plan: the whole body (walk and action) and, for pictures, the action where it is done."""

    placement: planner.Placement
    base_pose: np.ndarray
    target_in_root_m: np.ndarray
    plan: ActionPlan
    checker: planner.CollisionChecker
    tried: int
    database: planner.ActionDatabase
    whole_body: WholeBodyPlan


def arms_nearest_first(robot: planner.Robot, scene: planner.Scene) -> list[str]:
    """The robot's arms by the distance from their shoulder (the robot at rest at its start) to the target."""
    poses = robot.tree.fk(robot.home(), robot.base_pose(scene.start.x_m, scene.start.y_m, scene.start.yaw_rad))
    target = scene.target.position_in_world_m
    # (the shoulder's centre: ArmSpec.shoulder_link is the body link the arm hangs from, the same for both arms)
    return sorted(robot.arms, key=lambda a: float(np.linalg.norm(poses[robot.shoulder_centre_link(a), :3, 3] - target)))


# A scene that names no arm: each arm is first planned with this share of the whole-body work budgets
FIRST_PASS_BUDGET_SHARE = 0.25


def _ran_out(wb: WholeBodyPlan, params: WholeBodyParams) -> bool:
    """Whether a failed whole-body search stopped on its work budgets (not for want of places to try)."""
    return (wb.stats.get("expansions", 0) >= params.max_expansions or wb.placements_tried >= params.max_placements)


def plan_scene_action(scene: planner.Scene, robot: planner.Robot, seed: int = 0, params: WholeBodyParams | None = None,
                      progress: Callable[[str], None] | None = None,
                      drive: JointDrive | None = None, clips: Path | None = None,
                      skeleton_map: Path | None = None, walks: Path | None = None,
                      walk_threshold: float = DEFAULT_THRESHOLD) -> PlacedPlan | None:
    """Plan the scene's action, walking first when the robot has legs (``plan.success`` says whether it worked).
    With ``drive`` (blendwalk.limits.joint_drive) the plan is timed within the servos' limits: the walk with the
    fastest gait the joints can follow (unless ``params`` names one), the rest re-timed where it must be.
    ``clips`` is a folder of ``<action>/*.bvh`` examples to use instead of the shipped ones, ``walks`` a folder of
    walking clips for the motion graph (both with their joints named by ``skeleton_map``, or each clip's convention
    recognised when it is None; the graph's transitions within ``walk_threshold``)."""
    if drive is not None and robot.legged and (params is None or params.gait is None):
        params = replace(params or WholeBodyParams(), gait=gait_for(robot, drive))
    target = scene.target.position_in_world_m
    if scene.target.arm is None and len(robot.arms) > 1:  # the arm nearer the target first, then the other
        allowed = planner.action_spec(scene.target.action).arms  # an action defined for some arms only
        arms = [a for a in arms_nearest_first(robot, scene) if not allowed or a in allowed]
        full = params or WholeBodyParams()
        # each arm first with a share of the work budgets, so that an arm that cannot act there (the nearer shoulder
        # may be the wrong side once the body faces the target) does not spend them all before the other is tried;
        # then, with the whole budgets, the arms whose first search ran out of them
        first = replace(full, max_expansions=max(1, int(FIRST_PASS_BUDGET_SHARE * full.max_expansions)),
                        max_placements=max(1, int(FIRST_PASS_BUDGET_SHARE * full.max_placements)))
        failed: dict[str, PlacedPlan] = {}
        for budget in (first, full):
            for arm in arms:
                if budget is full and not _ran_out(failed[arm].whole_body, first):
                    continue
                placed = plan_scene_action(replace(scene, target=replace(scene.target, arm=arm)), robot, seed,
                                           budget, progress, drive, clips, skeleton_map, walks, walk_threshold)
                if placed is not None and placed.plan.success:
                    return placed
                if placed is not None:
                    failed[arm] = placed
        if len(failed) < 2:
            return next(iter(failed.values()), None)
        # the nearer arm's attempt, with why each arm failed
        nearer = failed[arms[0]]
        why = "; ".join(f"the {arm} arm: {failed[arm].plan.reason}" for arm in arms)
        return replace(nearer, plan=replace(nearer.plan, reason=why),
                       whole_body=replace(nearer.whole_body, reason=why))
    arm = scene.target.arm or next(iter(robot.arms))
    db = load_action_database(robot, scene.target.action, arm, clips,
                              skeleton_map=skeleton_map if clips is not None else DEFAULT_SKELETON_MAP)
    body = planner.CollisionChecker(robot, scene.obstacles, self_collision=False)
    upper = planner.CollisionChecker(robot, body.obstacle_set, links=upper_body_links(robot))
    walking = walking_for(robot, cached_graph(walks, skeleton_map, walk_threshold) if walks is not None and
                          robot.legged else None)
    start = (scene.start.x_m, scene.start.y_m, scene.start.yaw_rad)
    wb = plan_whole_body(robot, db, body, upper, target, start, walking.graph if walking else None,
                         walking.paths if walking else None, walking.transforms if walking else None,
                         params=params, seed=seed, progress=progress,
                         successors=walking.successors if walking else None,
                         arm_cycle=walking.arm_cycle if walking else None, drive=drive,
                         approach_in_world=scene.target.approach_in_world)
    if wb.action is None:  # nothing got as far as the action planner
        return PlacedPlan(planner.Placement(*start), robot.base_pose(*start), np.zeros(3),
                          _failed_action(wb.reason, robot), upper, wb.placements_tried, db, wb)
    base = wb.action_base if wb.action_base is not None else robot.base_pose(*wb.placement)
    target_in_root = planner.transform_points(planner.invert_transform(base), target[None])[0]
    plan = wb.action if wb.success else replace(wb.action, success=False, reason=wb.reason)
    return PlacedPlan(planner.Placement(*wb.placement), base, target_in_root, plan, upper.at(base),
                      wb.placements_tried, db, wb)


def acted_with(scene: planner.Scene, arm: str) -> planner.Scene:
    """``scene`` with its target's arm set to ``arm``, the one the plan acts with (a scene may name none: the
    planner then chose). The dry run, its judge and the closed loop's re-plan use the scene's arm."""
    return scene if scene.target.arm == arm else replace(scene, target=replace(scene.target, arm=arm))


def _failed_action(reason: str, robot: planner.Robot) -> ActionPlan:
    empty = np.zeros((0, robot.tree.n_q))
    return ActionPlan(False, reason, np.zeros(0), empty, -1, [], PlanStats(), np.zeros(0), float("nan"), empty,
                      np.zeros(0, bool))
