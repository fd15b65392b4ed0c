"""Upper-body actions (paper Section IV): the example database, inverse blending, the bidirectional search in
(blend weights, time) space, its joint-space fallback, and the humanlikeness metrics."""

from .action_db import MAX_EXAMPLE_JOINT_SPEED_RAD_S, ActionDatabase, ExampleClip, build_action_database, example_jumps
from .action_planner import ActionPlan, PlannerParams, PlanStats, plan_action
from .action_spec import (
    ActionSpec,
    action_names,
    action_spec,
    load_action_spec,
    register_action,
    unregister_action,
)
from .inverse_blending import InverseBlendResult, inverse_blend

__all__ = ["ActionDatabase", "ActionPlan", "ActionSpec", "action_names", "action_spec", "load_action_spec",
           "register_action", "unregister_action", "ExampleClip", "InverseBlendResult", "PlanStats", "PlannerParams",
           "build_action_database", "inverse_blend", "plan_action", "MAX_EXAMPLE_JOINT_SPEED_RAD_S", "example_jumps"]
