"""The robot model (paper Section III-A's character): URDF, kinematic tree and batched forward kinematics,
collision capsules, the robot's semantic parts (arms, legs, head, step limits), transforms and geometry."""

from .capsules import CapsuleSet
from .kinematics import KinematicTree
from .robot import ArmSpec, HeadSpec, LegSpec, Robot, StepLimits, load_robot
from .transforms import invert_transform, make_transform, rpy_to_matrix, transform_points
from .urdf import UrdfModel, parse_urdf, parse_urdf_string

__all__ = ["ArmSpec", "CapsuleSet", "HeadSpec", "KinematicTree", "LegSpec", "Robot", "StepLimits", "UrdfModel",
           "invert_transform", "load_robot", "make_transform", "parse_urdf", "parse_urdf_string", "rpy_to_matrix",
           "transform_points"]
