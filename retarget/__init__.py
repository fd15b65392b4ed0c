"""blendwalk retarget: human mocap (BVH) onto robot joints; joint radians <-> servo units, servo maps.

May import :mod:`planner` value types; never imports drivers or sim.
"""

from .bvh import BvhError, BvhJoint, BvhMotion, parse_bvh, read_bvh, write_bvh
from .errors import RetargetError
from .human_to_robot import RETARGET_VERSION, LimbRetarget, SkeletonMap, load_skeleton_map, retarget_arms
from .mirror import acting_arm, lateral_axis, mirror_motion, mirror_partners
from .servo_map import BusConfig, ServoMap, ServoSpec, load_servo_map
from .servo_mapping import ServoTrajectory, TimeScaling, joint_mismatch, times_problem, to_servo_trajectory
from .servo_models import SERVO_MODELS, ServoModel, servo_model

__all__ = [
    "RETARGET_VERSION", "SERVO_MODELS", "LimbRetarget", "BusConfig", "BvhError", "BvhJoint", "BvhMotion",
    "RetargetError", "ServoMap", "ServoModel", "ServoSpec", "SkeletonMap", "load_servo_map", "load_skeleton_map",
    "parse_bvh", "read_bvh", "retarget_arms", "servo_model", "write_bvh", "ServoTrajectory", "TimeScaling",
    "joint_mismatch", "times_problem", "to_servo_trajectory", "acting_arm", "lateral_axis", "mirror_motion",
    "mirror_partners",
]
