"""Exception tree of the planner package.

Every error carries its evidence as attributes so that callers (and the CLI) can
print one clear line and tools can inspect what went wrong.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["CollisionError", "ConfigError", "PlannerError", "RobotModelError", "SceneError"]


class PlannerError(Exception):
    """Base class of every error raised by :mod:`planner`."""


class ConfigError(PlannerError):
    """A configuration file (URDF, robot TOML, servo map, scene) is malformed or inconsistent.

    Attributes:
        path: the file at fault (``None`` for in-memory input).
        field: a dotted path to the offending field, e.g. ``servos.l_el.min_position_rad``.
        expected: what a valid value looks like.
        got: a short representation of what was found (may be empty).
    """

    def __init__(self, path: str | Path | None, field: str, expected: str, got: str = "") -> None:
        self.path = None if path is None else Path(path)
        self.field = field
        self.expected = expected
        self.got = got
        where = f"{self.path}" if self.path is not None else "<input>"
        found = f" (got {got})" if got else ""
        super().__init__(f"{where}: {field}: expected {expected}{found}")


class RobotModelError(PlannerError):
    """A robot model is used in a way it does not support (unknown joint, wrong vector size...)."""


class SceneError(PlannerError):
    """A scene cannot be built from the given obstacles."""


class CollisionError(PlannerError):
    """A collision query was given inconsistent input."""
