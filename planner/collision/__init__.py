"""Scenes and collision: obstacles (primitives, meshes, point clouds) with exact and gridded signed distances,
scene files, the fast capsule checker and its specialisation to the joints that move."""

from .collision import CollisionChecker, ObstacleSet
from .mesh_files import read_mesh
from .obstacles import (
    BoxObstacle,
    CylinderObstacle,
    MeshObstacle,
    Obstacle,
    PointCloudObstacle,
    SdfGrid,
    SphereObstacle,
)
from .scene import Placement, Scene, Target, load_scene

__all__ = ["BoxObstacle", "CollisionChecker", "CylinderObstacle", "MeshObstacle", "Obstacle",
           "ObstacleSet", "Placement", "PointCloudObstacle", "Scene", "SdfGrid", "SphereObstacle", "Target",
           "load_scene", "read_mesh"]
