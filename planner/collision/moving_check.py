"""A collision check specialised to the joints that move (most of the body stands still during an action).

In an action search only the joints that vary across the examples (and those the start
offset fades out) move; every other joint keeps its value. :func:`moving_kernel_args`
prepares, once per search, what the compiled per-posture check then needs:

* the link poses at a reference posture; per posture only the links below a moving
  joint are recomputed (``_fk_joints_into``);
* the capsules that can change the verdict: those on moving links (against obstacles
  and each other) and the static capsules that a moving capsule can ever come near;
  a moving capsule's reach is bounded around its *anchor*, the origin of the topmost
  moving joint above it, which does not move (rotations keep distances, so the bound
  is the sum of the link offsets below the anchor plus the capsule's extent);
* the verdict of the static part (static capsules against obstacles and each other),
  which is the same for every posture of the search.

The answer of :func:`collides_moving` equals the full checker's for every posture
whose static joints have the reference values (a test checks this).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from ..model.geometry import point_segment_distance
from ..model.kinematics import JOINT_FIXED, JOINT_PRISMATIC, _fk_joints_into
from ..model.memo import IdentityCache
from ..model.robot import Robot
from .collision import CollisionChecker, _clearance_of_poses

__all__ = ["moving_kernel_args", "collides_moving", "moving_joints", "link_positions"]

# Static parts are culled only when farther than the margin by at least this much (m): rounding never decides.
_CULL_SLACK_M = 1e-6


def moving_joints(varying: np.ndarray, start_offset: np.ndarray) -> np.ndarray:
    """Indices into q of the joints a search moves: those that vary, and those with a start offset to fade."""
    moves = np.asarray(start_offset) != 0.0
    moves[np.asarray(varying, dtype=np.int64)] = True
    return np.nonzero(moves)[0].astype(np.int64)


@dataclass(frozen=True)
class _MovingStructure:
    """What depends only on the robot and the set of moving joints (kept per robot and set)."""

    fk_joints: np.ndarray  # joints whose child link moves, tree order
    # the same without the fixed joints among them: each one's pose product is folded into its children's origins
    # and its capsules into its parent's frame (``parent``, ``origin`` and ``cap_*`` below), about a third of the
    # per-posture products on an arm with a fixed wrist and finger tip
    check_joints: np.ndarray
    parent: np.ndarray  # (J,) the tree's parent links, with folded joints' children re-parented
    origin: np.ndarray  # (J, 4, 4) the tree's origins, with folded joints' children's origins premultiplied
    cap_link: np.ndarray  # (C,) capsules' links, those on a folded joint's child moved to the kept ancestor
    cap_a: np.ndarray  # (C, 3) capsule ends in the frame of cap_link
    cap_b: np.ndarray
    cap_moves: np.ndarray  # (C,) bool
    cap_anchor_link: np.ndarray  # (C,) the link whose origin anchors a moving capsule (0 for static ones)
    cap_reach: np.ndarray  # (C,) bound on the distance of a moving capsule's points from its anchor (inf: none)
    pairs: np.ndarray  # self-collision pairs with a moving capsule
    static_pairs: np.ndarray  # pairs of static capsules


_STRUCTURES: IdentityCache[_MovingStructure] = IdentityCache()


def _structure(robot: Robot, pairs: np.ndarray, moving_q: np.ndarray) -> _MovingStructure:
    key = (np.asarray(moving_q, dtype=np.int64).tobytes(), pairs.tobytes())
    return _STRUCTURES.get((robot,), key, lambda: _build_structure(robot, pairs, moving_q))


def _build_structure(robot: Robot, pairs: np.ndarray, moving_q: np.ndarray) -> _MovingStructure:
    tree, caps = robot.tree, robot.capsules
    moving_set = {int(i) for i in moving_q}
    link_moves = np.zeros(tree.n_links, dtype=bool)
    anchor = np.zeros(tree.n_links, dtype=np.int64)
    reach = np.zeros(tree.n_links)  # bound on |origin of link - its anchor|
    for j in range(len(tree.parent_link)):  # tree order: parents first
        k, p = j + 1, int(tree.parent_link[j])
        if link_moves[p]:
            link_moves[k], anchor[k] = True, anchor[p]
            reach[k] = reach[p] + float(np.linalg.norm(tree.origin[j, :3, 3]))
        elif int(tree.q_index[j]) in moving_set:
            link_moves[k], anchor[k] = True, k  # a revolute joint turns about its child's origin, which stays put
        if link_moves[k] and tree.joint_type[j] == JOINT_PRISMATIC:
            reach[k] = math.inf  # a slide has no such bound (and neither has anything below it)
    cap_moves = link_moves[caps.link]
    extent = np.maximum(np.linalg.norm(caps.a_in_link, axis=1), np.linalg.norm(caps.b_in_link, axis=1))
    cap_reach = np.where(cap_moves, reach[caps.link] + extent + caps.radius_m, math.inf)
    any_moving = cap_moves[pairs].any(axis=1) if len(pairs) else np.zeros(0, dtype=bool)
    fk_joints = np.nonzero(link_moves[1:])[0].astype(np.int64)
    # fold the moving fixed joints (tree order: a folded joint's own entry is already resolved when its children
    # are); the full list still computes every link right with the folded arrays, the check list skips the folded
    parent, origin = tree.parent_link.copy(), tree.origin.copy()
    cap_link, cap_a, cap_b = caps.link.copy(), caps.a_in_link.copy(), caps.b_in_link.copy()
    folded = [int(j) for j in fk_joints if tree.joint_type[j] == JOINT_FIXED]
    folded_set = set(folded)
    for f in folded:
        k = f + 1
        for j in np.nonzero(tree.parent_link == k)[0].tolist():
            parent[j], origin[j] = parent[f], origin[f] @ tree.origin[j]
        on_k = cap_link == k
        cap_link[on_k] = parent[f]
        cap_a[on_k] = cap_a[on_k] @ origin[f][:3, :3].T + origin[f][:3, 3]
        cap_b[on_k] = cap_b[on_k] @ origin[f][:3, :3].T + origin[f][:3, 3]
    check_joints = np.array([j for j in fk_joints if int(j) not in folded_set], dtype=np.int64)
    return _MovingStructure(fk_joints, check_joints, parent, origin, cap_link, cap_a, cap_b, cap_moves,
                            np.where(cap_moves, anchor[caps.link], 0), cap_reach,
                            np.ascontiguousarray(pairs[any_moving]).reshape(-1, 2),
                            np.ascontiguousarray(pairs[~any_moving]).reshape(-1, 2))


@njit(cache=True)
def _specialise(poses, cap_link, cap_a, cap_b, cap_r, cap_moves, anchor_link, cap_reach, pairs, env, pair_mask,
                o_center, o_radius, o_margin, cut):  # pragma: no cover - compiled
    """The pairs and obstacles a moving capsule can ever come within ``cut`` of, and the capsules the check reads.

    Returns (kept pairs renumbered into the selected capsules, the selected capsules, env capsules renumbered,
    pair mask rows of the moving env capsules)."""
    n_caps = cap_link.shape[0]
    wa = np.empty((n_caps, 3))
    wb = np.empty((n_caps, 3))
    anchor = np.empty((n_caps, 3))
    for c in range(n_caps):
        T = poses[cap_link[c]]
        for r in range(3):
            wa[c, r] = T[r, 0] * cap_a[c, 0] + T[r, 1] * cap_a[c, 1] + T[r, 2] * cap_a[c, 2] + T[r, 3]
            wb[c, r] = T[r, 0] * cap_b[c, 0] + T[r, 1] * cap_b[c, 1] + T[r, 2] * cap_b[c, 2] + T[r, 3]
            anchor[c, r] = poses[anchor_link[c], r, 3]
    used = np.zeros(n_caps, dtype=np.bool_)
    keep = np.zeros(pairs.shape[0], dtype=np.bool_)
    for p in range(pairs.shape[0]):
        i, j = pairs[p, 0], pairs[p, 1]
        if cap_moves[i] and cap_moves[j]:
            dx, dy, dz = anchor[i, 0] - anchor[j, 0], anchor[i, 1] - anchor[j, 1], anchor[i, 2] - anchor[j, 2]
            gap = math.sqrt(dx * dx + dy * dy + dz * dz) - cap_reach[i] - cap_reach[j]
        else:
            m, s = (i, j) if cap_moves[i] else (j, i)
            gap = point_segment_distance(anchor[m], wa[s], wb[s]) - cap_r[s] - cap_reach[m]
        if not gap > cut:
            keep[p] = True
            used[i] = True
            used[j] = True
    n_env = 0
    for ci in range(env.shape[0]):
        if cap_moves[env[ci]]:
            used[env[ci]] = True
            n_env += 1
    new_index = np.cumsum(used) - 1
    selected = np.nonzero(used)[0]
    kept = np.empty((int(keep.sum()), 2), dtype=np.int64)
    n = 0
    for p in range(pairs.shape[0]):
        if keep[p]:
            kept[n, 0] = new_index[pairs[p, 0]]
            kept[n, 1] = new_index[pairs[p, 1]]
            n += 1
    env_new = np.empty(n_env, dtype=np.int64)
    mask = np.zeros((n_env, o_center.shape[0]), dtype=np.uint8)
    n = 0
    for ci in range(env.shape[0]):
        c = env[ci]
        if not cap_moves[c]:
            continue
        env_new[n] = new_index[c]
        for k in range(o_center.shape[0]):
            dx, dy, dz = anchor[c, 0] - o_center[k, 0], anchor[c, 1] - o_center[k, 1], anchor[c, 2] - o_center[k, 2]
            gap = math.sqrt(dx * dx + dy * dy + dz * dz) - o_radius[k] - cap_reach[c] - o_margin[k]
            mask[n, k] = 0 if gap > cut else pair_mask[ci, k]
        n += 1
    return kept, selected, env_new, mask


def moving_kernel_args(checker: CollisionChecker, q_ref: np.ndarray, moving_q: np.ndarray,
                       margin_m: float = 0.0) -> tuple:  # type: ignore[type-arg]
    """Kernel data for :func:`collides_moving`: the checker specialised to postures that differ from ``q_ref``
    only in the joints ``moving_q`` (indices into q).

    Layout: (poses at q_ref, joints the check recomputes, parent, jtype, qidx, origin, axis, capsule link, a, b,
    radius, env capsules, pair mask, the obstacle arrays (13, as CollisionChecker.kernel_args), pairs, margin,
    static part collides, every joint whose child link moves). The check skips the moving fixed joints (their
    products are folded into the parent and origin arrays); the last list computes every moving link's pose with
    the same arrays (for :func:`link_positions`).
    """
    robot, o = checker.robot, checker.obstacle_set
    tree, caps = robot.tree, robot.capsules
    st = _structure(robot, checker._pairs, moving_q)
    poses = tree.fk(np.ascontiguousarray(q_ref, dtype=np.float64), checker.base_pose)
    env = checker.env_capsules
    pairs, sel, env_new, mask = _specialise(poses, caps.link, caps.a_in_link, caps.b_in_link, caps.radius_m,
                                            st.cap_moves, st.cap_anchor_link, st.cap_reach, st.pairs, env,
                                            checker.pair_mask, o.center, o.radius, o.margin,
                                            float(margin_m) + _CULL_SLACK_M)
    static_env = st.cap_moves[env] == 0
    static_clearance = _clearance_of_poses(poses, caps.link, caps.a_in_link, caps.b_in_link, caps.radius_m,
                                           np.ascontiguousarray(env[static_env]),
                                           np.ascontiguousarray(checker.pair_mask[static_env]), o.kind,
                                           o.world_to_local, o.param, o.center, o.radius, o.margin, o.grid_index,
                                           o.grid_origin, o.grid_cell, o.grid_dims, o.grid_offset, o.grid_data,
                                           o.grid_band, st.static_pairs, float(margin_m))
    return (poses, st.check_joints, st.parent, tree.joint_type, tree.q_index, st.origin, tree.axis,
            np.ascontiguousarray(st.cap_link[sel]), np.ascontiguousarray(st.cap_a[sel]),
            np.ascontiguousarray(st.cap_b[sel]), np.ascontiguousarray(caps.radius_m[sel]), env_new,
            mask, o.kind, o.world_to_local, o.param, o.center, o.radius, o.margin,
            o.grid_index, o.grid_origin, o.grid_cell, o.grid_dims, o.grid_offset, o.grid_data, o.grid_band,
            pairs, float(margin_m), bool(static_clearance < margin_m), st.fk_joints)


@njit(cache=True, inline="always")
def collides_moving(q, c, poses, A):  # pragma: no cover - compiled
    """Posture q comes closer than the margin (c from :func:`moving_kernel_args`). ``poses`` must hold c[0]'s
    static link poses (only the moving links are overwritten); A is (3, 4) scratch."""
    if c[28]:
        return True
    _fk_joints_into(q, c[1], c[2], c[3], c[4], c[5], c[6], poses, A)
    margin = c[27]
    d = _clearance_of_poses(poses, c[7], c[8], c[9], c[10], c[11], c[12], c[13], c[14], c[15], c[16], c[17], c[18],
                            c[19], c[20], c[21], c[22], c[23], c[24], c[25], c[26], margin)
    return d < margin


@njit(cache=True)
def link_positions(Q, c, link, out):  # pragma: no cover - compiled
    """out[i] = position of ``link`` for posture Q[i] (c from :func:`moving_kernel_args`, with c[1] a list of
    joints that computes the link: c[29] or those of it above the link; or the link lies on the static body, whose
    pose c[0] holds)."""
    poses = c[0].copy()
    A = np.empty((3, 4))
    for i in range(Q.shape[0]):
        _fk_joints_into(Q[i], c[1], c[2], c[3], c[4], c[5], c[6], poses, A)
        out[i, 0] = poses[link, 0, 3]
        out[i, 1] = poses[link, 1, 3]
        out[i, 2] = poses[link, 2, 3]
