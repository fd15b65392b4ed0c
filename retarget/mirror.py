"""Mirroring a motion through the skeleton's sagittal plane: a right-arm example becomes a left-arm one.

The mirror M negates the lateral axis (found from the two hips, see :func:`lateral_axis`).
Each joint is paired with its mirror image by the skeleton's structure: two children of
mirrored parents whose offsets are mirror images (``offset_b = M offset_a``); a joint on the
midline is its own pair. The mirrored motion keeps the file's skeleton and gives every joint
its partner's local motion conjugated by M: rotations ``M R M`` (in the joint's own channel
order), translations ``M t``. On an exactly symmetric skeleton (the generated clips) every joint
lands on its partner's mirror image; on a real capture, whose two sides differ a little, as near
as the bones allow. A skeleton that is not symmetric is refused, naming the joint.
"""

from __future__ import annotations

import numpy as np

from .bvh import BvhMotion, euler_to_matrices, matrices_to_euler
from .errors import RetargetError

__all__ = ["lateral_axis", "mirror_partners", "mirror_motion", "acting_arm"]

# an offset and its partner's mirror image may differ by this share of their length: a real capture's two sides differ
# (the CMU subjects' left and right bones by up to about 10 %, their directions by some degrees)
SYMMETRY_TOLERANCE = 0.3
SMALL_BONE_SHARE = 0.02  # ... and small bones (fingers) by this share of the longest bone more
_AXES = "XYZ"


def lateral_axis(motion: BvhMotion, left_hip: str, right_hip: str) -> int:
    """The skeleton's left-right axis (0, 1 or 2): the one along which the two hips lie apart."""
    d = motion.joints[motion.joint_index(left_hip)].offset - motion.joints[motion.joint_index(right_hip)].offset
    if not np.any(d):
        raise RetargetError(f"the hips {left_hip!r} and {right_hip!r} sit at the same place: no left-right axis")
    return int(np.argmax(np.abs(d)))


def _children(motion: BvhMotion) -> list[list[int]]:
    out: list[list[int]] = [[] for _ in motion.joints]
    for i, j in enumerate(motion.joints):
        if j.parent >= 0:
            out[j.parent].append(i)
    return out


def mirror_partners(motion: BvhMotion, axis: int) -> list[int]:
    """For every joint, the index of its mirror image (itself on the midline)."""
    M = np.ones(3)
    M[axis] = -1.0
    joints = motion.joints
    scale = max(float(np.linalg.norm(j.offset)) for j in joints) or 1.0
    kids = _children(motion)

    def place(k: int) -> np.ndarray:
        """Where a joint sits from its parent; for one at its parent (a zero offset, as CMU's clavicles) where its
        first child sits, so that a left and a right one tell apart."""
        off = joints[k].offset
        while not np.linalg.norm(off) > 1e-6 * scale and kids[k]:
            k = kids[k][0]
            off = off + joints[k].offset
        end = joints[k].end_site
        return off + end if not np.linalg.norm(off) > 1e-6 * scale and end is not None else off

    partner = [-1] * len(joints)
    root = next(i for i, j in enumerate(joints) if j.parent < 0)
    partner[root] = root
    todo = [(root, root)]
    while todo:
        a, b = todo.pop()  # mirrored parents (a == b: on the midline)
        free = list(kids[b])
        for c in kids[a]:
            if partner[c] >= 0:  # paired already, as the image of a sibling on the midline
                continue
            want = M * place(c)
            tol = SYMMETRY_TOLERANCE * float(np.linalg.norm(want)) + SMALL_BONE_SHARE * scale
            match = [d for d in free if np.linalg.norm(place(d) - want) <= tol
                     and len(joints[d].channels) == len(joints[c].channels)]
            if not match:
                raise RetargetError(f"the skeleton is not symmetric: joint {joints[c].name!r} has no mirror image "
                                    f"under {joints[b].name!r}; it cannot be mirrored")
            d = min(match, key=lambda k: float(np.linalg.norm(place(k) - want)))
            free.remove(d)
            partner[c], partner[d] = d, c
            todo.append((c, d))
    unpaired = [joints[c].name for c in range(len(joints)) if partner[c] < 0]
    if unpaired:
        raise RetargetError(f"the skeleton is not symmetric: {unpaired[0]!r} found no mirror image")
    return partner


def mirror_motion(motion: BvhMotion, axis: int) -> BvhMotion:
    """The motion mirrored through the plane normal to ``axis`` (see the module's text)."""
    partner = mirror_partners(motion, axis)
    M = np.eye(3)
    M[axis, axis] = -1.0
    slices = motion.channel_slices()
    values = np.empty_like(motion.values)
    for i, joint in enumerate(motion.joints):
        src = motion.values[:, slices[partner[i]]]
        src_channels = motion.joints[partner[i]].channels
        rot = [k for k, ch in enumerate(joint.channels) if ch.endswith("rotation")]
        pos = [k for k, ch in enumerate(joint.channels) if ch.endswith("position")]
        out = np.empty_like(src)
        if rot:
            order = "".join(joint.channels[k][0].upper() for k in rot)
            src_rot = [k for k, ch in enumerate(src_channels) if ch.endswith("rotation")]
            src_order = "".join(src_channels[k][0].upper() for k in src_rot)
            R = euler_to_matrices(src_order, src[:, src_rot])
            out[:, rot] = matrices_to_euler(order, M @ R @ M)
        for k in pos:
            ch = joint.channels[k][0].upper()
            src_k = next(s for s, c in enumerate(src_channels) if c.endswith("position") and c[0].upper() == ch)
            out[:, k] = src[:, src_k] * (-1.0 if _AXES.index(ch) == axis else 1.0)
        values[:, slices[i]] = out
    return BvhMotion(motion.joints, motion.frame_time_s, values, motion.source)


def acting_arm(motion: BvhMotion, wrists: dict[str, str], root: str | None = None) -> str:
    """The arm (a key of ``wrists``: arm name -> wrist joint) whose wrist travels farthest relative to the root."""
    P = motion.positions()
    r = P[:, motion.joint_index(root) if root is not None else 0]
    travel = {arm: float(np.linalg.norm(np.diff(P[:, motion.joint_index(w)] - r, axis=0), axis=1).sum())
              for arm, w in wrists.items()}
    return max(travel, key=lambda a: travel[a])
