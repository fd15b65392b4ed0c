"""Walking clips for the locomotion planner: BVH -> normalised joint positions -> a motion graph."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from planner.motion_graph import MotionGraph, WalkClip, build_motion_graph
from retarget.bvh import BvhMotion, read_bvh
from retarget.human_to_robot import SkeletonMap, _to_z_up, load_skeleton_map

from .databases import ACTIONS_DIR, DEFAULT_SKELETON_MAP
from .errors import UserError

__all__ = ["walk_clip", "load_walk_clips", "walking_graph", "DEFAULT_THRESHOLD"]

# Mean squared distance per point, in (leg length)^2, under which a transition is accepted.
DEFAULT_THRESHOLD = 0.008


def walk_clip(motion: BvhMotion, smap: SkeletonMap, name: str = "") -> WalkClip:
    """Joint positions (z up) divided by the skeleton's leg length, so thresholds are unit-free."""
    if "left" not in smap.legs or "right" not in smap.legs:
        raise UserError("the skeleton map needs [legs.left] and [legs.right] for walking clips")
    lh, lk, la = (motion.joint_index(n) for n in smap.legs["left"])
    rh, _, ra = (motion.joint_index(n) for n in smap.legs["right"])
    leg = float(np.linalg.norm(motion.joints[lk].offset) + np.linalg.norm(motion.joints[la].offset))
    P = _to_z_up(motion.positions(), smap.up_axis) / leg
    rk = motion.joint_index(smap.legs["right"][1])
    cloud = (0, lh, lk, la, rh, rk, ra)  # root and legs: what a walk's similarity is about
    return WalkClip(name or (motion.source.stem if motion.source else "clip"), P, lh, rh, la, ra, 0, cloud,
                    motion.frame_time_s)


def load_walk_clips(folder: Path | None = None, skeleton_map: Path = DEFAULT_SKELETON_MAP) -> list[WalkClip]:
    root = folder or (ACTIONS_DIR / "walk")
    paths = sorted(root.glob("*.bvh"))
    if not paths:
        raise UserError(f"no walking clips in {root}; run 'blendwalk examples walk'")
    smap = load_skeleton_map(skeleton_map)
    return [walk_clip(read_bvh(p), smap, p.stem) for p in paths]


def walking_graph(clips: list[WalkClip], threshold: float = DEFAULT_THRESHOLD) -> MotionGraph:
    return build_motion_graph(clips, threshold)
