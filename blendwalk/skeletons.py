"""The shipped skeleton maps and the recognition of a clip's convention.

``configs/retarget/*.toml``: ``cmu`` (Hahne's MotionBuilder-friendly CMU layout, and the generated examples),
``cmu_asf`` (CMU's ASF bone names), ``daz`` (DAZ / Poser) and ``mixamo``. A clip read without ``--map`` is given
the first of them, in that order, whose every joint it has (names compared without regard to case); the up axis
and the unit are then found in the clip itself (``retarget.fit_skeleton``).
"""

from __future__ import annotations

import functools
from pathlib import Path

from retarget import BvhMotion, SkeletonMap, load_skeleton_map
from retarget.human_to_robot import recognise_skeleton

from .config import CONFIG_DIR

__all__ = ["MAPS_DIR", "SHIPPED_MAP_ORDER", "shipped_skeleton_maps", "skeleton_map_for", "shipped_map_paths"]

MAPS_DIR = CONFIG_DIR / "retarget"
SHIPPED_MAP_ORDER = ("cmu", "cmu_asf", "daz", "mixamo")


def shipped_map_paths() -> list[Path]:
    return [MAPS_DIR / f"{name}.toml" for name in SHIPPED_MAP_ORDER]


@functools.cache
def shipped_skeleton_maps() -> tuple[SkeletonMap, ...]:
    """The shipped maps, read once per process (every clip of a folder is recognised against them)."""
    return tuple(load_skeleton_map(p) for p in shipped_map_paths())


def skeleton_map_for(motion: BvhMotion, explicit: Path | None = None) -> SkeletonMap:
    """``explicit``'s map, or the shipped one that fits ``motion`` (see the module's text)."""
    if explicit is not None:
        return load_skeleton_map(explicit)
    return recognise_skeleton(motion, shipped_skeleton_maps())
