"""Locomotion (paper Section III): the motion graph of walking clips, its A* unrolling with a floor-plan guide,
footsteps, and the walking pattern (ZMP preview control, analytic leg IK) that turns them into leg motion."""

from .astar import ReachRegion, SegmentPath, WalkNode, segment_paths, transition_transforms, unroll
from .footsteps import Footstep, footsteps_along, step_limit_violations
from .leg_ik import LegGeometry, leg_geometry, solve_leg, solve_leg_batch
from .walking_pattern import WalkingPattern, generate_walk, sole_rectangle, zmp_support_margins
from .zmp import PreviewController

__all__ = ["Footstep", "LegGeometry", "PreviewController", "ReachRegion", "SegmentPath", "WalkNode",
           "WalkingPattern", "footsteps_along", "generate_walk", "leg_geometry", "segment_paths", "sole_rectangle",
           "solve_leg", "solve_leg_batch", "step_limit_violations", "transition_transforms", "unroll",
           "zmp_support_margins"]
