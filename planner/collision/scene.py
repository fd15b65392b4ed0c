"""Scenes: obstacles, the action target and the robot's start placement, from TOML.

Format (all lengths in metres, angles in degrees where the key says ``_deg``)::

    [scene]
    name = "light_switch"
    robot = "../robots/bw_humanoid.toml"      # optional default robot

    [start]                                    # where the robot stands at first
    xy_m = [0.0, 0.0]
    yaw_deg = 0.0

    [target]
    action = "press"                           # point | reach | press | pour
    position_m = [0.6, 0.0, 0.42]
    orientation_rpy_deg = [0, 0, 0]            # optional: the target frame's x axis is the direction the hand
                                               # moves into it (a press into a wall facing the robot: [0, 0, 0])
    arm = "right"                              # optional

    [[obstacle]]
    name = "wall"
    type = "box"                               # box | sphere | cylinder | mesh | pointcloud
    size_m = [0.05, 1.0, 0.8]
    xyz_m = [0.7, 0.0, 0.4]
    rpy_deg = [0, 0, 0]

Mesh obstacles take ``file`` (OBJ/STL/PLY) and an optional ``scale``; point clouds take
``file`` (PLY/PCD) and ``point_radius_m``. Files are relative to the scene file.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import ConfigError
from ..model.config_fields import Fields, load_toml
from ..model.transforms import make_transform
from .mesh_files import read_mesh, read_point_cloud
from .obstacles import (
    CLOUD_SUFFIXES,
    MESH_SUFFIXES,
    OBSTACLE_KINDS,
    BoxObstacle,
    CylinderObstacle,
    MeshObstacle,
    Obstacle,
    PointCloudObstacle,
    SphereObstacle,
)

__all__ = ["Placement", "Scene", "Target", "load_scene"]

# Bounds that keep a run finite (a 1e308 coordinate would size the floor guide's grid and the walk search): a scene is
# a room or a floor, not a city.
MAX_EXTENT_M = 100.0
MAX_ANGLE_DEG = 3600.0
MAX_MESH_SCALE = 1000.0


@dataclass(frozen=True)
class Target:
    action: str
    position_in_world_m: np.ndarray
    orientation_in_world: np.ndarray | None = None  # 3x3 rotation, when given
    arm: str | None = None

    @property
    def approach_in_world(self) -> np.ndarray | None:
        """The unit direction the hand moves in at the stroke (the orientation's x axis), when one is given."""
        return None if self.orientation_in_world is None else np.asarray(self.orientation_in_world)[:, 0].copy()


@dataclass(frozen=True)
class Placement:
    """The robot's root on the floor: position (m) and heading (rad) about world Z."""

    x_m: float
    y_m: float
    yaw_rad: float


@dataclass(frozen=True)
class Scene:
    name: str
    obstacles: tuple[Obstacle, ...]
    target: Target
    start: Placement
    robot_path: Path | None = None
    description: str = ""
    source: Path | None = None

    @property
    def triangle_count(self) -> int:
        return sum(o.triangle_count for o in self.obstacles)

    def obstacle(self, name: str) -> Obstacle:
        for o in self.obstacles:
            if o.name == name:
                return o
        raise KeyError(name)


def _pose(f: Fields) -> np.ndarray:
    xyz = f.vector("xyz_m", 3, (0.0, 0.0, 0.0), limit=MAX_EXTENT_M)
    rpy = np.radians(f.vector("rpy_deg", 3, (0.0, 0.0, 0.0), limit=MAX_ANGLE_DEG))
    return make_transform(xyz, rpy)


def _obstacle(f: Fields, index: int) -> Obstacle:
    kind = f.string("type", choices=OBSTACLE_KINDS)
    name = f.string("name", f"obstacle{index}")
    common = ["name", "type", "xyz_m", "rpy_deg"]
    pose = _pose(f)
    if kind == "box":
        f.reject_unknown(common + ["size_m"])
        return BoxObstacle(name, pose, f.vector("size_m", 3, positive=True, limit=MAX_EXTENT_M))
    if kind == "sphere":
        f.reject_unknown(common + ["radius_m"])
        return SphereObstacle(name, pose, f.number("radius_m", positive=True, maximum=MAX_EXTENT_M))
    if kind == "cylinder":
        f.reject_unknown(common + ["radius_m", "height_m"])
        return CylinderObstacle(name, pose, f.number("radius_m", positive=True, maximum=MAX_EXTENT_M),
                                f.number("height_m", positive=True, maximum=MAX_EXTENT_M))
    path = f.file("file")
    if kind == "mesh":
        f.reject_unknown(common + ["file", "scale"])
        if path.suffix.lower() not in MESH_SUFFIXES:
            raise f.error("file", "a mesh file (" + ", ".join(MESH_SUFFIXES) + ")", path.name)
        scale = f.number("scale", 1.0, positive=True, maximum=MAX_MESH_SCALE)
        try:
            vertices, triangles = read_mesh(path)
        except ConfigError as exc:
            raise f.error("file", f"{exc.expected} ({exc.field} of {path.name})", exc.got) from None
        if triangles.shape[0] == 0:
            raise f.error("file", "a mesh with at least one triangle", f"{path.name}: empty or unreadable")
        if not np.all(np.isfinite(vertices)):
            raise f.error("file", "a mesh with finite vertex coordinates", f"{path.name}: NaN or inf")
        _within_extent(f, "file", path, vertices * scale)
        return MeshObstacle(name, pose, vertices * scale, triangles, path)
    f.reject_unknown(common + ["file", "point_radius_m"])
    if path.suffix.lower() not in CLOUD_SUFFIXES:
        raise f.error("file", "a point-cloud file (" + ", ".join(CLOUD_SUFFIXES) + ")", path.name)
    try:
        points = read_point_cloud(path)
    except ConfigError as exc:
        raise f.error("file", f"{exc.expected} ({exc.field} of {path.name})", exc.got) from None
    if points.shape[0] == 0:
        raise f.error("file", "a point cloud with at least one point", f"{path.name}: empty or unreadable")
    if not np.all(np.isfinite(points)):
        raise f.error("file", "a point cloud with finite coordinates", f"{path.name}: NaN or inf")
    _within_extent(f, "file", path, points)
    return PointCloudObstacle(name, pose, points, f.number("point_radius_m", 0.005, positive=True), path)


def _within_extent(f: Fields, key: str, path: Path, points: np.ndarray) -> None:
    reach = float(np.abs(points).max()) if points.size else 0.0
    if reach > MAX_EXTENT_M:
        raise f.error(key, f"coordinates (after scale) within +-{MAX_EXTENT_M:g} m of the obstacle's origin",
                      f"{path.name}: a point {reach:.3g} m away (a file in millimetres? set scale = 0.001)")


def load_scene(path: str | Path) -> Scene:
    """Load a scene TOML. Raises :class:`~planner.errors.ConfigError` naming file and field on bad input."""
    p = Path(path)
    root = Fields(load_toml(p), p)
    root.reject_unknown(["scene", "start", "target", "obstacle"])
    sf = root.table("scene")
    sf.reject_unknown(["name", "description", "robot"])
    robot_path = sf.file("robot") if sf.has("robot") else None
    start = Placement(0.0, 0.0, 0.0)
    if root.has("start"):
        st = root.table("start")
        st.reject_unknown(["xy_m", "yaw_deg"])
        xy = st.vector("xy_m", 2, (0.0, 0.0), limit=MAX_EXTENT_M)
        yaw = st.number("yaw_deg", 0.0, minimum=-MAX_ANGLE_DEG, maximum=MAX_ANGLE_DEG)
        start = Placement(float(xy[0]), float(xy[1]), float(np.radians(yaw)))
    tf = root.table("target")
    tf.reject_unknown(["action", "position_m", "orientation_rpy_deg", "arm"])
    orientation = None
    if tf.has("orientation_rpy_deg"):
        orientation = make_transform(None, np.radians(tf.vector("orientation_rpy_deg", 3, limit=MAX_ANGLE_DEG)))[:3, :3]
    from ..actions.action_spec import action_names, action_spec  # (here: the actions package imports this one)

    action = tf.string("action", choices=action_names())
    if orientation is not None and not action_spec(action).takes_orientation:
        takes = [a for a in action_names() if action_spec(a).takes_orientation]
        raise tf.error("orientation_rpy_deg", f"no orientation for a {action!r} target (it is the direction the hand "
                       f"moves into the target, for {', '.join(takes) or 'no action'}): leave it out",
                       tf.data["orientation_rpy_deg"])
    target = Target(action, tf.vector("position_m", 3, limit=MAX_EXTENT_M), orientation,
                    tf.string("arm") if tf.has("arm") else None)
    obstacles = tuple(_obstacle(f, i) for i, f in enumerate(root.tables("obstacle", [])))
    names = [o.name for o in obstacles]
    for i, n in enumerate(names):
        if n in names[:i]:
            raise root.error(f"obstacle[{i}].name", "unique obstacle names", n)
    name = sf.string("name")
    return Scene(name, obstacles, target, start, robot_path, sf.string("description", name), p)
