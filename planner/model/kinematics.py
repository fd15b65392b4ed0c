"""Kinematic tree and forward kinematics (single configuration and batched).

The tree is stored as flat arrays in topological order so that the hot loops run
in compiled code (numba, cached on disk). Link 0 is the root; the child link of
joint ``j`` is link ``j + 1``; ``parent_link[j] < j + 1`` always holds.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from numba import njit

from ..errors import RobotModelError
from .urdf import UrdfModel

__all__ = ["JOINT_FIXED", "JOINT_PRISMATIC", "JOINT_REVOLUTE", "KinematicTree"]

JOINT_FIXED = 0
JOINT_REVOLUTE = 1
JOINT_PRISMATIC = 2


@njit(cache=True, inline="always")
def _fk_joint_into(q, j, parent, jtype, qidx, origin, axis, out, A):  # pragma: no cover - compiled
    """Pose of the child link of joint ``j`` (link j + 1) from its parent's pose in ``out``; A is (3, 4) scratch."""
    p = parent[j]
    # A = out[p] @ origin[j] (upper 3x4 only; last rows are 0 0 0 1)
    for r in range(3):
        for c in range(4):
            s = out[p, r, 0] * origin[j, 0, c] + out[p, r, 1] * origin[j, 1, c] + out[p, r, 2] * origin[j, 2, c]
            if c == 3:
                s += out[p, r, 3]
            A[r, c] = s
    k = j + 1
    t = jtype[j]
    if t == 1:
        theta = q[qidx[j]]
        x = axis[j, 0]
        y = axis[j, 1]
        z = axis[j, 2]
        cth = math.cos(theta)
        sth = math.sin(theta)
        v = 1.0 - cth
        R00 = v * x * x + cth
        R01 = v * x * y - sth * z
        R02 = v * x * z + sth * y
        R10 = v * x * y + sth * z
        R11 = v * y * y + cth
        R12 = v * y * z - sth * x
        R20 = v * x * z - sth * y
        R21 = v * y * z + sth * x
        R22 = v * z * z + cth
        for r in range(3):
            a0 = A[r, 0]
            a1 = A[r, 1]
            a2 = A[r, 2]
            out[k, r, 0] = a0 * R00 + a1 * R10 + a2 * R20
            out[k, r, 1] = a0 * R01 + a1 * R11 + a2 * R21
            out[k, r, 2] = a0 * R02 + a1 * R12 + a2 * R22
            out[k, r, 3] = A[r, 3]
    elif t == 2:
        d = q[qidx[j]]
        for r in range(3):
            out[k, r, 0] = A[r, 0]
            out[k, r, 1] = A[r, 1]
            out[k, r, 2] = A[r, 2]
            out[k, r, 3] = A[r, 3] + d * (A[r, 0] * axis[j, 0] + A[r, 1] * axis[j, 1] + A[r, 2] * axis[j, 2])
    else:
        for r in range(3):
            for c in range(4):
                out[k, r, c] = A[r, c]
    out[k, 3, 0] = 0.0
    out[k, 3, 1] = 0.0
    out[k, 3, 2] = 0.0
    out[k, 3, 3] = 1.0


@njit(cache=True)
def _fk_into(q, base, parent, jtype, qidx, origin, axis, out):  # pragma: no cover - compiled
    for r in range(4):
        for c in range(4):
            out[0, r, c] = base[r, c]
    A = np.empty((3, 4))
    for j in range(parent.shape[0]):
        _fk_joint_into(q, j, parent, jtype, qidx, origin, axis, out, A)


@njit(cache=True)
def _fk_joints_into(q, joints, parent, jtype, qidx, origin, axis, out, A):  # pragma: no cover - compiled
    """Recompute only the child links of ``joints`` (in tree order); the other poses in ``out`` are kept."""
    for jj in range(joints.shape[0]):
        _fk_joint_into(q, joints[jj], parent, jtype, qidx, origin, axis, out, A)


@njit(cache=True)
def _fk_batch_into(Q, base, parent, jtype, qidx, origin, axis, out):  # pragma: no cover - compiled
    for i in range(Q.shape[0]):
        _fk_into(Q[i], base, parent, jtype, qidx, origin, axis, out[i])


@dataclass(frozen=True)
class JointInfo:
    """A movable joint as the planner sees it (limits in rad or m, velocity in rad/s or m/s)."""

    name: str
    type: str
    lower: float
    upper: float
    velocity_limit: float


class KinematicTree:
    """Forward kinematics of a URDF model.

    ``q`` vectors hold the movable (revolute, continuous, prismatic) joints in the
    order of :attr:`joint_names`. Poses are 4x4 transforms of every link in the
    frame of ``base`` (default: the identity, i.e. the root link's frame).
    """

    def __init__(self, model: UrdfModel) -> None:
        children: dict[str, list[int]] = {}
        for idx, joint in enumerate(model.joints):
            children.setdefault(joint.parent, []).append(idx)
        order: list[int] = []
        link_names = [model.root]
        queue = deque([model.root])
        while queue:
            name = queue.popleft()
            for idx in children.get(name, []):
                order.append(idx)
                link_names.append(model.joints[idx].child)
                queue.append(model.joints[idx].child)
        if len(link_names) != len(model.links):
            unreachable = sorted({lk.name for lk in model.links} - set(link_names))
            raise RobotModelError(f"links not connected to the root {model.root!r}: {', '.join(unreachable)}")
        self.model = model
        self.link_names: tuple[str, ...] = tuple(link_names)
        self._link_index = {n: i for i, n in enumerate(link_names)}
        n = len(order)
        self.parent_link = np.zeros(n, dtype=np.int64)
        self.joint_type = np.zeros(n, dtype=np.int64)
        self.q_index = np.full(n, -1, dtype=np.int64)
        self.origin = np.zeros((n, 4, 4))
        self.axis = np.zeros((n, 3))
        self.tree_joint_names: tuple[str, ...] = tuple(model.joints[i].name for i in order)
        movable: list[JointInfo] = []
        for j, idx in enumerate(order):
            joint = model.joints[idx]
            self.parent_link[j] = self._link_index[joint.parent]
            self.origin[j] = joint.origin_in_parent
            self.axis[j] = joint.axis
            if joint.type == "fixed":
                self.joint_type[j] = JOINT_FIXED
                continue
            self.joint_type[j] = JOINT_PRISMATIC if joint.type == "prismatic" else JOINT_REVOLUTE
            self.q_index[j] = len(movable)
            movable.append(JointInfo(joint.name, joint.type, joint.lower, joint.upper, joint.velocity_limit))
        self.joints: tuple[JointInfo, ...] = tuple(movable)
        self.joint_names: tuple[str, ...] = tuple(j.name for j in movable)
        self._joint_index = {n: i for i, n in enumerate(self.joint_names)}
        self.lower = np.array([j.lower for j in movable])
        self.upper = np.array([j.upper for j in movable])
        # joint (tree order) that moves each link, -1 for the root
        self.link_parent_joint = np.arange(-1, n, dtype=np.int64)
        self._identity = np.eye(4)

    # -- lookup -----------------------------------------------------------------------
    @property
    def n_links(self) -> int:
        return len(self.link_names)

    @property
    def n_q(self) -> int:
        return len(self.joint_names)

    def link_index(self, name: str) -> int:
        try:
            return self._link_index[name]
        except KeyError:
            raise RobotModelError(f"unknown link {name!r}; links are: {', '.join(self.link_names)}") from None

    def joint_index(self, name: str) -> int:
        try:
            return self._joint_index[name]
        except KeyError:
            raise RobotModelError(f"unknown joint {name!r}; movable joints are: {', '.join(self.joint_names)}") from None

    def parent_of_link(self, link: int) -> int:
        """Index of the parent link, -1 for the root."""
        return -1 if link == 0 else int(self.parent_link[link - 1])

    def is_below(self, link: int, ancestor: int) -> bool:
        """``link`` is ``ancestor`` or lies below it in the tree."""
        while link >= 0:
            if link == ancestor:
                return True
            link = self.parent_of_link(link)
        return False

    def chain_q_indices(self, link: int) -> list[int]:
        """Indices into ``q`` of the movable joints between the root and ``link`` (root first)."""
        out: list[int] = []
        k = link
        while k > 0:
            j = k - 1
            if self.q_index[j] >= 0:
                out.append(int(self.q_index[j]))
            k = int(self.parent_link[j])
        return out[::-1]

    def zero(self) -> np.ndarray:
        """The zero configuration clipped into the joint limits."""
        return np.clip(np.zeros(self.n_q), self.lower, self.upper)

    # -- forward kinematics ---------------------------------------------------------------
    def _check_q(self, q: np.ndarray) -> np.ndarray:
        q = np.ascontiguousarray(q, dtype=np.float64)
        if q.shape[-1] != self.n_q:
            raise RobotModelError(f"configuration has {q.shape[-1]} values; this robot has {self.n_q} movable joints")
        return q

    def fk(self, q: np.ndarray, base: np.ndarray | None = None, out: np.ndarray | None = None) -> np.ndarray:
        """Poses (n_links, 4, 4) of every link for one configuration."""
        q = self._check_q(q)
        if out is None:
            out = np.empty((self.n_links, 4, 4))
        _fk_into(q, self._identity if base is None else np.ascontiguousarray(base, dtype=np.float64),
                 self.parent_link, self.joint_type, self.q_index, self.origin, self.axis, out)
        return out

    def fk_batch(self, Q: np.ndarray, base: np.ndarray | None = None) -> np.ndarray:
        """Poses (N, n_links, 4, 4) for N configurations (N, n_q)."""
        Q = self._check_q(np.atleast_2d(Q))
        out = np.empty((Q.shape[0], self.n_links, 4, 4))
        _fk_batch_into(Q, self._identity if base is None else np.ascontiguousarray(base, dtype=np.float64),
                       self.parent_link, self.joint_type, self.q_index, self.origin, self.axis, out)
        return out

    def position_jacobian(self, q: np.ndarray, link: int, point_in_link: np.ndarray | None = None,
                          base: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Position of a point on ``link`` and its Jacobian (3, n_q) with respect to ``q``."""
        poses = self.fk(q, base)
        p_local = np.zeros(3) if point_in_link is None else np.asarray(point_in_link, dtype=float)
        p = poses[link, :3, :3] @ p_local + poses[link, :3, 3]
        J = np.zeros((3, self.n_q))
        k = link
        while k > 0:
            j = k - 1
            qi = self.q_index[j]
            if qi >= 0:
                frame = poses[k]
                axis_w = frame[:3, :3] @ self.axis[j]
                if self.joint_type[j] == JOINT_REVOLUTE:
                    J[:, qi] = np.cross(axis_w, p - frame[:3, 3])
                else:
                    J[:, qi] = axis_w
            k = int(self.parent_link[j])
        return p, J


@njit(cache=True)
def point_jacobian_into(poses, link, parent_link, jtype, qidx, axis, J):  # pragma: no cover - compiled
    """Position Jacobian (3, n_q) of the origin of ``link`` given link ``poses`` (compiled helper).

    ``J`` is overwritten. Exposed for compiled callers (retargeting, inverse blending).
    """
    for r in range(3):
        for c in range(J.shape[1]):
            J[r, c] = 0.0
    px, py, pz = poses[link, 0, 3], poses[link, 1, 3], poses[link, 2, 3]
    k = link
    while k > 0:
        j = k - 1
        qi = qidx[j]
        if qi >= 0:
            ax = poses[k, 0, 0] * axis[j, 0] + poses[k, 0, 1] * axis[j, 1] + poses[k, 0, 2] * axis[j, 2]
            ay = poses[k, 1, 0] * axis[j, 0] + poses[k, 1, 1] * axis[j, 1] + poses[k, 1, 2] * axis[j, 2]
            az = poses[k, 2, 0] * axis[j, 0] + poses[k, 2, 1] * axis[j, 1] + poses[k, 2, 2] * axis[j, 2]
            if jtype[j] == 1:
                dx, dy, dz = px - poses[k, 0, 3], py - poses[k, 1, 3], pz - poses[k, 2, 3]
                J[0, qi] = ay * dz - az * dy
                J[1, qi] = az * dx - ax * dz
                J[2, qi] = ax * dy - ay * dx
            else:
                J[0, qi] = ax
                J[1, qi] = ay
                J[2, qi] = az
        k = parent_link[j]
