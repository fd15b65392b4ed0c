"""Actions as data: ``configs/actions/<name>/action.toml`` (planner.load_action_spec), registered for the planner.

The shipped four (point, reach, press, pour) are registered when :mod:`blendwalk.config` is imported; an action
defined beside your own clips (``DIR/<name>/action.toml``) when those clips are read (``--clips DIR``).
"""

from __future__ import annotations

from pathlib import Path

import planner

__all__ = ["ACTION_FILE", "SHIPPED_ACTION_ORDER", "register_actions_in"]

ACTION_FILE = "action.toml"
SHIPPED_ACTION_ORDER = ("point", "reach", "press", "pour")  # the paper's four, in the order the errors list them


def register_actions_in(folder: Path) -> list[str]:
    """Register the actions defined in ``folder/<name>/action.toml`` (planner.load_action_spec); their names."""
    names = []
    paths = sorted(folder.glob(f"*/{ACTION_FILE}"), key=lambda p: (
        SHIPPED_ACTION_ORDER.index(p.parent.name) if p.parent.name in SHIPPED_ACTION_ORDER else 99, p.parent.name))
    for path in paths:
        spec = planner.load_action_spec(path)
        if spec.name != path.parent.name:
            raise planner.ConfigError(path, "action.name", f"the folder's name, {path.parent.name!r}", repr(spec.name))
        planner.register_action(spec)
        names.append(spec.name)
    return names
