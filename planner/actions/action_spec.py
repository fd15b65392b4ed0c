"""What an action is, as data: its target's kind, its tolerance, whether the hand may touch, where to stand.

An action is defined by a TOML file (``configs/actions/<name>/action.toml`` beside its example clips)::

    [action]
    name = "press"
    target = "position"        # "position": the hand goes to the target; "direction": its pointing ray passes it
    tolerance_m = 0.002        # how near the hand (or the ray) must come
    contact = true             # the hand may touch the obstacle the target sits on (a switch on a wall)
    stance_m = [0.08, 0.24]    # distances on the floor from the target to the body's placements tried: a position
                               # target's are measured on the examples (where their strokes at its height end) and
                               # kept within these; a pointing target's ring is this wide, from where the examples'
                               # steepest ray reaches it (planner.whole_body.stance_from_coverage)
    arms = ["left", "right"]   # the arms its examples may act with (leave out for any)
    approach_tolerance_deg = 15  # a target's orientation is honoured: the hand's last 2 cm run within this of its
                                 # x axis (the direction into the surface); leave out for actions that take none
    contact_depth_m = 0.003    # a contact action aims this far past its target, straight ahead of the body (a press
                               # pushes its button in; servo sag would otherwise leave the hand short); default 0

Definitions are registered by name (:func:`register_action`, as ``blendwalk`` does for the shipped four and for
those beside your clips) and looked up by the planner through the database's action name (:func:`action_spec`).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

from ..errors import PlannerError
from ..model.config_fields import Fields, load_toml

__all__ = ["ACTION_TARGETS", "ActionSpec", "action_names", "action_spec", "load_action_spec", "register_action",
           "unregister_action"]

ACTION_TARGETS = ("position", "direction")
MAX_TOLERANCE_M = 0.1
MAX_STANCE_M = 5.0
MAX_APPROACH_TOLERANCE_DEG = 90.0
MAX_CONTACT_DEPTH_M = 0.05
NAME_RE = re.compile(r"^[a-z][a-z0-9_]{0,31}$")


@dataclass(frozen=True)
class ActionSpec:
    name: str
    target: str  # "position" or "direction"
    tolerance_m: float
    contact: bool
    stance_m: tuple[float, float]
    arms: tuple[str, ...] = ()  # empty: any arm
    approach_tolerance_deg: float | None = None  # None: a target orientation means nothing to this action
    contact_depth_m: float = 0.0  # how far past the target, straight ahead of the body, a contact action aims

    @property
    def takes_orientation(self) -> bool:
        """A target's orientation sets the direction the hand moves in at the stroke."""
        return self.approach_tolerance_deg is not None

    @property
    def points(self) -> bool:
        """The target is a direction (the pointing ray passes through it), not a place for the hand."""
        return self.target == "direction"


_REGISTRY: dict[str, ActionSpec] = {}


def load_action_spec(path: str | Path) -> ActionSpec:
    """An action definition from its TOML (see the module's text); ConfigError naming the field on bad input."""
    p = Path(path)
    f = Fields(load_toml(p), p).table("action")
    f.reject_unknown(["name", "target", "tolerance_m", "contact", "stance_m", "arms", "approach_tolerance_deg",
                      "contact_depth_m"])
    name = f.string("name")
    if not NAME_RE.match(name):
        raise f.error("name", "a lower-case name of letters, digits and _ (up to 32), e.g. 'wave'", repr(name))
    stance = f.vector("stance_m", 2, limit=MAX_STANCE_M)
    if not 0.0 <= stance[0] < stance[1]:
        raise f.error("stance_m", "[nearest, farthest] distances with 0 <= nearest < farthest", list(stance))
    arms = tuple(f.strings("arms")) if f.has("arms") else ()
    target = f.string("target", choices=ACTION_TARGETS)
    approach = None
    if f.has("approach_tolerance_deg"):
        if target != "position":
            raise f.error("approach_tolerance_deg", "nothing for a 'direction' target (a pointing ray has no approach)",
                          f.data["approach_tolerance_deg"])
        approach = f.number("approach_tolerance_deg", positive=True, maximum=MAX_APPROACH_TOLERANCE_DEG)
    contact = f.boolean("contact", False)
    depth = 0.0
    if f.has("contact_depth_m"):
        if not contact or target != "position":
            raise f.error("contact_depth_m", "nothing for an action without contact = true and target = 'position'",
                          f.data["contact_depth_m"])
        depth = f.number("contact_depth_m", positive=True, maximum=MAX_CONTACT_DEPTH_M)
    return ActionSpec(name, target, f.number("tolerance_m", positive=True, maximum=MAX_TOLERANCE_M), contact,
                      (float(stance[0]), float(stance[1])), arms, approach, depth)


def register_action(spec: ActionSpec) -> None:
    _REGISTRY[spec.name] = spec


def unregister_action(name: str) -> None:
    """Forget the definition of ``name`` (nothing when it has none)."""
    _REGISTRY.pop(name, None)


def action_names() -> tuple[str, ...]:
    """The registered actions, in the order they were registered."""
    return tuple(_REGISTRY)


def action_spec(name: str) -> ActionSpec:
    try:
        return _REGISTRY[name]
    except KeyError:
        known = ", ".join(_REGISTRY) or "none yet"
        raise PlannerError(f"unknown action {name!r}; defined: {known} (an action is defined by an action.toml "
                           "beside its clips)") from None
