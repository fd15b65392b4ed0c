"""Loading a robot (model + servo map) and a scene, with the paths resolved the way users expect."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import planner
import retarget

from .action_files import register_actions_in

__all__ = ["CONFIG_DIR", "RobotConfig", "default_robot_path", "load_robot_config", "shipped_scene"]

CONFIG_DIR = Path(__file__).resolve().parent.parent / "configs"
SHIPPED_SCENES = ("light_switch", "point_over", "pour_table")
SHIPPED_ROBOTS = ("bw_humanoid", "bw_upper", "op3")


@dataclass(frozen=True)
class RobotConfig:
    robot: planner.Robot
    servo_map: retarget.ServoMap


def default_robot_path() -> Path:
    return CONFIG_DIR / "robots" / "bw_humanoid.toml"


def _resolve(kind: str, name_or_path: str | Path, shipped: tuple[str, ...]) -> Path:
    p = Path(name_or_path)
    if p.suffix == "" and str(name_or_path) in shipped:
        return CONFIG_DIR / kind / f"{name_or_path}.toml"
    return p


def shipped_scene(name_or_path: str | Path) -> Path:
    """A scene path; the bare names of shipped scenes (``light_switch``...) also work."""
    return _resolve("scenes", name_or_path, SHIPPED_SCENES)


def load_robot_config(name_or_path: str | Path) -> RobotConfig:
    """Robot model and servo map from one robot TOML (bare shipped names work too); the model's joint limits are
    the servo map's."""
    path = _resolve("robots", name_or_path, SHIPPED_ROBOTS)
    robot = planner.load_robot(path)
    for leg in robot.legs:  # what the walking pattern will need, checked where the file can be named
        try:
            planner.leg_geometry(robot, leg)
        except planner.RobotModelError as exc:
            raise planner.ConfigError(path, f"robot.legs.{leg}.joints", "a leg the walking pattern's closed-form IK "
                                      "drives (hip yaw, roll, pitch meeting; knee; ankle pitch, roll meeting; thigh "
                                      "and shank vertical at zero)", str(exc)) from None
    limits = {j.name: (j.lower, j.upper) for j in robot.tree.joints}
    servo_map = retarget.load_servo_map(path, limits)
    # the planner plans within what the servos allow (the servo map's limits lie within the URDF's)
    robot = robot.with_joint_limits({s.joint: (s.min_position_rad, s.max_position_rad) for s in servo_map.servos})
    return RobotConfig(robot, servo_map)


register_actions_in(CONFIG_DIR / "actions")  # the shipped actions, defined as data
