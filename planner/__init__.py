"""blendwalk planner: robot model, scenes, collision, action planning, locomotion and whole-body planning.

Works in SI units (m, rad, s) and returns arrays and value objects; it never talks
to hardware and imports none of the other blendwalk packages.
"""

from .action_db import ActionDatabase, ExampleClip, build_action_database
from .action_planner import ActionPlan, PlannerParams, PlanStats, plan_action
from .capsules import CapsuleSet
from .collision import CollisionChecker, ObstacleSet
from .errors import CollisionError, ConfigError, PlannerError, RobotModelError, SceneError
from .footsteps import Footstep, footsteps_along, step_limit_violations
from .inverse_blending import InverseBlendResult, inverse_blend
from .kinematics import KinematicTree
from .leg_ik import LegGeometry, leg_geometry, solve_leg, solve_leg_batch
from .locomotion import ReachRegion, SegmentPath, WalkNode, segment_paths, transition_transforms, unroll
from .obstacles import (
    BoxObstacle,
    CylinderObstacle,
    MeshObstacle,
    Obstacle,
    PointCloudObstacle,
    SdfGrid,
    SphereObstacle,
)
from .robot import ArmSpec, HeadSpec, LegSpec, Robot, StepLimits, load_robot
from .scene import ACTIONS, Placement, Scene, Target, load_scene
from .transforms import invert_transform, make_transform, rpy_to_matrix, transform_points
from .urdf import UrdfModel, parse_urdf, parse_urdf_string
from .walking_pattern import WalkingPattern, generate_walk, sole_rectangle, zmp_support_margins
from .whole_body import WholeBodyParams, WholeBodyPlan, plan_whole_body
from .zmp import PreviewController

__all__ = [
    "ActionPlan", "PlanStats", "PlannerParams", "plan_action",
    "ActionDatabase", "ExampleClip", "InverseBlendResult", "build_action_database", "inverse_blend",
    "ACTIONS", "ArmSpec", "BoxObstacle", "CapsuleSet", "CollisionChecker", "CollisionError", "ConfigError",
    "CylinderObstacle", "HeadSpec", "KinematicTree", "LegSpec", "MeshObstacle", "Obstacle", "ObstacleSet",
    "Placement", "PlannerError", "PointCloudObstacle", "Robot", "RobotModelError", "Scene", "SceneError", "SdfGrid",
    "SphereObstacle", "StepLimits", "Target", "UrdfModel", "invert_transform", "load_robot", "load_scene",
    "make_transform", "parse_urdf", "parse_urdf_string", "rpy_to_matrix", "transform_points",
    "Footstep", "footsteps_along", "step_limit_violations", "LegGeometry", "leg_geometry", "solve_leg",
    "solve_leg_batch", "ReachRegion", "SegmentPath", "WalkNode", "segment_paths", "transition_transforms", "unroll",
    "WalkingPattern", "generate_walk", "sole_rectangle", "zmp_support_margins", "PreviewController",
    "WholeBodyParams", "WholeBodyPlan", "plan_whole_body",
]
