"""Scene obstacles: primitives, triangle meshes and point clouds, each with a world pose.

Every obstacle answers exact signed-distance queries for points in the world
(analytic for primitives, open3d's ``RaycastingScene`` for meshes, a k-d tree for
point clouds) and can bake itself into a :class:`SdfGrid` for the planner's inner loop.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from ..errors import SceneError
from ..model.transforms import invert_transform, transform_points
from .mesh_files import open3d_module

__all__ = [
    "OBSTACLE_KINDS",
    "BoxObstacle",
    "CylinderObstacle",
    "MeshObstacle",
    "Obstacle",
    "PointCloudObstacle",
    "SdfGrid",
    "SphereObstacle",
]

OBSTACLE_KINDS = ("box", "sphere", "cylinder", "mesh", "pointcloud")
MESH_SUFFIXES = (".obj", ".stl", ".ply", ".off", ".glb", ".gltf")
CLOUD_SUFFIXES = (".ply", ".pcd", ".xyz", ".pts")

# SDF grid defaults: cells along the longest side, the finest cell allowed, and the
# band around the object that the grid covers (metres).
_GRID_MAX_CELLS = 64
_GRID_MIN_CELL_M = 0.003
_GRID_BAND_M = 0.06


def _sdf_box(points: np.ndarray, half: np.ndarray) -> np.ndarray:
    q = np.abs(points) - half
    outside = np.linalg.norm(np.maximum(q, 0.0), axis=-1)
    inside = np.minimum(q.max(axis=-1), 0.0)
    return outside + inside


@dataclass(frozen=True)
class Obstacle:
    """Base of all obstacles. ``pose_in_world`` maps obstacle-frame points to the world."""

    name: str
    pose_in_world: np.ndarray = field(repr=False)

    kind = "obstacle"

    @cached_property
    def world_to_local(self) -> np.ndarray:
        return invert_transform(self.pose_in_world)

    def local_signed_distance(self, points_local: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def signed_distance(self, points_world: np.ndarray) -> np.ndarray:
        """Exact signed distance (m) of (N, 3) world points: negative inside."""
        pts = np.atleast_2d(np.asarray(points_world, dtype=float))
        return self.local_signed_distance(transform_points(self.world_to_local, pts))

    def local_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Axis-aligned bounds (lo, hi) in the obstacle frame."""
        raise NotImplementedError

    def bounding_sphere(self) -> tuple[np.ndarray, float]:
        """A sphere (world centre, radius) containing the obstacle."""
        lo, hi = self.local_bounds()
        c_local = 0.5 * (lo + hi)
        return transform_points(self.pose_in_world, c_local), float(np.linalg.norm(hi - lo) * 0.5)

    @property
    def triangle_count(self) -> int:
        return 0

    def render_mesh(self) -> tuple[np.ndarray, np.ndarray]:
        """(vertices in world, triangles) for drawing; point clouds return no triangles."""
        raise NotImplementedError

    def bake(self, max_cells: int = _GRID_MAX_CELLS, band_m: float = _GRID_BAND_M) -> SdfGrid:
        """Sample the exact signed distance on a grid in the obstacle frame."""
        lo, hi = self.local_bounds()
        lo, hi = lo - band_m, hi + band_m
        h = max(float((hi - lo).max()) / max_cells, _GRID_MIN_CELL_M)
        dims = np.maximum(np.ceil((hi - lo) / h).astype(np.int64) + 1, 2)
        axes = [lo[i] + h * np.arange(dims[i]) for i in range(3)]
        gx, gy, gz = np.meshgrid(*axes, indexing="ij")
        pts = np.stack([gx.ravel(), gy.ravel(), gz.ravel()], axis=1)
        values = self.local_signed_distance(pts).reshape(tuple(int(d) for d in dims))
        return SdfGrid(lo, h, values.astype(np.float64), band_m)


@dataclass(frozen=True)
class SdfGrid:
    """Signed distances sampled on a regular grid (obstacle frame), read by trilinear interpolation.

    ``error_bound_m`` bounds the interpolation error of a 1-Lipschitz distance field
    (half a cell diagonal); outside the grid the distance is at least ``band_m`` beyond the grid's box
    minus that bound.
    """

    origin: np.ndarray
    cell_m: float
    values: np.ndarray
    band_m: float

    @property
    def error_bound_m(self) -> float:
        return 0.5 * math.sqrt(3.0) * self.cell_m

    def query(self, points_local: np.ndarray) -> np.ndarray:
        """Interpolated distance of (N, 3) points in the obstacle frame (outside the grid: the distance to the grid's
        box plus ``band_m``, a lower bound)."""
        u = (np.atleast_2d(points_local) - self.origin) / self.cell_m
        dims = np.array(self.values.shape)
        inside = np.all((u >= 0) & (u <= dims - 1), axis=1)
        outside_by = np.maximum(np.maximum(-u, u - (dims - 1)), 0.0) * self.cell_m
        out = np.linalg.norm(outside_by, axis=1) + self.band_m
        if np.any(inside):
            ui = u[inside]
            i0 = np.minimum(np.floor(ui).astype(np.int64), dims - 2)
            f = ui - i0
            v = self.values
            acc = np.zeros(ui.shape[0])
            for dx in (0, 1):
                for dy in (0, 1):
                    for dz in (0, 1):
                        w = ((f[:, 0] if dx else 1 - f[:, 0]) * (f[:, 1] if dy else 1 - f[:, 1])
                             * (f[:, 2] if dz else 1 - f[:, 2]))
                        acc += w * v[i0[:, 0] + dx, i0[:, 1] + dy, i0[:, 2] + dz]
            out[inside] = acc
        return out


@dataclass(frozen=True)
class BoxObstacle(Obstacle):
    size_m: np.ndarray = field(default_factory=lambda: np.ones(3))
    kind = "box"

    def local_signed_distance(self, points_local: np.ndarray) -> np.ndarray:
        return _sdf_box(points_local, 0.5 * self.size_m)

    def local_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return -0.5 * self.size_m, 0.5 * self.size_m

    @property
    def triangle_count(self) -> int:
        return 12

    def render_mesh(self) -> tuple[np.ndarray, np.ndarray]:
        h = 0.5 * self.size_m
        v = np.array([[sx * h[0], sy * h[1], sz * h[2]] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
        f = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                      [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
        return transform_points(self.pose_in_world, v), f


@dataclass(frozen=True)
class SphereObstacle(Obstacle):
    radius_m: float = 0.05
    kind = "sphere"

    def local_signed_distance(self, points_local: np.ndarray) -> np.ndarray:
        return np.linalg.norm(points_local, axis=-1) - self.radius_m

    def local_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        r = np.full(3, self.radius_m)
        return -r, r

    def render_mesh(self) -> tuple[np.ndarray, np.ndarray]:
        return _uv_mesh(self.pose_in_world, lambda u, v: (self.radius_m * np.cos(u) * np.sin(v),
                                                          self.radius_m * np.sin(u) * np.sin(v),
                                                          self.radius_m * np.cos(v)), 0.0, np.pi)


@dataclass(frozen=True)
class CylinderObstacle(Obstacle):
    """A cylinder along its local z axis, centred on its origin."""

    radius_m: float = 0.05
    height_m: float = 0.1
    kind = "cylinder"

    def local_signed_distance(self, points_local: np.ndarray) -> np.ndarray:
        r = np.linalg.norm(points_local[:, :2], axis=-1) - self.radius_m
        z = np.abs(points_local[:, 2]) - 0.5 * self.height_m
        outside = np.hypot(np.maximum(r, 0.0), np.maximum(z, 0.0))
        return outside + np.minimum(np.maximum(r, z), 0.0)

    def local_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        h = np.array([self.radius_m, self.radius_m, 0.5 * self.height_m])
        return -h, h

    def render_mesh(self) -> tuple[np.ndarray, np.ndarray]:
        hh = 0.5 * self.height_m
        return _uv_mesh(self.pose_in_world, lambda u, v: (self.radius_m * np.cos(u), self.radius_m * np.sin(u),
                                                          -hh + (v / np.pi) * 2 * hh), 0.0, np.pi)


def _uv_mesh(pose: np.ndarray, fn: Any, v0: float, v1: float, nu: int = 16, nv: int = 8) -> tuple[np.ndarray, np.ndarray]:
    u = np.linspace(0, 2 * np.pi, nu, endpoint=False)
    v = np.linspace(v0, v1, nv)
    uu, vv = np.meshgrid(u, v, indexing="ij")
    x, y, z = fn(uu, vv)
    verts = np.stack([np.broadcast_to(x, uu.shape), np.broadcast_to(y, uu.shape), np.broadcast_to(z, uu.shape)],
                     axis=-1).reshape(-1, 3)
    faces = []
    for i in range(nu):
        for j in range(nv - 1):
            a, b = i * nv + j, ((i + 1) % nu) * nv + j
            faces += [[a, b, b + 1], [a, b + 1, a + 1]]
    return transform_points(pose, verts), np.array(faces)


@dataclass(frozen=True)
class MeshObstacle(Obstacle):
    """A triangle mesh (vertices in the obstacle frame). Closed meshes get a signed distance."""

    vertices: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)), repr=False)
    triangles: np.ndarray = field(default_factory=lambda: np.zeros((0, 3), dtype=np.int64), repr=False)
    source: Path | None = None
    kind = "mesh"

    def __post_init__(self) -> None:
        if self.vertices.shape[0] == 0 or self.triangles.shape[0] == 0:
            raise SceneError(f"mesh obstacle {self.name!r} has no triangles")

    @cached_property
    def _scene(self) -> tuple[Any, bool]:
        o3d = open3d_module()
        mesh = o3d.t.geometry.TriangleMesh()
        mesh.vertex.positions = o3d.core.Tensor(self.vertices.astype(np.float32))
        mesh.triangle.indices = o3d.core.Tensor(self.triangles.astype(np.int32))
        legacy = mesh.to_legacy()
        legacy.merge_close_vertices(1e-7)
        # closed: every edge borders exactly two triangles; then ray parity gives the sign
        watertight = bool(legacy.is_edge_manifold(allow_boundary_edges=False))
        scene = o3d.t.geometry.RaycastingScene()
        scene.add_triangles(mesh)
        return scene, watertight

    @property
    def watertight(self) -> bool:
        return self._scene[1]

    def local_signed_distance(self, points_local: np.ndarray) -> np.ndarray:
        o3d = open3d_module()
        scene, watertight = self._scene
        q = o3d.core.Tensor(np.ascontiguousarray(points_local, dtype=np.float32))
        if watertight:
            return scene.compute_signed_distance(q).numpy().astype(np.float64)
        return scene.compute_distance(q).numpy().astype(np.float64)

    def local_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return self.vertices.min(axis=0), self.vertices.max(axis=0)

    @property
    def triangle_count(self) -> int:
        return int(self.triangles.shape[0])

    def render_mesh(self) -> tuple[np.ndarray, np.ndarray]:
        return transform_points(self.pose_in_world, self.vertices), self.triangles


@dataclass(frozen=True)
class PointCloudObstacle(Obstacle):
    """Points (obstacle frame), each a sphere of ``point_radius_m``."""

    points: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)), repr=False)
    point_radius_m: float = 0.005
    source: Path | None = None
    kind = "pointcloud"

    def __post_init__(self) -> None:
        if self.points.shape[0] == 0:
            raise SceneError(f"point-cloud obstacle {self.name!r} has no points")

    @cached_property
    def _tree(self) -> cKDTree:
        return cKDTree(self.points)

    def local_signed_distance(self, points_local: np.ndarray) -> np.ndarray:
        d, _ = self._tree.query(points_local)
        return np.asarray(d, dtype=float) - self.point_radius_m

    def local_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        r = self.point_radius_m
        return self.points.min(axis=0) - r, self.points.max(axis=0) + r

    def render_mesh(self) -> tuple[np.ndarray, np.ndarray]:
        return transform_points(self.pose_in_world, self.points), np.zeros((0, 3), dtype=np.int64)
