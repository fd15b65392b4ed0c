"""Collision capsules of a robot's links, and self-collision pairs.

A capsule is the set of points within ``radius`` of the segment ``a``-``b``, both
given in the frame of its link. Capsules come from the URDF's collision shapes
(cylinder and capsule exactly, sphere as a zero-length capsule, a box as a row of
capsules that stay inside it) or, for a URDF without collision shapes, from the link
geometry (a segment from the link origin to each child joint).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .kinematics import KinematicTree
from .urdf import CollisionShape

__all__ = ["CapsuleSet", "adjacent_link_pairs", "build_capsules", "capsules_from_shape"]

# Links without collision shapes in a URDF that has none at all get a capsule whose
# radius is this share of the segment length, within the bounds below (metres).
_DERIVED_RADIUS_SHARE = 0.2
_DERIVED_RADIUS_MIN_M = 0.01
_DERIVED_RADIUS_MAX_M = 0.03
_DERIVED_MIN_LENGTH_M = 0.01


@dataclass(frozen=True)
class CapsuleSet:
    """Capsules as flat arrays: ``link[c]``, ``a_in_link[c]``, ``b_in_link[c]``, ``radius_m[c]``."""

    link: np.ndarray  # (C,) int64
    a_in_link: np.ndarray  # (C, 3)
    b_in_link: np.ndarray  # (C, 3)
    radius_m: np.ndarray  # (C,)

    def __len__(self) -> int:
        return int(self.link.shape[0])

    def subset(self, mask: np.ndarray) -> CapsuleSet:
        return CapsuleSet(self.link[mask], self.a_in_link[mask], self.b_in_link[mask], self.radius_m[mask])

    def world_segments(self, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Endpoints in world of every capsule for link poses (..., n_links, 4, 4)."""
        T = poses[..., self.link, :, :]
        a = np.einsum("...ij,...j->...i", T[..., :3, :3], self.a_in_link) + T[..., :3, 3]
        b = np.einsum("...ij,...j->...i", T[..., :3, :3], self.b_in_link) + T[..., :3, 3]
        return a, b


def capsules_from_shape(shape: CollisionShape, mesh_bounds: tuple[np.ndarray, np.ndarray] | None = None,
                        ) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """Capsules (a, b, radius) in the link frame for one collision shape.

    ``mesh_bounds`` gives the axis-aligned bounds (lo, hi) of a mesh in its own frame;
    the mesh is then treated as that box.
    """
    T = shape.origin_in_link
    R, t = T[:3, :3], T[:3, 3]
    if shape.kind == "mesh":
        if mesh_bounds is None:
            raise ValueError(f"mesh {shape.mesh_path!r} needs its bounds")
        scale = np.asarray(shape.size_m)
        lo, hi = mesh_bounds[0] * scale, mesh_bounds[1] * scale
        t = t + R @ (0.5 * (lo + hi))
        size = hi - lo
    else:
        size = np.asarray(shape.size_m, dtype=float)
    if shape.kind in ("cylinder", "capsule"):
        r, length = shape.size_m[0], shape.size_m[1]
        half = 0.5 * length
        return [(t + R @ np.array([0.0, 0.0, -half]), t + R @ np.array([0.0, 0.0, half]), r)]
    if shape.kind == "sphere":
        return [(t.copy(), t.copy(), shape.size_m[0])]
    order = np.argsort(size)[::-1]  # longest, middle, smallest axis
    long_ax, mid_ax, small_ax = order
    r = 0.5 * size[small_ax]
    half_long = max(0.5 * size[long_ax] - r, 0.0)
    half_mid = max(0.5 * size[mid_ax] - r, 0.0)
    n = 1 if half_mid <= 1e-9 else int(math.ceil(2.0 * half_mid / r)) + 1
    out = []
    for k in range(n):
        offset = 0.0 if n == 1 else -half_mid + 2.0 * half_mid * k / (n - 1)
        c = np.zeros(3)
        c[mid_ax] = offset
        a, b = c.copy(), c.copy()
        a[long_ax] -= half_long
        b[long_ax] += half_long
        out.append((t + R @ a, t + R @ b, r))
    return out


def build_capsules(tree: KinematicTree, mesh_bounds: dict[str, tuple[np.ndarray, np.ndarray]] | None = None,
                   ) -> CapsuleSet:
    """Capsules for every link of ``tree`` (see the module docstring for the rules).

    ``mesh_bounds`` maps the file name of each mesh collision shape to its bounds.
    """
    mesh_bounds = mesh_bounds or {}
    rows: list[tuple[int, np.ndarray, np.ndarray, float]] = []
    any_shape = any(link.collisions for link in tree.model.links)
    for idx, name in enumerate(tree.link_names):
        link = tree.model.link(name)
        for shape in link.collisions:
            for a, b, r in capsules_from_shape(shape, mesh_bounds.get(shape.mesh_path)):
                rows.append((idx, a, b, r))
    if not any_shape:
        for j in range(tree.parent_link.shape[0]):
            parent = int(tree.parent_link[j])
            offset = tree.origin[j, :3, 3]
            length = float(np.linalg.norm(offset))
            if length < _DERIVED_MIN_LENGTH_M:
                continue
            r = min(max(_DERIVED_RADIUS_SHARE * length, _DERIVED_RADIUS_MIN_M), _DERIVED_RADIUS_MAX_M)
            rows.append((parent, np.zeros(3), offset.copy(), r))
    if not rows:
        return CapsuleSet(np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0))
    return CapsuleSet(np.array([r[0] for r in rows], dtype=np.int64), np.array([r[1] for r in rows]),
                      np.array([r[2] for r in rows]), np.array([r[3] for r in rows], dtype=float))


def adjacent_link_pairs(tree: KinematicTree, bearing: set[int]) -> set[tuple[int, int]]:
    """Pairs of capsule-bearing links joined by a tree path through no other bearing link.

    Such pairs touch by construction (a joint between them) and are never checked.
    """
    pairs: set[tuple[int, int]] = set()
    for link in bearing:
        k = tree.parent_of_link(link)
        while k >= 0 and k not in bearing:
            k = tree.parent_of_link(k)
        if k >= 0:
            pairs.add((min(k, link), max(k, link)))
    # siblings hanging from the same bearing ancestor through bearing-free chains are
    # not adjacent: they are checked.
    return pairs
