"""blendwalk planner: robot model, scenes, collision, action planning, locomotion and whole-body planning.

Grouped as the paper is: ``model`` (the robot), ``collision`` (scenes and checks),
``actions`` (Section IV: databases, inverse blending, the blending-space search),
``locomotion`` (Section III: the motion graph, A*, footsteps, the walking pattern), and
``whole_body`` (Fig. 3: walking to placements handed to the action planner).

Works in SI units (m, rad, s) and returns arrays and value objects; it never talks
to hardware and imports none of the other blendwalk packages.
"""

from .actions import (
    MAX_EXAMPLE_JOINT_SPEED_RAD_S,
    ActionDatabase,
    ActionPlan,
    ActionSpec,
    ExampleClip,
    InverseBlendResult,
    PlannerParams,
    PlanStats,
    action_names,
    action_spec,
    build_action_database,
    example_jumps,
    inverse_blend,
    load_action_spec,
    plan_action,
    register_action,
    unregister_action,
)
from .collision import (
    BoxObstacle,
    CollisionChecker,
    CylinderObstacle,
    MeshObstacle,
    Obstacle,
    ObstacleSet,
    Placement,
    PointCloudObstacle,
    Scene,
    SdfGrid,
    SphereObstacle,
    Target,
    load_scene,
)
from .errors import CollisionError, ConfigError, PlannerError, RobotModelError, SceneError
from .locomotion import (
    Footstep,
    LegGeometry,
    PreviewController,
    ReachRegion,
    SegmentPath,
    WalkingPattern,
    WalkNode,
    footsteps_along,
    generate_walk,
    leg_geometry,
    segment_paths,
    sole_rectangle,
    solve_leg,
    solve_leg_batch,
    step_limit_violations,
    transition_transforms,
    unroll,
    zmp_support_margins,
)
from .model import (
    ArmSpec,
    CapsuleSet,
    HeadSpec,
    KinematicTree,
    LegSpec,
    Robot,
    StepLimits,
    UrdfModel,
    invert_transform,
    load_robot,
    make_transform,
    parse_urdf,
    parse_urdf_string,
    rpy_to_matrix,
    transform_points,
)
from .whole_body import WholeBodyParams, WholeBodyPlan, plan_whole_body, scene_conflicts

__all__ = [
    "ActionSpec", "action_names", "action_spec", "load_action_spec", "register_action", "unregister_action",
    "ActionPlan", "PlanStats", "PlannerParams", "plan_action",
    "ActionDatabase", "ExampleClip", "InverseBlendResult", "build_action_database", "inverse_blend",
    "MAX_EXAMPLE_JOINT_SPEED_RAD_S", "example_jumps",
    "ArmSpec", "BoxObstacle", "CapsuleSet", "CollisionChecker", "CollisionError", "ConfigError",
    "CylinderObstacle", "HeadSpec", "KinematicTree", "LegSpec", "MeshObstacle", "Obstacle", "ObstacleSet",
    "Placement", "PlannerError", "PointCloudObstacle", "Robot", "RobotModelError", "Scene", "SceneError", "SdfGrid",
    "SphereObstacle", "StepLimits", "Target", "UrdfModel", "invert_transform", "load_robot", "load_scene",
    "make_transform", "parse_urdf", "parse_urdf_string", "rpy_to_matrix", "transform_points",
    "Footstep", "footsteps_along", "step_limit_violations", "LegGeometry", "leg_geometry", "solve_leg",
    "solve_leg_batch", "ReachRegion", "SegmentPath", "WalkNode", "segment_paths", "transition_transforms", "unroll",
    "WalkingPattern", "generate_walk", "sole_rectangle", "zmp_support_margins", "PreviewController",
    "WholeBodyParams", "WholeBodyPlan", "plan_whole_body", "scene_conflicts",
]
