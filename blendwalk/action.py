"""Planning a scene's action from a body placement near the target (until locomotion lands: a placement search).

The paper's coordination (Fig. 3) hands each candidate body placement to the action
planner with a fixed budget and moves on when it fails. Without the locomotion planner
the candidates are placements facing the target at a few distances and sideways offsets.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

import planner
from planner.action_planner import ActionPlan, PlannerParams, plan_action

from .databases import load_action_database

__all__ = ["PlacedPlan", "plan_scene_action", "upper_body_links"]

# Sideways offsets (toward the robot's left, m) and distances short of the target (m) tried, in order;
# pointing works from further away (the paper: the proximity threshold is action-dependent).
_LATERAL_OFFSETS_M = (0.06, 0.03, 0.09, 0.0, 0.12, -0.03)
_STANDOFF_DISTANCES_M = {"point": (0.6, 0.5, 0.7, 0.4, 0.8, 0.3),
                         "default": (0.16, 0.14, 0.18, 0.12, 0.10, 0.20, 0.08, 0.22, 0.26)}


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
    placement: planner.Placement
    base_pose: np.ndarray
    target_in_root_m: np.ndarray
    plan: ActionPlan
    checker: planner.CollisionChecker
    tried: int
    database: planner.ActionDatabase


def plan_scene_action(scene: planner.Scene, robot: planner.Robot, seed: int = 0,
                      params: PlannerParams | None = None) -> PlacedPlan | None:
    """Try placements in front of the target; the first one whose action plan succeeds wins."""
    arm = scene.target.arm or next(iter(robot.arms))
    db = load_action_database(robot, scene.target.action, arm)
    target = scene.target.position_in_world_m
    heading = float(np.arctan2(target[1] - scene.start.y_m, target[0] - scene.start.x_m))
    forward = np.array([np.cos(heading), np.sin(heading)])
    left = np.array([-forward[1], forward[0]])
    whole_body = planner.CollisionChecker(robot, scene.obstacles)
    upper = planner.CollisionChecker(robot, whole_body.obstacle_set, links=upper_body_links(robot))
    if not robot.legged:  # a robot on a stand stays where the scene puts it
        candidates = [(scene.start.x_m, scene.start.y_m)]
        heading = scene.start.yaw_rad
    else:
        distances = _STANDOFF_DISTANCES_M.get(scene.target.action, _STANDOFF_DISTANCES_M["default"])
        # the start placement first (the robot may already be where it can act), then the ring in front
        candidates = [(scene.start.x_m, scene.start.y_m)] + [
            tuple(target[:2] - d * forward + lat * left) for lat in _LATERAL_OFFSETS_M for d in distances]
    last: PlacedPlan | None = None
    for tried, (x, y) in enumerate(candidates, start=1):
        base = robot.base_pose(float(x), float(y), heading)
        if whole_body.at(base).collides(robot.home()):
            continue
        target_in_root = planner.transform_points(planner.invert_transform(base), target[None])[0]
        checker = upper.at(base)
        plan = plan_action(robot, db, checker, target_in_root, q_a=robot.home(), params=params, seed=seed)
        last = PlacedPlan(planner.Placement(float(x), float(y), heading), base, target_in_root, plan, checker, tried, db)
        if plan.success:
            return last
    return last
