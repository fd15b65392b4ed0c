"""Action databases from example clips: generate, retarget, align, cache.

Clips live under ``configs/actions/<action>/*.bvh`` (the generated default data) or any
folder of BVH files, retargeted onto the robot with a skeleton map
(``configs/retarget/cmu.toml`` by default), plus ``*.robot.npz`` clips taught on the
robot itself (``blendwalk record``, already in its joint space). They are built into a
:class:`planner.ActionDatabase`, cached under ``.blendwalk-cache/`` keyed by the hashes
of the clips, the skeleton map, the robot files and the schema.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from pathlib import Path

import numpy as np

import planner
from planner.actions.action_db import DATABASE_SCHEMA, ActionDatabase, ExampleClip, build_action_database
from planner.model.config_fields import read_utf8
from retarget import RETARGET_VERSION, BvhMotion, SkeletonMap, acting_arm, lateral_axis, mirror_motion
from retarget.bvh import read_bvh
from retarget.human_to_robot import load_skeleton_map, retarget_arms

from .action_files import ACTION_FILE, register_actions_in
from .config import CONFIG_DIR
from .errors import UserError

__all__ = ["ACTIONS_DIR", "CACHE_DIR", "DEFAULT_SKELETON_MAP", "load_action_database", "clip_paths", "recorded_paths"]

ACTIONS_DIR = CONFIG_DIR / "actions"
CACHE_DIR = CONFIG_DIR.parent / ".blendwalk-cache"
DEFAULT_SKELETON_MAP = CONFIG_DIR / "retarget" / "cmu.toml"


def clip_paths(action: str, folder: Path | None = None) -> list[Path]:
    if folder is not None:
        register_actions_in(folder)
    if action not in planner.action_names():
        raise UserError(f"unknown action {action!r}; choose one of {', '.join(planner.action_names())} (or define "
                        f"it in {(folder or ACTIONS_DIR) / action / ACTION_FILE})")
    root = (folder or ACTIONS_DIR) / action
    paths = sorted(root.glob("*.bvh"))
    if not paths:
        raise UserError(f"no example clips in {root}; run 'blendwalk examples' to generate them")
    return paths


def recorded_paths(action: str, robot: planner.Robot, folder: Path | None = None) -> list[Path]:
    """Clips recorded on the robot by kinesthetic teaching (``blendwalk record``) for ``action``."""
    from .record import ROBOT_CLIP_SUFFIX, load_recorded_clip

    root = (folder or ACTIONS_DIR) / action
    return [p for p in sorted(root.glob(f"*{ROBOT_CLIP_SUFFIX}")) if load_recorded_clip(p).robot == robot.name]


INDEX_NAME = "index.csv"


def read_stroke_index(folder: Path) -> dict[str, int]:
    """Stroke frames by clip name from the ``stroke_frame`` column of ``folder/index.csv`` (a ``#`` header line names
    the columns, the first being the clip's name), as ``blendwalk segment`` writes it and a person may correct it;
    {} without the file or the column (the generated examples' index says when the hand arrives, ``arrival_frame``,
    and their strokes are found from the hand's path)."""
    path = folder / INDEX_NAME
    if not path.is_file():
        return {}
    text = read_utf8(path, "an index of example clips")
    lines = text.splitlines()
    header = next((ln for ln in lines if ln.lstrip().startswith("#")), "")
    columns = [c.strip() for c in header.lstrip().lstrip("#").split(",")]
    if "stroke_frame" not in columns:
        return {}
    col = columns.index("stroke_frame")
    out: dict[str, int] = {}
    for n, line in enumerate(lines, start=1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        parts = [p.strip() for p in line.split(",")]
        if len(parts) <= col or not parts[col].isdigit():
            raise planner.ConfigError(path, f"line {n}", f"'{', '.join(columns)}' with a whole-number stroke_frame",
                                      line)
        out[parts[0]] = int(parts[col])
    return out


def _hash(paths: list[Path], robot: planner.Robot, skeleton_map: Path | None, arm: str) -> str:
    from .skeletons import shipped_map_paths

    h = hashlib.sha256(f"schema{DATABASE_SCHEMA}:retarget{RETARGET_VERSION}:{arm}:mirrored-when-the-other-arm-acts"
                       .encode())
    for p in [*paths, *([skeleton_map] if skeleton_map is not None else shipped_map_paths())]:
        h.update(p.name.encode())
        h.update(p.read_bytes())
    if robot.source is not None:
        h.update(robot.source.read_bytes())
    if robot.model.path is not None:
        h.update(robot.model.path.read_bytes())
    h.update(np.ascontiguousarray(robot.tree.lower).tobytes() + np.ascontiguousarray(robot.tree.upper).tobytes())
    return h.hexdigest()


def as_example_for(motion: BvhMotion, smap: SkeletonMap, arm: str) -> BvhMotion:
    """The clip as an example for ``arm``: mirrored through the skeleton's sagittal plane when another arm acts in
    it (the generated clips act with the right arm; the left arm's examples are their mirror images). An arm the
    skeleton map does not name is left as it is."""
    wrists = {name: joints[2] for name, joints in smap.arms.items()}
    if arm not in wrists or len(wrists) < 2 or acting_arm(motion, wrists) == arm:
        return motion
    return mirror_motion(motion, lateral_axis(motion, smap.left_hip, smap.right_hip))


def load_action_database(robot: planner.Robot, action: str, arm: str = "right", folder: Path | None = None,
                         skeleton_map: Path | None = DEFAULT_SKELETON_MAP, cache_dir: Path | None = CACHE_DIR,
                         progress: Callable[[int, int], None] | None = None) -> ActionDatabase:
    """The database of ``action`` for ``robot``, from the cache when its sources are unchanged; ``skeleton_map``
    None: each clip's convention is recognised among the shipped maps (blendwalk.skeletons)."""
    if arm not in robot.arms:
        raise UserError(f"robot {robot.name!r} has no arm {arm!r}; it has: {', '.join(robot.arms)}")
    paths = clip_paths(action, folder)
    allowed = planner.action_spec(action).arms
    if allowed and arm not in allowed:
        raise UserError(f"action {action!r} is defined for the {', '.join(allowed)} arm"
                        f"{'s' if len(allowed) > 1 else ''} only (its action.toml), not {arm!r}")
    recorded = recorded_paths(action, robot, folder)
    index = paths[0].parent / INDEX_NAME
    key = _hash(paths + recorded + ([index] if index.is_file() else []), robot, skeleton_map, arm)
    cached = None if cache_dir is None else cache_dir / f"{robot.name}-{action}-{arm}-{key[:16]}.npz"
    if cached is not None and cached.is_file():
        return ActionDatabase.load(cached)
    from .skeletons import skeleton_map_for

    given = load_skeleton_map(skeleton_map) if skeleton_map is not None else None
    strokes = read_stroke_index(paths[0].parent)
    clips = []
    for i, p in enumerate(paths):
        raw = read_bvh(p)
        smap = given or skeleton_map_for(raw)
        motion = as_example_for(raw, smap, arm)
        q, _ = retarget_arms(motion, smap, robot)
        stroke = strokes.get(p.stem)
        if stroke is not None and not 0 < stroke < q.shape[0] - 1:
            raise planner.ConfigError(index, p.stem, f"a stroke frame inside the clip (1..{q.shape[0] - 2})", str(stroke))
        clips.append(ExampleClip(p.stem, q, motion.frame_time_s, stroke))
        if progress is not None:
            progress(i + 1, len(paths))
    from .record import ROBOT_CLIP_SUFFIX, load_recorded_clip

    for p in recorded:  # taught on the robot itself: already in its joint space
        rc = load_recorded_clip(p)
        if list(rc.joint_names) != list(robot.joint_names):
            raise UserError(f"{p}: recorded with joints that differ from robot {robot.name!r}'s; record it again")
        clips.append(ExampleClip(p.name[: -len(ROBOT_CLIP_SUFFIX)], rc.q_rad, rc.frame_time_s))
    db = build_action_database(action, arm, robot, clips, source_hash=key)
    if cached is not None:
        db.save(cached)
    return db
