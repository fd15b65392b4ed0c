"""What each joint's actuator can do, and the torque each joint needs to hold a motion up.

The planner knows no servo: it is given, per joint, the speed-torque line of its actuator
(:class:`JointDrive`: no-load speed, stall torque, rotor inertia through the gear) and the
share of the duty it may use. A motion is executable when at every sample each joint's
speed stays under the line at the torque the joint needs then:

    |v(t)| <= share * no_load_speed * (1 - |tau(t)| / (share * stall_torque))

and its acceleration under the torque left over, over the inertia it drives. ``tau(t)``
comes from :func:`static_torques`: gravity on the links each joint holds up (quasi-static
inverse dynamics; the inertial part is what the share leaves for). A leg on the floor holds
the rest of the body, in proportion to the load it carries; a leg in the air, an arm and
the head hold their own distal links.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .robot import Robot

__all__ = ["JointDrive", "GRAVITY_M_S2", "static_torques", "speed_torque_ratio", "distal_links",
           "velocity_bounds", "acceleration_bounds", "driven_inertia"]

GRAVITY_M_S2 = 9.81


@dataclass(frozen=True)
class JointDrive:
    """Per joint of a robot (its ``joint_names`` order): the actuator's no-load speed (rad/s), stall torque
    (N·m) and rotor inertia through the gear (kg·m²), and the share of full duty a plan may use."""

    no_load_speed_rad_s: np.ndarray
    stall_torque_nm: np.ndarray
    rotor_inertia_kg_m2: np.ndarray
    duty_share: float = 0.8

    def __post_init__(self) -> None:
        n = len(self.no_load_speed_rad_s)
        if not (len(self.stall_torque_nm) == n == len(self.rotor_inertia_kg_m2)):
            raise ValueError("JointDrive: one no-load speed, stall torque and rotor inertia per joint")
        if not (0.0 < self.duty_share <= 1.0):
            raise ValueError(f"JointDrive: duty_share must be in (0, 1], got {self.duty_share}")
        if np.any(np.asarray(self.no_load_speed_rad_s) <= 0) or np.any(np.asarray(self.stall_torque_nm) <= 0):
            raise ValueError("JointDrive: no-load speeds and stall torques must be positive")

    @property
    def max_speed_rad_s(self) -> np.ndarray:
        """The speed bound with no load: the share of the no-load speed."""
        return self.duty_share * np.asarray(self.no_load_speed_rad_s, dtype=float)


def distal_links(robot: Robot) -> np.ndarray:
    """(n_q, n_links) bool: the links each movable joint carries (its child link's subtree)."""
    tree = robot.tree
    n_links = tree.n_links
    out = np.zeros((tree.n_q, n_links), dtype=bool)
    for j in range(len(tree.parent_link)):
        qi = int(tree.q_index[j])
        if qi < 0:
            continue
        child = j + 1
        below = {child}
        for link in range(child + 1, n_links):  # links are in breadth-first order: parents come first
            if tree.parent_of_link(link) in below:
                below.add(link)
        out[qi, sorted(below)] = True
    return out


def _leg_joints(robot: Robot) -> list[list[int]]:
    return [list(leg.q_indices) for leg in robot.legs.values()]


def static_torques(robot: Robot, q: np.ndarray, root_in_world: np.ndarray, load_share: np.ndarray | None = None,
                   ) -> np.ndarray:
    """(N, n_q) gravity torque (N·m, signed) each joint holds at each sample of ``q`` (N, n_q) with the root at
    ``root_in_world`` (N, 4, 4). ``load_share`` (N, n_legs): the share of the body's weight on each leg's foot
    (default: all on the floor, shared evenly); a leg with share 0 is in the air."""
    q = np.atleast_2d(np.asarray(q, dtype=float))
    roots = np.asarray(root_in_world, dtype=float).reshape(len(q), 4, 4)
    tree = robot.tree
    poses = tree.fk_batch(q)  # root frame
    com = np.einsum("nlij,lj->nli", poses[:, :, :3, :3], robot.link_com_in_link_m) + poses[:, :, :3, 3]
    m = robot.link_mass_kg
    g_root = np.einsum("nji,j->ni", roots[:, :3, :3], np.array([0.0, 0.0, -GRAVITY_M_S2]))  # R^T g
    force = m[None, :, None] * g_root[:, None, :]  # (N, L, 3)
    distal = distal_links(robot)
    out = np.zeros((len(q), tree.n_q))
    legs = _leg_joints(robot)
    if load_share is None:
        load_share = np.full((len(q), len(legs)), 1.0 / max(len(legs), 1))
    leg_of = {qi: k for k, joints in enumerate(legs) for qi in joints}
    for j in range(len(tree.parent_link)):
        qi = int(tree.q_index[j])
        if qi < 0:
            continue
        child = j + 1
        p = poses[:, child, :3, 3]
        axis = np.einsum("nij,j->ni", poses[:, child, :3, :3], tree.axis[j])
        moment = np.cross(com - p[:, None, :], force)  # (N, L, 3)
        per_link = np.einsum("nlk,nk->nl", moment, axis)
        tau_distal = per_link[:, distal[qi]].sum(axis=1)
        if qi in leg_of:  # a foot on the floor: the leg holds the rest of the body, as its share of the load
            tau_rest = -per_link[:, ~distal[qi]].sum(axis=1)
            share = np.clip(load_share[:, leg_of[qi]], 0.0, 1.0)
            out[:, qi] = share * tau_rest + (1.0 - share) * tau_distal
        else:
            out[:, qi] = tau_distal
    return out


def speed_torque_ratio(drive: JointDrive, velocity: np.ndarray, torque: np.ndarray) -> np.ndarray:
    """(N, n_q): each sample's speed over the speed the drive's line allows at that torque (> 1: beyond it)."""
    share = drive.duty_share
    stall = share * np.asarray(drive.stall_torque_nm, dtype=float)
    room = np.clip(1.0 - np.abs(torque) / stall, 1e-6, None)
    return np.abs(velocity) / (share * np.asarray(drive.no_load_speed_rad_s, dtype=float) * room)


def velocity_bounds(drive: JointDrive, torque_nm: np.ndarray) -> np.ndarray:
    """(n_q,) the speed each joint may reach while holding ``torque_nm`` (n_q,) (its worst along a path)."""
    share = drive.duty_share
    room = np.clip(1.0 - np.abs(torque_nm) / (share * np.asarray(drive.stall_torque_nm)), 0.05, 1.0)
    return share * np.asarray(drive.no_load_speed_rad_s) * room


def driven_inertia(robot: Robot, drive: JointDrive, q: np.ndarray) -> np.ndarray:
    """(n_q,) the inertia (kg·m²) each joint drives in posture ``q``: its rotor through the gear and its distal
    links as point masses."""
    tree = robot.tree
    poses = tree.fk(np.asarray(q, dtype=float))
    com = np.einsum("lij,lj->li", poses[:, :3, :3], robot.link_com_in_link_m) + poses[:, :3, 3]
    distal = distal_links(robot)
    inertia = np.asarray(drive.rotor_inertia_kg_m2, dtype=float).copy()
    for j in range(len(tree.parent_link)):
        qi = int(tree.q_index[j])
        if qi < 0:
            continue
        child = j + 1
        axis = poses[child, :3, :3] @ tree.axis[j]
        r = com[distal[qi]] - poses[child, :3, 3]
        r_perp = r - np.outer(r @ axis, axis)
        inertia[qi] += float((robot.link_mass_kg[distal[qi]] * (r_perp ** 2).sum(axis=1)).sum())
    return inertia


def acceleration_bounds(robot: Robot, drive: JointDrive, q: np.ndarray, torque_nm: np.ndarray) -> np.ndarray:
    """(..., n_q) the acceleration each joint's torque left over (after holding ``torque_nm``, (..., n_q)) gives
    the inertia it drives in posture ``q`` (:func:`driven_inertia`)."""
    left = np.clip(drive.duty_share * np.asarray(drive.stall_torque_nm) - np.abs(torque_nm), 0.05, None)
    return left / driven_inertia(robot, drive, q)
