"""Action databases: time-aligned example motions of one action in robot joint space.

Each example is a robot joint trajectory (already retargeted onto the robot). The
examples are warped piecewise-linearly in time so that every stroke (the frame of the
end effector's extreme, or the given contact frame) falls on one common frame
``stroke_frame`` of a common length; the end-effector position reached there (in the
robot's root frame) indexes the example for inverse blending. Blending
``M(w) = sum_j w_j M_j`` is linear in joint space.
"""

from __future__ import annotations

import hashlib
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np
from numba import njit

from ..errors import PlannerError
from ..model.robot import Robot

__all__ = ["ExampleClip", "ActionDatabase", "build_action_database", "detect_stroke_frame", "DATABASE_SCHEMA",
           "MAX_EXAMPLE_JOINT_SPEED_RAD_S", "example_jumps"]

DATABASE_SCHEMA = 3  # 2: strokes at the farthest hold, not at a via passing farther out; 3: the examples left out
# An example in which some joint turns faster than this from one frame to the next jumps: a retargeted arm swapping
# between its inverse-kinematics branches where its joint limits leave it no other way to follow the human (the
# shipped servos turn at 4.8 rad/s). A blend would carry the jump, and the collision check, which samples the blend
# a few times a frame, would not see the arm's way across it: such an example is left out of the database.
MAX_EXAMPLE_JOINT_SPEED_RAD_S = 50.0
SAME_SPOT_M = 0.01  # strokes ending this close reach one spot (one target, several strategies)
# A stroke is the first frame within this share of the farthest excursion from the rest posture.
_STROKE_SHARE = 0.995
_HOLD_SPEED_SHARE = 0.1
_HOLD_FAR_SHARE = 0.5


@dataclass(frozen=True)
class ExampleClip:
    """One example in robot joint space: (frames, n_q) at ``frame_time_s``; ``stroke_frame`` optional."""

    name: str
    q: np.ndarray
    frame_time_s: float
    stroke_frame: int | None = None


def detect_stroke_frame(eef_positions: np.ndarray) -> int:
    """The frame where the end effector arrives at its stroke: the hold farthest from where it started (a frame
    slower than _HOLD_SPEED_SHARE of the peak speed, at least _HOLD_FAR_SHARE of the farthest distance out), first
    reached within (1 - _STROKE_SHARE) of the farthest distance. A path that passes farther out on its way (a via
    over or around an obstacle) is not taken for the stroke. Without such a hold: the frame first at the extreme
    distance from the start."""
    p = np.asarray(eef_positions, dtype=float)
    d = np.linalg.norm(p - p[0], axis=1)
    speed = np.zeros(len(p))
    speed[1:-1] = 0.5 * np.linalg.norm(p[2:] - p[:-2], axis=1)
    hold = (speed <= _HOLD_SPEED_SHARE * speed.max()) & (d >= _HOLD_FAR_SHARE * d.max())
    hold[[0, -1]] = False
    if not hold.any():
        return int(np.argmax(d >= _STROKE_SHARE * d.max()))
    at = p[int(np.argmax(np.where(hold, d, -1.0)))]
    return int(np.argmax(np.linalg.norm(p - at, axis=1) <= (1.0 - _STROKE_SHARE) * d.max()))


def _warp(q: np.ndarray, stroke: int, length: int, common_stroke: int) -> np.ndarray:
    """Resample ``q`` to ``length`` frames with ``stroke`` landing on ``common_stroke``."""
    u = np.arange(length, dtype=float)
    src = np.where(u <= common_stroke, u * stroke / max(common_stroke, 1),
                   stroke + (u - common_stroke) * (q.shape[0] - 1 - stroke) / max(length - 1 - common_stroke, 1))
    i0 = np.clip(np.floor(src).astype(int), 0, q.shape[0] - 2)
    f = (src - i0)[:, None]
    return q[i0] * (1 - f) + q[i0 + 1] * f


@dataclass(frozen=True)
class ActionDatabase:
    action: str
    arm: str
    robot_name: str
    joint_names: tuple[str, ...]
    example_names: tuple[str, ...]
    motions: np.ndarray  # (E, T, n_q)
    stroke_frame: int
    reached_m: np.ndarray  # (E, 3) end effector at the stroke, robot root frame
    durations_s: np.ndarray  # (E,) original durations
    frame_time_s: float  # of the aligned motions (mean original duration / T)
    source_hash: str

    left_out: tuple[str, ...] = ()  # clips given but not taken in: they jump (MAX_EXAMPLE_JOINT_SPEED_RAD_S)

    @property
    def n_examples(self) -> int:
        return int(self.motions.shape[0])

    @property
    def n_frames(self) -> int:
        return int(self.motions.shape[1])

    @property
    def stroke_postures(self) -> np.ndarray:
        """(E, n_q) posture of every example at the stroke."""
        return self.motions[:, self.stroke_frame]

    def blend(self, weights: np.ndarray) -> np.ndarray:
        """M(w): (T, n_q) for weights (E,)."""
        return np.tensordot(np.asarray(weights, dtype=float), self.motions, axes=(0, 0))

    def posture(self, weights: np.ndarray, frame: float) -> np.ndarray:
        """q(w, t): frame ``frame`` (fractional allowed) of M(w)."""
        i0 = min(max(int(math.floor(frame)), 0), self.n_frames - 2)
        f = frame - i0
        pair = np.tensordot(np.asarray(weights, dtype=float), self.motions[:, i0:i0 + 2], axes=(0, 0))
        return pair[0] * (1 - f) + pair[1] * f

    def nearest(self, position_m: np.ndarray, k: int) -> np.ndarray:
        """Indices of the examples at the k stroke spots nearest ``position_m``: examples whose strokes end within
        SAME_SPOT_M of one another (one target reached by several strategies, e.g. straight and over) are one spot,
        and all of a chosen spot's examples are returned (nearest first)."""
        return _nearest_spots(np.ascontiguousarray(self.reached_m, dtype=np.float64), self.spots,
                              np.asarray(position_m, dtype=np.float64), int(k))

    @cached_property
    def spots(self) -> np.ndarray:
        """(E,) for each example the index of the first example whose stroke ends within SAME_SPOT_M of its own."""
        d = np.linalg.norm(self.reached_m[:, None] - self.reached_m[None], axis=2)
        return np.argmax(d <= SAME_SPOT_M, axis=1)

    # -- persistence ------------------------------------------------------------------------
    def save(self, path: str | Path) -> Path:
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        tmp = p.with_suffix(f".{os.getpid()}.tmp.npz")  # one per process: parallel writers never share it
        np.savez(tmp, schema=DATABASE_SCHEMA, action=self.action, arm=self.arm, robot_name=self.robot_name,
                 joint_names=np.array(self.joint_names), example_names=np.array(self.example_names),
                 motions=self.motions, stroke_frame=self.stroke_frame, reached_m=self.reached_m,
                 durations_s=self.durations_s, frame_time_s=self.frame_time_s, source_hash=self.source_hash,
                 left_out=np.array(self.left_out, dtype=str))
        tmp.replace(p)
        return p

    @staticmethod
    def load(path: str | Path) -> ActionDatabase:
        with np.load(Path(path), allow_pickle=False) as z:
            if int(z["schema"]) != DATABASE_SCHEMA:
                raise PlannerError(f"{path}: database schema {int(z['schema'])}, this version reads {DATABASE_SCHEMA}")
            return ActionDatabase(str(z["action"]), str(z["arm"]), str(z["robot_name"]),
                                  tuple(str(x) for x in z["joint_names"]), tuple(str(x) for x in z["example_names"]),
                                  z["motions"], int(z["stroke_frame"]), z["reached_m"], z["durations_s"],
                                  float(z["frame_time_s"]), str(z["source_hash"]),
                                  tuple(str(x) for x in z["left_out"]))


@njit(cache=True)
def _nearest_spots(reached, spots, position, k):  # pragma: no cover - compiled
    """ActionDatabase.nearest: the examples of the k spots met first in order of distance, nearest first."""
    n = reached.shape[0]
    d = np.empty(n)
    for i in range(n):
        dx = reached[i, 0] - position[0]
        dy = reached[i, 1] - position[1]
        dz = reached[i, 2] - position[2]
        d[i] = math.sqrt(dx * dx + dy * dy + dz * dz)
    order = np.argsort(d, kind="mergesort")  # stable: ties keep the examples' order
    chosen = np.zeros(n, dtype=np.bool_)  # by spot (a spot is named by its first example)
    n_chosen = 0
    for i in range(n):
        s = spots[order[i]]
        if not chosen[s] and n_chosen < k:
            chosen[s] = True
            n_chosen += 1
    out = np.empty(n, dtype=np.int64)
    m = 0
    for i in range(n):
        if chosen[spots[order[i]]]:
            out[m] = order[i]
            m += 1
    return out[:m]


def build_action_database(action: str, arm: str, robot: Robot, clips: Sequence[ExampleClip],
                          n_frames: int | None = None, source_hash: str = "") -> ActionDatabase:
    """Time-align the clips, find strokes, record what each example reaches. A clip that jumps (a joint faster than
    MAX_EXAMPLE_JOINT_SPEED_RAD_S between two frames) is left out and named in the database's ``left_out``."""
    if not clips:
        raise PlannerError(f"no example clips for action {action!r}")
    spec = robot.arm(arm)
    tree = robot.tree
    for c in clips:
        if c.q.ndim != 2 or c.q.shape[1] != tree.n_q or c.q.shape[0] < 3:
            raise PlannerError(f"example {c.name!r}: expected (frames >= 3, {tree.n_q}) joint values, got {c.q.shape}")
    jumps = [example_jumps(c) for c in clips]
    if all(jumps):
        raise PlannerError(f"every example clip of action {action!r} jumps (some joint faster than "
                           f"{MAX_EXAMPLE_JOINT_SPEED_RAD_S:g} rad/s between two frames; the arm cannot follow them "
                           f"without swapping inverse-kinematics branches): {', '.join(c.name for c in clips)}")
    left_out = tuple(c.name for c, j in zip(clips, jumps, strict=True) if j)
    clips = [c for c, j in zip(clips, jumps, strict=True) if not j]
    strokes, lengths = [], []
    for c in clips:
        if c.stroke_frame is None:
            eef = tree.fk_batch(c.q)[:, spec.end_effector_link, :3, 3]
            strokes.append(detect_stroke_frame(eef))
        else:
            strokes.append(int(c.stroke_frame))
        lengths.append(c.q.shape[0])
    T = int(n_frames or int(np.median(lengths)))
    ratio = float(np.median([s / (n - 1) for s, n in zip(strokes, lengths, strict=True)]))
    common = int(round(ratio * (T - 1)))
    motions = np.stack([_warp(c.q, s, T, common) for c, s in zip(clips, strokes, strict=True)])
    motions = np.clip(motions, tree.lower, tree.upper)
    reached = tree.fk_batch(motions[:, common])[:, spec.end_effector_link, :3, 3]
    durations = np.array([(c.q.shape[0] - 1) * c.frame_time_s for c in clips])
    if not source_hash:
        h = hashlib.sha256()
        for c in clips:
            h.update(np.ascontiguousarray(c.q).tobytes())
        source_hash = h.hexdigest()
    return ActionDatabase(action, arm, robot.name, tree.joint_names, tuple(c.name for c in clips), motions, common,
                          reached, durations, float(durations.mean() / (T - 1)), source_hash, left_out)


def example_jumps(clip: ExampleClip) -> bool:
    """Whether some joint of ``clip`` turns faster than MAX_EXAMPLE_JOINT_SPEED_RAD_S between two of its frames."""
    step_rad = float(np.abs(np.diff(clip.q, axis=0)).max()) if len(clip.q) > 1 else 0.0
    return step_rad > MAX_EXAMPLE_JOINT_SPEED_RAD_S * clip.frame_time_s
