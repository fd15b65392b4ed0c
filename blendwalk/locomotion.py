"""Walking clips for the locomotion planner: BVH -> normalised joint positions -> a motion graph.

The graph of the shipped walking clips is cached under ``.blendwalk-cache/`` keyed by the
hashes of the clips, the skeleton map, the threshold and the graph schema (a pickle of
plain arrays and dataclasses, read back only from that cache).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import pickle
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

import planner
from planner.locomotion.astar import (
    SegmentPath,
    distinct_successors,
    on_the_spot_segments,
    segment_paths,
    transition_transforms,
)
from planner.locomotion.gait import GAIT_SHAPES, PERIODS_S, choose_gait
from planner.locomotion.leg_ik import leg_geometry
from planner.locomotion.motion_graph import MotionGraph, WalkClip, build_motion_graph
from planner.locomotion.walking_pattern import Gait
from planner.model.drive import JointDrive
from retarget.bvh import BvhMotion, read_bvh
from retarget.human_to_robot import SkeletonMap, fit_skeleton, load_skeleton_map, to_z_up

from .databases import ACTIONS_DIR, CACHE_DIR, DEFAULT_SKELETON_MAP
from .errors import UserError

__all__ = ["gait_for", "walk_clip", "load_walk_clips", "walking_graph", "DEFAULT_THRESHOLD", "Walking", "walking_for",
           "GRAPH_SCHEMA", "WALK_RATE_HZ", "dropped_clips"]

GRAPH_SCHEMA = 4  # 2: transitions as arrays; 3: the planner grouped in packages; 4: clips resampled to one rate
GAIT_SCHEMA = 1  # the chosen gait's cache file

# Mean squared distance per point, in (leg length)^2, under which a transition is accepted.
DEFAULT_THRESHOLD = 0.008


WALK_RATE_HZ = 30.0  # every walking clip is resampled to this rate (the shipped clips'): transitions count frames


def walk_clip(motion: BvhMotion, smap: SkeletonMap, name: str = "", rate_hz: float = WALK_RATE_HZ) -> WalkClip:
    """Joint positions (z up, the clip's own up axis found from ankles to hips) divided by the skeleton's leg length,
    so thresholds are unit-free, resampled to ``rate_hz`` (linearly: they are positions)."""
    if "left" not in smap.legs or "right" not in smap.legs:
        raise UserError("the skeleton map needs [legs.left] and [legs.right] for walking clips")
    fit = fit_skeleton(motion, smap)
    lh, lk, la = (motion.joint_index(n) for n in smap.legs["left"])
    rh, _, ra = (motion.joint_index(n) for n in smap.legs["right"])
    leg = float(np.linalg.norm(motion.joints[lk].offset) + np.linalg.norm(motion.joints[la].offset))
    P = to_z_up(motion.positions(), fit.up_axis) / leg
    frame_time = motion.frame_time_s
    if abs(frame_time * rate_hz - 1.0) > 1e-3 and motion.n_frames > 1:
        t = np.arange(motion.n_frames) * frame_time
        t_new = np.arange(0.0, t[-1] + 1e-9, 1.0 / rate_hz)
        flat = P.reshape(motion.n_frames, -1)
        P = np.stack([np.interp(t_new, t, flat[:, k]) for k in range(flat.shape[1])], axis=1).reshape(
            len(t_new), *P.shape[1:])
        frame_time = 1.0 / rate_hz
    rk = motion.joint_index(smap.legs["right"][1])
    root = next(i for i, j in enumerate(motion.joints) if j.parent < 0)
    cloud = (root, lh, lk, la, rh, rk, ra)  # root and legs (through the map): what a walk's similarity is about
    return WalkClip(name or (motion.source.stem if motion.source else "clip"), P, lh, rh, la, ra, root, cloud,
                    frame_time)


def load_walk_clips(folder: Path | None = None, skeleton_map: Path | None = DEFAULT_SKELETON_MAP) -> list[WalkClip]:
    """The walking clips of ``folder`` (default: the shipped ones); ``skeleton_map`` None: each clip's convention
    recognised among the shipped maps."""
    from .skeletons import skeleton_map_for

    root = folder or (ACTIONS_DIR / "walk")
    paths = sorted(root.glob("*.bvh"))
    if not paths:
        raise UserError(f"no walking clips in {root}; run 'blendwalk examples walk'")
    given = load_skeleton_map(skeleton_map) if skeleton_map is not None else None
    out = []
    for p in paths:
        motion = read_bvh(p)
        out.append(walk_clip(motion, given or skeleton_map_for(motion), p.stem))
    return out


def dropped_clips(graph: MotionGraph) -> list[str]:
    """The clips none of whose segments the graph kept, each with why: no foot crossing to cut it at, or no
    transition within the threshold that joins it to the graph's largest strongly connected part."""
    kept = {int(graph.segments[k].clip) for k in graph.kept}
    cut = {int(s.clip) for s in graph.segments}
    out = []
    for ci, clip in enumerate(graph.clips):
        if ci in kept:
            continue
        why = ("no foot crossing found (is it a walk?)" if ci not in cut else
               "no transition within the threshold joins it both ways to the other clips")
        out.append(f"{clip.name}: {why}")
    return out


def walking_graph(clips: list[WalkClip], threshold: float = DEFAULT_THRESHOLD) -> MotionGraph:
    return build_motion_graph(clips, threshold)


@dataclass(frozen=True)
class Walking:
    """What the whole-body planner walks with: the graph, its segments' root paths and transition transforms,
    scaled to one robot's legs."""

    graph: MotionGraph
    paths: list[SegmentPath]
    transforms: dict[tuple[int, int], np.ndarray]
    scale_m: float
    successors: dict[int, list[int]]  # the distinct successors of each segment (see planner.distinct_successors)
    arm_cycle: np.ndarray | None = None  # (P, n_q) the arms over one gait cycle, retargeted from a walking clip


def _graph_key(paths: list[Path], skeleton_map: Path | None, threshold: float) -> str:
    from .skeletons import shipped_map_paths

    h = hashlib.sha256(f"graph{GRAPH_SCHEMA}:{threshold!r}".encode())
    for p in [*paths, *([skeleton_map] if skeleton_map is not None else shipped_map_paths())]:
        h.update(p.name.encode())
        h.update(p.read_bytes())
    return h.hexdigest()


def cached_graph(folder: Path | None = None, skeleton_map: Path | None = DEFAULT_SKELETON_MAP,
                 threshold: float = DEFAULT_THRESHOLD, cache_dir: Path | None = CACHE_DIR,
                 progress: Callable[[int, int], None] | None = None) -> MotionGraph:
    """The motion graph of the walking clips in ``folder`` (default: the shipped ones), from the cache when unchanged."""
    root = folder or (ACTIONS_DIR / "walk")
    paths = sorted(root.glob("*.bvh"))
    if not paths:
        raise UserError(f"no walking clips in {root}; run 'blendwalk examples walk'")
    key = _graph_key(paths, skeleton_map, threshold)
    cached = None if cache_dir is None else cache_dir / f"walk-graph-{key[:16]}.pickle"
    if cached is not None and cached.is_file():
        try:
            with cached.open("rb") as f:
                graph = pickle.load(f)
        except (pickle.UnpicklingError, ImportError, AttributeError, EOFError, TypeError):
            graph = None  # written by another version of the code: rebuilt below
        if isinstance(graph, MotionGraph):
            return graph
    graph = build_motion_graph(load_walk_clips(root, skeleton_map), threshold, progress=progress)
    if cached is not None:
        cached.parent.mkdir(parents=True, exist_ok=True)
        tmp = cached.with_suffix(f".{os.getpid()}.tmp")  # one per process: parallel writers never share it
        with tmp.open("wb") as f:
            pickle.dump(graph, f)
        tmp.replace(cached)
    return graph


def walking_for(robot: planner.Robot, graph: MotionGraph | None = None) -> Walking | None:
    """The walk data scaled to ``robot``'s legs (hip to ankle against the clips' unit leg); None without legs."""
    if not robot.legged or "left" not in robot.legs:
        return None
    key = None
    if graph is None:  # the shipped clips: kept per robot and clip set for the life of the process
        clips = sorted((ACTIONS_DIR / "walk").glob("*.bvh"))
        limits = hashlib.sha256(np.ascontiguousarray(robot.tree.lower).tobytes()
                                + np.ascontiguousarray(robot.tree.upper).tobytes()).hexdigest()[:16]
        key = (robot.name, f"{robot.source}:{limits}", _graph_key(clips, DEFAULT_SKELETON_MAP, DEFAULT_THRESHOLD))
        if key in _WALKING:
            return _WALKING[key]
    g = graph or cached_graph()
    legs = leg_geometry(robot, "left")
    scale = legs.thigh_m + legs.shank_m
    frame_time = g.clips[0].frame_time_s if g.clips else 1.0 / 30.0
    paths = segment_paths(g, scale, frame_time)
    transforms = transition_transforms(g, scale)
    walking = Walking(g, paths, transforms, scale,
                      distinct_successors(g, paths, transforms, on_the_spot_segments(paths, scale)),
                      arm_swing_cycle(robot))
    if key is not None:
        _WALKING[key] = walking
    return walking


_WALKING: dict[tuple[str, str, str], Walking] = {}
_GAITS: dict[str, Gait] = {}


def gait_for(robot: planner.Robot, drive: JointDrive, cache_dir: Path | None = CACHE_DIR) -> Gait:
    """The fastest gait ``robot``'s joints can follow with ``drive`` (planner.locomotion.gait.choose_gait, about
    a second), kept per robot file and drive for the process and on disk."""
    h = hashlib.sha256(f"gait{GAIT_SCHEMA}:{GAIT_SHAPES!r}:{PERIODS_S!r}".encode())
    for path in (robot.source, robot.model.path):
        if path is not None and Path(path).is_file():
            h.update(Path(path).read_bytes())
    for arr in (drive.no_load_speed_rad_s, drive.stall_torque_nm, drive.rotor_inertia_kg_m2, robot.tree.lower,
                robot.tree.upper):
        h.update(np.ascontiguousarray(arr, dtype=float).tobytes())
    h.update(repr(drive.duty_share).encode())
    key = h.hexdigest()[:16]
    if key in _GAITS:
        return _GAITS[key]
    cached = None if cache_dir is None else cache_dir / f"gait-{robot.name}-{key}.json"
    if cached is not None and cached.is_file():
        try:
            gait = Gait(**json.loads(cached.read_text()))
        except (ValueError, TypeError):
            gait = None  # written by another version: chosen again below
        if gait is not None:
            _GAITS[key] = gait
            return gait
    walking = walking_for(robot)
    gait = choose_gait(robot, drive, arm_cycle=walking.arm_cycle if walking else None)
    if cached is not None:
        cached.parent.mkdir(parents=True, exist_ok=True)
        tmp = cached.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(json.dumps(dataclasses.asdict(gait)))
        tmp.replace(cached)
    _GAITS[key] = gait
    return gait


ARM_SWING_CLIP = "walk_straight_0.8"
ARM_CYCLE_SAMPLES = 64


def arm_swing_cycle(robot: planner.Robot, folder: Path | None = None,
                    skeleton_map: Path = DEFAULT_SKELETON_MAP) -> np.ndarray | None:
    """One gait cycle of the arms of a straight walking clip, retargeted onto ``robot``: (ARM_CYCLE_SAMPLES, n_q),
    phase 0 a quarter cycle before the right ankle's fastest (mid-swing) frame, so that the first half is a step
    of the right foot. None when the clip is missing or has fewer than two right swings."""
    from retarget.human_to_robot import retarget_arms

    path = (folder or (ACTIONS_DIR / "walk")) / f"{ARM_SWING_CLIP}.bvh"
    if not path.is_file():
        return None
    motion = read_bvh(path)
    smap = load_skeleton_map(skeleton_map)
    q, _ = retarget_arms(motion, smap, robot)
    clip = walk_clip(motion, smap)
    ankle = clip.positions[:, clip.right_ankle, :2]
    speed = np.linalg.norm(np.gradient(ankle, axis=0), axis=1)
    peaks = [k for k in range(1, len(speed) - 1) if speed[k] >= speed[k - 1] and speed[k] > speed[k + 1]
             and speed[k] > 0.5 * speed.max()]
    if len(peaks) < 3:
        return None
    a, b = peaks[len(peaks) // 2 - 1], peaks[len(peaks) // 2]  # two mid-swings of the right foot, mid-clip
    frames = np.linspace(a, b, ARM_CYCLE_SAMPLES, endpoint=False)
    cycle = np.stack([np.interp(frames, np.arange(len(q)), q[:, j]) for j in range(q.shape[1])], axis=1)
    return np.roll(cycle, ARM_CYCLE_SAMPLES // 4, axis=0)  # the mid-swing at phase 0.25
