"""Rigid transforms as 4x4 homogeneous matrices (NumPy, float64).

Conventions: world frame Z up, a robot faces +X with its left along +Y.
Roll-pitch-yaw follow URDF: ``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)``.
"""

from __future__ import annotations

import numpy as np

__all__ = ["planar_poses",
    "axis_angle_matrix",
    "invert_transform",
    "make_transform",
    "matrix_to_rpy",
    "rpy_to_matrix",
    "transform_points",
    "yaw_transform",
]


def rpy_to_matrix(rpy_rad: np.ndarray) -> np.ndarray:
    """Rotation matrix of URDF roll-pitch-yaw angles (radians)."""
    r, p, y = (float(v) for v in rpy_rad)
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


def matrix_to_rpy(rotation: np.ndarray) -> np.ndarray:
    """Inverse of :func:`rpy_to_matrix` (pitch in [-pi/2, pi/2]; at pitch +-pi/2, where roll and yaw turn about the
    same axis, the roll is 0 and the yaw carries the turn)."""
    pitch = -np.arcsin(np.clip(rotation[2, 0], -1.0, 1.0))
    if abs(np.cos(pitch)) < 1e-9:
        return np.array([0.0, pitch, np.arctan2(-rotation[0, 1], rotation[1, 1])])
    roll = np.arctan2(rotation[2, 1], rotation[2, 2])
    yaw = np.arctan2(rotation[1, 0], rotation[0, 0])
    return np.array([roll, pitch, yaw])


def axis_angle_matrix(axis: np.ndarray, angle_rad: float) -> np.ndarray:
    """Rotation about a unit axis (Rodrigues)."""
    x, y, z = axis
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    t = 1.0 - c
    return np.array([
        [t * x * x + c, t * x * y - s * z, t * x * z + s * y],
        [t * x * y + s * z, t * y * y + c, t * y * z - s * x],
        [t * x * z - s * y, t * y * z + s * x, t * z * z + c],
    ])


def make_transform(xyz: np.ndarray | None = None, rpy_rad: np.ndarray | None = None) -> np.ndarray:
    """Homogeneous transform from a translation and URDF roll-pitch-yaw."""
    T = np.eye(4)
    if rpy_rad is not None:
        T[:3, :3] = rpy_to_matrix(rpy_rad)
    if xyz is not None:
        T[:3, 3] = xyz
    return T


def yaw_transform(x_m: float, y_m: float, z_m: float, yaw_rad: float) -> np.ndarray:
    """A placement on the floor: translation plus a rotation about world Z."""
    return make_transform(np.array([x_m, y_m, z_m]), np.array([0.0, 0.0, yaw_rad]))


def invert_transform(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid transform."""
    R = T[:3, :3]
    out = np.eye(4)
    out[:3, :3] = R.T
    out[:3, 3] = -R.T @ T[:3, 3]
    return out


def transform_points(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply a rigid transform to an (..., 3) array of points."""
    return points @ T[:3, :3].T + T[:3, 3]


def planar_poses(x_m: np.ndarray | float, y_m: np.ndarray | float, z_m: np.ndarray | float,
                 yaw_rad: np.ndarray | float) -> np.ndarray:
    """Stacked transforms (N, 4, 4) at (x, y, z) turned by yaw about Z (scalars broadcast against arrays)."""
    x, y, z, yaw = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (x_m, y_m, z_m, yaw_rad)))
    c, s = np.cos(yaw.ravel()), np.sin(yaw.ravel())
    T = np.zeros((c.size, 4, 4))
    T[:, 0, 0], T[:, 0, 1], T[:, 1, 0], T[:, 1, 1] = c, -s, s, c
    T[:, 2, 2] = T[:, 3, 3] = 1.0
    T[:, 0, 3], T[:, 1, 3], T[:, 2, 3] = x.ravel(), y.ravel(), z.ravel()
    return T
