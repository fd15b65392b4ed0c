"""blendwalk planner: robot model, scenes, collision (and, as they land, action and locomotion planning).

Works in SI units (m, rad, s) and returns arrays and value objects; it never talks
to hardware and imports none of the other blendwalk packages.
"""

from .action_db import ActionDatabase, ExampleClip, build_action_database
from .action_planner import ActionPlan, PlannerParams, PlanStats, plan_action
from .capsules import CapsuleSet
from .collision import CollisionChecker, ObstacleSet
from .errors import CollisionError, ConfigError, PlannerError, RobotModelError, SceneError
from .inverse_blending import InverseBlendResult, inverse_blend
from .kinematics import KinematicTree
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

__all__ = [
    "ActionPlan", "PlanStats", "PlannerParams", "plan_action",
    "ActionDatabase", "ExampleClip", "InverseBlendResult", "build_action_database", "inverse_blend",
    "ACTIONS", "ArmSpec", "BoxObstacle", "CapsuleSet", "CollisionChecker", "CollisionError", "ConfigError",
    "CylinderObstacle", "HeadSpec", "KinematicTree", "LegSpec", "MeshObstacle", "Obstacle", "ObstacleSet",
    "Placement", "PlannerError", "PointCloudObstacle", "Robot", "RobotModelError", "Scene", "SceneError", "SdfGrid",
    "SphereObstacle", "StepLimits", "Target", "UrdfModel", "invert_transform", "load_robot", "load_scene",
    "make_transform", "parse_urdf", "parse_urdf_string", "rpy_to_matrix", "transform_points",
]
