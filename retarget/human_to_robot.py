"""Human motion (BVH) onto a robot's arms: limb directions, scaled to the robot's limbs.

For every frame the human's upper-arm and forearm directions are expressed in a body
frame (z up, y toward the left hip, x forward). The robot's elbow target is its
shoulder plus its upper-arm length along the human upper-arm direction, and its hand
target the elbow target plus its forearm-and-hand length along the human forearm: the
human hand path scaled limb by limb to the robot, keeping the elbow plane. A small
damped least-squares IK (warm-started from the previous frame, clamped into the joint
limits) then finds the arm joints; the per-frame residual is the distance between the
robot's hand and its target. Works for any number of arm joints.
"""

from __future__ import annotations

import difflib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from numba import njit

from planner.model.config_fields import Fields, load_toml
from planner.model.kinematics import _fk_into, point_jacobian_into
from planner.model.robot import Robot

from .bvh import BvhMotion
from .errors import RetargetError

__all__ = ["RETARGET_VERSION", "SkeletonMap", "SkeletonFit", "fit_skeleton", "UNITS_M",
           "load_skeleton_map", "LimbRetarget", "retarget_arms", "body_frames", "retarget_legs",
           "RootPath", "retarget_root", "to_z_up", "recognise_skeleton"]

UP_AXES = ("x", "y", "z")
# Raised whenever the same clip would retarget differently (caches of retargeted clips are keyed by it).
# 2: a 4-joint arm puts the hand first where the human elbow is out of its reach
RETARGET_VERSION = 2
# IK: iterations per frame, damping, weight of the elbow target against the hand's.
_IK_ITERATIONS = 12
_IK_DAMPING = 1e-4
_ELBOW_WEIGHT = 0.5
# Where the hand misses by more than _HAND_FIRST_FROM_M with both targets (the human elbow lies where the robot's
# cannot go: a 3-joint arm, a shoulder's yaw limit), the elbow's weight falls, down to _HAND_FIRST_ELBOW_WEIGHT at a
# miss of _HAND_FIRST_FULL_M: the hand's path comes first. The fall is gradual so that the arm moves continuously.
_HAND_FIRST_ELBOW_WEIGHT = 0.05
_HAND_FIRST_FROM_M, _HAND_FIRST_FULL_M = 0.005, 0.015
# Only an arm of this many joints or more (a 3-joint shoulder and an elbow) can put its elbow and hand both where the
# human's are, joint limits aside; a shorter one (OP3's) always misses one of them and keeps the even compromise.
_HAND_FIRST_MIN_JOINTS = 4
_IK_TOLERANCE_M = 1e-5
# A frame whose hand misses its target by more than this restarts from the rest posture.
_IK_RESTART_M = 0.005
_IK_RESTART_ITERATIONS = 60


@dataclass(frozen=True)
class SkeletonMap:
    name: str
    up_axis: str
    left_hip: str
    right_hip: str
    arms: dict[str, tuple[str, str, str]]  # arm -> (shoulder, elbow, wrist) joint names
    legs: dict[str, tuple[str, str, str]]  # leg -> (hip, knee, ankle) joint names


def load_skeleton_map(path: str | Path) -> SkeletonMap:
    p = Path(path)
    root = Fields(load_toml(p), p)
    sk = root.table("skeleton")
    body = root.table("body")
    arms_f = root.table("arms")
    arms = {}
    for arm in arms_f.keys():
        af = arms_f.table(arm)
        arms[arm] = (af.string("shoulder"), af.string("elbow"), af.string("wrist"))
    legs = {}
    if root.has("legs"):
        lf = root.table("legs")
        for leg in lf.keys():
            g = lf.table(leg)
            legs[leg] = (g.string("hip"), g.string("knee"), g.string("ankle"))
    return SkeletonMap(sk.string("name"), sk.string("up_axis", choices=UP_AXES), body.string("left_hip"),
                       body.string("right_hip"), arms, legs)


def to_z_up(points: np.ndarray, up_axis: str) -> np.ndarray:
    """Re-express file coordinates so that z is up (a right-handed cyclic permutation)."""
    if up_axis == "z":
        return points
    if up_axis == "y":  # (x, y, z) -> (z, x, y)
        return points[..., [2, 0, 1]]
    return points[..., [1, 2, 0]]


# what a BVH length unit may be, in metres (a person's leg, hip to ankle, is about LEG_M): the one that makes the
# file's leg that long is reported
UNITS_M = {"m": 1.0, "cm": 0.01, "mm": 0.001, "inch": 0.0254, "CMU (inch / 0.45)": 0.0254 / 0.45}
LEG_M = 0.85


@dataclass(frozen=True)
class SkeletonFit:
    """How a skeleton map fits a file: the map (with the up axis found in the file), the axis, the unit."""

    smap: SkeletonMap
    up_axis: str
    unit_m: float
    unit: str


def _named(motion: BvhMotion, smap: SkeletonMap) -> list[tuple[str, str]]:
    out = [("the left hip", smap.left_hip), ("the right hip", smap.right_hip)]
    for kind, limbs, parts in (("arm", smap.arms, ("shoulder", "elbow", "wrist")),
                               ("leg", smap.legs, ("hip", "knee", "ankle"))):
        for limb, names in limbs.items():
            out += [(f"the {limb} {kind}'s {part}", name) for part, name in zip(parts, names, strict=True)]
    return out


def _renamed(smap: SkeletonMap, names: Mapping[str, str]) -> SkeletonMap:
    """``smap`` with its joint names replaced through ``names`` (lower-case name -> the file's spelling)."""
    def n(x: str) -> str:
        return names.get(x.lower(), x)

    return replace(smap, left_hip=n(smap.left_hip), right_hip=n(smap.right_hip),
                   arms={k: (n(a), n(b), n(c)) for k, (a, b, c) in smap.arms.items()},
                   legs={k: (n(a), n(b), n(c)) for k, (a, b, c) in smap.legs.items()})


def recognise_skeleton(motion: BvhMotion, candidates: Sequence[SkeletonMap]) -> SkeletonMap:
    """The first of ``candidates`` whose every joint the file has (names compared without regard to case; the map
    returned spells them as the file does). When none fits, one :class:`RetargetError` naming, for the candidate
    that comes closest, the body parts it misses and the file's closest joint names."""
    if not candidates:
        raise RetargetError("no skeleton maps to recognise the clip with")
    spelled = {name.lower(): name for name in motion.joint_names}
    best, best_hits = candidates[0], -1
    for smap in candidates:
        named = [name for _, name in _named(motion, smap)]
        hits = sum(name.lower() in spelled for name in named)
        if hits == len(named):
            return _renamed(smap, spelled)
        if hits > best_hits:
            best, best_hits = smap, hits
    try:
        fit_skeleton(motion, best)
    except RetargetError as exc:
        where = str(motion.source or "the file")
        why = str(exc).removeprefix(f"{where}: ")
        tried = ", ".join(c.name for c in candidates)
        raise RetargetError(f"{where}: no shipped skeleton map fits it (tried {tried}); of the closest, {why}") \
            from None
    return best  # not reached: best misses a joint


def fit_skeleton(motion: BvhMotion, smap: SkeletonMap) -> SkeletonFit:
    """Check that the file has every joint the map names (else one :class:`RetargetError` naming the body parts
    missing and the file's closest joint names), find its up axis (from the ankles to the hips, at the first frame;
    the map's when it maps no legs) and its length unit (the leg's length)."""
    have = set(motion.joint_names)
    missing = [(part, name) for part, name in dict.fromkeys(_named(motion, smap)) if name not in have]
    if missing:
        where = motion.source or "the file"
        said = "; ".join(f"{part} {name!r} (closest: " + (", ".join(repr(c) for c in difflib.get_close_matches(
            name, motion.joint_names, n=3, cutoff=0.3)) or "none") + ")" for part, name in missing)
        raise RetargetError(f"{where}: the skeleton map {smap.name!r} names joints this file does not have: {said}; "
                            "write a map for this skeleton (see configs/retarget/cmu.toml) and pass it with --map")
    up, unit_m, unit = smap.up_axis, 1.0, "m"
    if smap.legs:
        P = BvhMotion(motion.joints, motion.frame_time_s, motion.values[:1], motion.source).positions()[0]
        hips = 0.5 * (P[motion.joint_index(smap.left_hip)] + P[motion.joint_index(smap.right_hip)])
        ankles = np.mean([P[motion.joint_index(names[2])] for names in smap.legs.values()], axis=0)
        rise = hips - ankles
        k = int(np.argmax(np.abs(rise)))
        if rise[k] < 0:
            raise RetargetError(f"{motion.source or 'the file'}: the figure stands on its head along the "
                                f"{'xyz'[k]} axis at the first frame (its ankles above its hips)")
        up = "xyz"[k]
        leg = float(np.mean([_human_leg_length(motion, names) for names in smap.legs.values()]))
        unit = min(UNITS_M, key=lambda u: abs(float(np.log(max(leg * UNITS_M[u], 1e-12) / LEG_M))))
        unit_m = UNITS_M[unit]
    return SkeletonFit(replace(smap, up_axis=up), up, unit_m, unit)


def body_frames(motion: BvhMotion, smap: SkeletonMap, positions: np.ndarray | None = None) -> np.ndarray:
    """(frames, 3, 3) rotation of the body frame in (z-up) file coordinates, columns x, y, z."""
    P = to_z_up(motion.positions() if positions is None else positions, smap.up_axis)
    left = P[:, motion.joint_index(smap.left_hip)] - P[:, motion.joint_index(smap.right_hip)]
    left[:, 2] = 0.0
    norm = np.linalg.norm(left, axis=1, keepdims=True)
    if np.any(norm < 1e-9):
        raise RetargetError("the hips coincide in some frame: cannot find the body's left")
    y = left / norm
    z = np.broadcast_to(np.array([0.0, 0.0, 1.0]), y.shape)
    x = np.cross(y, z)
    return np.stack([x, y, z], axis=2)


@dataclass(frozen=True)
class LimbRetarget:
    """Result for one arm or leg: its joint angles (frames, n), the path of its end (hand or ankle) and the
    path it should have followed (in the torso / root frame), the per-frame residual (m)."""

    limb: str
    q: np.ndarray
    end_path_m: np.ndarray
    target_path_m: np.ndarray
    residual_m: np.ndarray
    clamped_frames: int

    @property
    def mean_deviation_m(self) -> float:
        return float(self.residual_m.mean())

    def jump_frames(self, step_rad: float) -> np.ndarray:
        """Frames at which some joint of the limb is more than ``step_rad`` from where it was the frame before (a
        switch between the limb's inverse-kinematics branches, or a jump in the clip itself)."""
        if len(self.q) < 2:
            return np.zeros(0, dtype=np.int64)
        return np.nonzero(np.abs(np.diff(self.q, axis=0)).max(axis=1) > step_rad)[0] + 1




@njit(cache=True)
def _ik_solve(q, e_goal, h_goal, iterations, Rt, t0, elbow_link, hand_link, idx, lo, hi, parent, jtype, qidx, origin,
              axis, poses, Je, Jh, w_elbow):  # pragma: no cover - compiled
    """Damped least squares on the two targets from ``q`` (updated in place); returns the hand residual."""
    m = idx.shape[0]
    base = np.eye(4)
    _fk_into(q, base, parent, jtype, qidx, origin, axis, poses)
    for _ in range(iterations):
        pe = Rt @ (poses[elbow_link, :3, 3] - t0)
        ph = Rt @ (poses[hand_link, :3, 3] - t0)
        err = np.empty(6)
        err[:3] = w_elbow * (e_goal - pe)
        err[3:] = h_goal - ph
        if np.sqrt(np.sum(err * err)) < _IK_TOLERANCE_M:
            break
        point_jacobian_into(poses, elbow_link, parent, jtype, qidx, axis, Je)
        point_jacobian_into(poses, hand_link, parent, jtype, qidx, axis, Jh)
        J = np.empty((6, m))
        for c in range(m):
            ic = idx[c]
            for r in range(3):
                J[r, c] = w_elbow * (Rt[r, 0] * Je[0, ic] + Rt[r, 1] * Je[1, ic] + Rt[r, 2] * Je[2, ic])
                J[3 + r, c] = Rt[r, 0] * Jh[0, ic] + Rt[r, 1] * Jh[1, ic] + Rt[r, 2] * Jh[2, ic]
        A = J.T @ J + _IK_DAMPING * np.eye(m)
        dq = np.linalg.solve(A, J.T @ err)
        for c in range(m):
            q[idx[c]] = min(max(q[idx[c]] + dq[c], lo[c]), hi[c])
        _fk_into(q, base, parent, jtype, qidx, origin, axis, poses)
    ph = Rt @ (poses[hand_link, :3, 3] - t0)
    return np.sqrt(np.sum((ph - h_goal) ** 2))


@njit(cache=True)
def _ik_frames(q0, u, f, l1, l2, torso, shoulder_link, elbow_link, hand_link, idx, lo, hi, parent, jtype, qidx, origin,
               axis, n_links, q_arm, hands, targets, residual, hand_first):  # pragma: no cover - compiled
    n = u.shape[0]
    m = idx.shape[0]
    q = q0.copy()
    poses = np.empty((n_links, 4, 4))
    Je = np.zeros((3, q.shape[0]))
    Jh = np.zeros((3, q.shape[0]))
    base = np.eye(4)
    clamped = 0
    for k in range(n):
        _fk_into(q, base, parent, jtype, qidx, origin, axis, poses)
        Rt = poses[torso, :3, :3].T.copy()
        t0 = poses[torso, :3, 3].copy()
        s = Rt @ (poses[shoulder_link, :3, 3] - t0)
        e_goal = s + l1 * u[k]
        h_goal = e_goal + l2 * f[k]
        res = _ik_solve(q, e_goal, h_goal, _IK_ITERATIONS, Rt, t0, elbow_link, hand_link, idx, lo, hi, parent, jtype,
                        qidx, origin, axis, poses, Je, Jh, _ELBOW_WEIGHT)
        if res > _IK_RESTART_M:  # stuck against a limit: start again from the rest posture
            q2 = q0.copy()
            res2 = _ik_solve(q2, e_goal, h_goal, _IK_RESTART_ITERATIONS, Rt, t0, elbow_link, hand_link, idx, lo, hi,
                             parent, jtype, qidx, origin, axis, poses, Je, Jh, _ELBOW_WEIGHT)
            if res2 < res:
                q[:] = q2
                res = res2
        if hand_first and res > _HAND_FIRST_FROM_M:  # the human elbow is out of the robot's reach: the hand comes first
            share = min((res - _HAND_FIRST_FROM_M) / (_HAND_FIRST_FULL_M - _HAND_FIRST_FROM_M), 1.0)
            w = _ELBOW_WEIGHT + share * (_HAND_FIRST_ELBOW_WEIGHT - _ELBOW_WEIGHT)
            q3 = q.copy()
            res3 = _ik_solve(q3, e_goal, h_goal, _IK_RESTART_ITERATIONS, Rt, t0, elbow_link, hand_link, idx, lo, hi,
                             parent, jtype, qidx, origin, axis, poses, Je, Jh, w)
            if res3 < res:
                q[:] = q3
                res = res3
        _fk_into(q, base, parent, jtype, qidx, origin, axis, poses)
        at_limit = False
        for c in range(m):
            if q[idx[c]] <= lo[c] + 1e-9 or q[idx[c]] >= hi[c] - 1e-9:
                at_limit = True
            q_arm[k, c] = q[idx[c]]
        if at_limit:
            clamped += 1
        hands[k] = Rt @ (poses[hand_link, :3, 3] - t0)
        targets[k] = h_goal
        residual[k] = res
    return clamped


def _arm_geometry(robot: Robot, arm: str) -> tuple[int, int, int, float, float]:
    spec = robot.arm(arm)
    tree = robot.tree
    # the shoulder centre: child frame of the second arm joint; the elbow: child frame of the last
    j_second = tree.tree_joint_names.index(spec.joint_names[1])
    j_elbow = tree.tree_joint_names.index(spec.joint_names[-1])
    shoulder_link, elbow_link = j_second + 1, j_elbow + 1
    poses = tree.fk(robot.home())
    s = poses[shoulder_link, :3, 3]
    e = poses[elbow_link, :3, 3]
    h = poses[spec.end_effector_link, :3, 3]
    return shoulder_link, elbow_link, spec.end_effector_link, float(np.linalg.norm(e - s)), float(np.linalg.norm(h - e))


def _prepare(motion: BvhMotion, smap: SkeletonMap, robot: Robot, q_start: np.ndarray | None,
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Joint positions (z up), body frames, and the robot configurations to fill (frames, n_q)."""
    smap = fit_skeleton(motion, smap).smap
    positions = motion.positions()
    R_body = body_frames(motion, smap, positions)
    Q = np.tile(robot.home() if q_start is None else q_start, (motion.n_frames, 1))
    return to_z_up(positions, smap.up_axis), R_body, Q


def _limb_directions(motion: BvhMotion, P: np.ndarray, R_body: np.ndarray, names: tuple[str, str, str],
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Unit directions, in the body frame, of the upper and lower limb (shoulder-elbow-wrist or hip-knee-ankle)."""
    try:
        a, b, c = (motion.joint_index(nm) for nm in names)
    except KeyError as exc:
        raise RetargetError(str(exc)) from None
    u = np.einsum("nji,nj->ni", R_body, P[:, b] - P[:, a])
    f = np.einsum("nji,nj->ni", R_body, P[:, c] - P[:, b])
    u /= np.maximum(np.linalg.norm(u, axis=1, keepdims=True), 1e-12)
    f /= np.maximum(np.linalg.norm(f, axis=1, keepdims=True), 1e-12)
    return u, f


def retarget_arms(motion: BvhMotion, smap: SkeletonMap, robot: Robot, arms: list[str] | None = None,
                  q_start: np.ndarray | None = None) -> tuple[np.ndarray, dict[str, LimbRetarget]]:
    """Robot configurations (frames, n_q) driven by the human arms; other joints stay at ``q_start``."""
    arms = list(robot.arms) if arms is None else arms
    P, R_body, Q = _prepare(motion, smap, robot, q_start)
    tree = robot.tree
    n = motion.n_frames
    results: dict[str, LimbRetarget] = {}
    torso_of = {a: robot.arm(a).shoulder_link for a in arms}
    for arm in arms:
        if arm not in smap.arms:
            raise RetargetError(f"the skeleton map has no arm {arm!r}; it maps: {', '.join(smap.arms)}")
        u, f = _limb_directions(motion, P, R_body, smap.arms[arm])
        shoulder_link, elbow_link, hand_link, l1, l2 = _arm_geometry(robot, arm)
        spec = robot.arm(arm)
        idx = np.array(spec.q_indices, dtype=np.int64)
        lo, hi = tree.lower[idx], tree.upper[idx]
        q0 = Q[0].copy()
        hands = np.zeros((n, 3))
        targets = np.zeros((n, 3))
        residual = np.zeros(n)
        q_arm = np.zeros((n, len(idx)))
        clamped = _ik_frames(q0, u, f, l1, l2, torso_of[arm], shoulder_link, elbow_link, hand_link, idx, lo, hi,
                             tree.parent_link, tree.joint_type, tree.q_index, tree.origin, tree.axis, tree.n_links,
                             q_arm, hands, targets, residual, len(idx) >= _HAND_FIRST_MIN_JOINTS)
        Q[:, idx] = q_arm
        results[arm] = LimbRetarget(arm, q_arm, hands, targets, residual, int(clamped))
    return Q, results


@dataclass(frozen=True)
class RootPath:
    """The body's path on the floor, scaled to the robot: x, y (m) and heading (rad) per frame."""

    xy_m: np.ndarray
    heading_rad: np.ndarray
    scale: float


def _human_leg_length(motion: BvhMotion, names: tuple[str, str, str]) -> float:
    knee = motion.joints[motion.joint_index(names[1])]
    ankle = motion.joints[motion.joint_index(names[2])]
    return float(np.linalg.norm(knee.offset) + np.linalg.norm(ankle.offset))


def retarget_root(motion: BvhMotion, smap: SkeletonMap, robot: Robot) -> RootPath:
    """The pelvis path on the floor, scaled by the ratio of the robot's leg length to the human's."""
    if not smap.legs or not robot.legs:
        raise RetargetError("retargeting the root needs legs in both the skeleton map and the robot")
    smap = fit_skeleton(motion, smap).smap
    leg = next(iter(robot.legs))
    names = smap.legs.get(leg) or next(iter(smap.legs.values()))
    human = _human_leg_length(motion, names)
    _, _, _, l1, l2 = _chain_geometry(robot, robot.legs[leg].joint_names, robot.legs[leg].sole_link, leg=True)
    scale = (l1 + l2) / human
    positions = motion.positions()
    P = to_z_up(positions, smap.up_axis)
    R = body_frames(motion, smap, positions)
    hips = 0.5 * (P[:, motion.joint_index(smap.left_hip)] + P[:, motion.joint_index(smap.right_hip)])
    xy = (hips[:, :2] - hips[0, :2]) * scale
    heading = np.unwrap(np.arctan2(R[:, 1, 0], R[:, 0, 0]))
    return RootPath(xy, heading, scale)


def _chain_geometry(robot: Robot, joint_names: tuple[str, ...], tip_link: int, leg: bool,
                    ) -> tuple[int, int, int, float, float]:
    """(root-side link, middle link, end link, upper length, lower length) of an arm or a leg chain."""
    tree = robot.tree
    order = tree.tree_joint_names
    first = order.index(joint_names[1]) + 1
    middle = order.index(joint_names[3 if leg else -1]) + 1
    end = order.index(joint_names[4]) + 1 if leg else tip_link
    poses = tree.fk(robot.home())
    a, b, c = poses[first, :3, 3], poses[middle, :3, 3], poses[end, :3, 3]
    return first, middle, end, float(np.linalg.norm(b - a)), float(np.linalg.norm(c - b))


def retarget_legs(motion: BvhMotion, smap: SkeletonMap, robot: Robot, q_start: np.ndarray | None = None,
                  ) -> tuple[np.ndarray, dict[str, LimbRetarget]]:
    """Robot configurations (frames, n_q) with the legs following the human thigh and shin directions.

    The knee and ankle targets are the robot's hip plus its thigh and shin lengths along the
    human directions (body frame); the ankle pitch and roll then keep the sole level.
    """
    if not robot.legs:
        raise RetargetError(f"robot {robot.name!r} has no legs to retarget")
    P, R_body, Q = _prepare(motion, smap, robot, q_start)
    tree = robot.tree
    n = motion.n_frames
    results: dict[str, LimbRetarget] = {}
    for leg, spec in robot.legs.items():
        if leg not in smap.legs:
            raise RetargetError(f"the skeleton map has no leg {leg!r}; it maps: {', '.join(smap.legs) or 'none'}")
        u, f = _limb_directions(motion, P, R_body, smap.legs[leg])
        hip_link, knee_link, ankle_link, l1, l2 = _chain_geometry(robot, spec.joint_names, spec.sole_link, leg=True)
        idx = np.array(spec.q_indices[:4], dtype=np.int64)
        lo, hi = tree.lower[idx], tree.upper[idx]
        q_leg4 = np.zeros((n, 4))
        ankles = np.zeros((n, 3))
        targets = np.zeros((n, 3))
        residual = np.zeros(n)
        clamped = _ik_frames(Q[0].copy(), u, f, l1, l2, 0, hip_link, knee_link, ankle_link, idx, lo, hi,
                             tree.parent_link, tree.joint_type, tree.q_index, tree.origin, tree.axis, tree.n_links,
                             q_leg4, ankles, targets, residual, False)  # a leg keeps its knee where the human's is
        Q[:, idx] = q_leg4
        # level sole: ankle pitch (about the ankle frame's axis) then roll
        ip, ir = spec.q_indices[4], spec.q_indices[5]
        j_pitch = tree.tree_joint_names.index(spec.joint_names[4])
        j_roll = tree.tree_joint_names.index(spec.joint_names[5])
        Q[:, ip] = 0.0
        Q[:, ir] = 0.0
        poses = tree.fk_batch(Q)
        R_parent = poses[:, int(tree.parent_link[j_pitch])] [:, :3, :3] @ tree.origin[j_pitch, :3, :3]
        z_local = np.einsum("nji,j->ni", R_parent, np.array([0.0, 0.0, 1.0]))
        a_p, a_r = tree.axis[j_pitch], tree.axis[j_roll]
        # Rot(a_p, thp) Rot(a_r, thr) z_foot = z_local with a_p = +-y, a_r = +-x and z_foot = (0, 0, 1)
        sy, sx = float(np.sign(a_p[1])), float(np.sign(a_r[0]))
        b = np.arcsin(np.clip(-z_local[:, 1], -1.0, 1.0))
        a = np.arctan2(z_local[:, 0], z_local[:, 2])
        Q[:, ip] = np.clip(a * sy, tree.lower[ip], tree.upper[ip])
        Q[:, ir] = np.clip(b * sx, tree.lower[ir], tree.upper[ir])
        q_leg = Q[:, list(spec.q_indices)].copy()
        results[leg] = LimbRetarget(leg, q_leg, ankles, targets, residual, int(clamped))
    return Q, results
