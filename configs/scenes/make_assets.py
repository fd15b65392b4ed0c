"""Writes the mesh and point-cloud files used by the shipped scenes (run from the repo root).

The files are committed; this script documents how they were made and regenerates
them deterministically.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import open3d as o3d

HERE = Path(__file__).resolve().parent / "assets"


def plant() -> o3d.geometry.TriangleMesh:
    """A potted plant: pot, stem and a ball of foliage, closed parts that do not overlap, 0.37 m tall."""
    pot = o3d.geometry.TriangleMesh.create_cylinder(radius=0.06, height=0.14, resolution=24, split=2)
    pot.translate((0.0, 0.0, 0.07))
    stem = o3d.geometry.TriangleMesh.create_cylinder(radius=0.012, height=0.08, resolution=12)
    stem.translate((0.0, 0.0, 0.185))
    leaves = o3d.geometry.TriangleMesh.create_sphere(radius=0.09, resolution=16)
    leaves.scale(1.0, center=(0, 0, 0))
    leaves.vertices = o3d.utility.Vector3dVector(np.asarray(leaves.vertices) * np.array([1.0, 1.0, 0.8]))
    leaves.translate((0.0, 0.0, 0.30))
    return pot + stem + leaves


def mug() -> o3d.geometry.TriangleMesh:
    body = o3d.geometry.TriangleMesh.create_cylinder(radius=0.035, height=0.08, resolution=24)
    body.translate((0.0, 0.0, 0.04))
    handle = o3d.geometry.TriangleMesh.create_torus(torus_radius=0.022, tube_radius=0.007, radial_resolution=16,
                                                    tubular_resolution=8)
    handle.rotate(handle.get_rotation_matrix_from_xyz((np.pi / 2, 0.0, 0.0)), center=(0, 0, 0))
    handle.translate((0.066, 0.0, 0.04))
    return body + handle


def fruit_bowl(rng: np.random.Generator) -> np.ndarray:
    """Points on a hemispherical bowl and on fruit piled inside (a depth-camera-like cloud)."""
    n = 1500
    phi = rng.uniform(0, 2 * np.pi, n)
    cos_t = rng.uniform(0.0, 1.0, n)
    sin_t = np.sqrt(1 - cos_t**2)
    bowl = np.stack([0.09 * sin_t * np.cos(phi), 0.09 * sin_t * np.sin(phi), 0.09 - 0.09 * cos_t * 0.6], axis=1)
    fruits = []
    for c in [(0.02, 0.01, 0.08), (-0.03, 0.0, 0.085), (0.0, -0.035, 0.08)]:
        v = rng.normal(size=(300, 3))
        v /= np.linalg.norm(v, axis=1, keepdims=True)
        fruits.append(np.asarray(c) + 0.035 * v)
    return np.concatenate([bowl] + fruits)


def main() -> None:
    HERE.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(2011)
    p = plant()
    p.compute_vertex_normals()
    o3d.io.write_triangle_mesh(str(HERE / "plant.obj"), p, write_vertex_normals=False, write_triangle_uvs=False)
    m = mug()
    m.compute_triangle_normals()
    o3d.io.write_triangle_mesh(str(HERE / "mug.stl"), m)
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(fruit_bowl(rng)))
    o3d.io.write_point_cloud(str(HERE / "fruit_bowl.pcd"), cloud, write_ascii=False)
    shelf = o3d.geometry.TriangleMesh.create_box(0.12, 0.36, 0.26)
    shelf.translate((-0.06, -0.18, 0.0))
    o3d.io.write_triangle_mesh(str(HERE / "cabinet.ply"), shelf)


if __name__ == "__main__":
    main()
