"""Joint trajectories (radians) to servo trajectories (ticks) within the servo map's limits.

A trajectory must drive exactly the servo map's joints (each once) at finite, strictly
increasing times; anything else is refused, naming what differs. One that would exceed a
joint's velocity or acceleration limit is re-timed (uniformly slowed down, which keeps its
path and its shape); one that leaves a joint's position limits is refused, naming the
joint and the time: nothing is clipped silently.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .errors import RetargetError
from .servo_map import ServoMap

__all__ = ["ServoTrajectory", "TimeScaling", "to_servo_trajectory", "time_scale", "joint_mismatch", "times_problem"]

_LIMIT_SLACK_RAD = 1e-9
MAX_DURATION_S = 3600.0  # a trajectory longer than an hour is refused: a limit set wrong, not a motion


@dataclass(frozen=True)
class ServoTrajectory:
    """What the drivers play: sample times (s), servo IDs, goal ticks (samples, servos)."""

    times_s: np.ndarray
    ids: tuple[int, ...]
    goal_ticks: np.ndarray
    joints: tuple[str, ...] = ()

    @property
    def duration_s(self) -> float:
        return float(self.times_s[-1] - self.times_s[0]) if len(self.times_s) else 0.0


@dataclass(frozen=True)
class TimeScaling:
    """How much the trajectory was slowed down and which joint, limit and moment decided it."""

    stretch: float
    velocity_ratio: float
    acceleration_ratio: float
    limiting_joint: str
    limit: str = "velocity"  # "velocity" or "acceleration"
    at_time_s: float = 0.0  # where the limiting joint came closest to (or beyond) that limit, planned time

    def describe(self) -> str:
        ratio = self.velocity_ratio if self.limit == "velocity" else self.acceleration_ratio
        return (f"{self.limiting_joint}'s {self.limit} at t={self.at_time_s:.2f} s, {ratio:.2f} of its limit"
                + (f": re-timed x{self.stretch:.2f}" if self.stretch > 1.0 else ""))


def joint_mismatch(joint_names: Sequence[str], servo_map: ServoMap) -> str:
    """"" when ``joint_names`` are exactly the servo map's joints, each once (in any order); otherwise what
    differs, in words: duplicated names, names no servo drives, servos the names leave out."""
    names = list(joint_names)
    dup = sorted({n for n in names if names.count(n) > 1})
    mapped = [s.joint for s in servo_map.servos]
    unknown = [n for n in dict.fromkeys(names) if n not in mapped]
    missing = [j for j in mapped if j not in names]
    parts = ([f"named more than once: {', '.join(dup)}"] if dup else []) \
        + ([f"no servo drives: {', '.join(unknown)}"] if unknown else []) \
        + ([f"servos with no column: {', '.join(missing)}"] if missing else [])
    return "; ".join(parts)


def times_problem(times_s: np.ndarray, n_samples: int | None = None) -> str:
    """"" when ``times_s`` is a 1-D array of at least two finite, strictly increasing times (``n_samples`` of
    them when given); otherwise what is wrong, naming the first bad sample."""
    t = np.asarray(times_s)
    if t.ndim != 1 or not np.issubdtype(t.dtype, np.number) or np.issubdtype(t.dtype, np.complexfloating):
        return f"times must be a 1-D array of numbers (got shape {t.shape}, dtype {t.dtype})"
    if n_samples is not None and len(t) != n_samples:
        return f"{len(t)} times for {n_samples} samples"
    if len(t) < 2:
        return f"at least two samples are needed (got {len(t)})"
    bad = np.nonzero(~np.isfinite(t))[0]
    if bad.size:
        return f"time {int(bad[0])} is {t[bad[0]]}: times must be finite"
    back = np.nonzero(np.diff(t.astype(float)) <= 0)[0]
    if back.size:
        k = int(back[0])
        return f"times must increase: sample {k + 1} ({float(t[k + 1])} s) is not after sample {k} ({float(t[k])} s)"
    return ""


def time_scale(times_s: np.ndarray, q: np.ndarray, max_velocity: np.ndarray, max_acceleration: np.ndarray,
               joint_names: Sequence[str]) -> tuple[np.ndarray, TimeScaling]:
    """New sample times so that no joint exceeds its velocity or acceleration limit."""
    problem = times_problem(times_s, q.shape[0])
    if problem:
        raise RetargetError(problem)
    t = np.asarray(times_s, dtype=float)
    dt = np.diff(t)
    v = np.diff(q, axis=0) / dt[:, None]
    rv = np.abs(v) / max_velocity
    ra = np.zeros_like(rv[:1])
    if len(t) > 2:
        a = np.diff(v, axis=0) / (0.5 * (dt[1:] + dt[:-1]))[:, None]
        ra = np.abs(a) / max_acceleration
    v_ratio, a_ratio = float(rv.max()), float(ra.max())
    stretch = max(1.0, v_ratio, float(np.sqrt(a_ratio)))
    by_velocity = v_ratio >= np.sqrt(a_ratio)
    grid = rv if by_velocity else ra
    k, which = np.unravel_index(int(np.argmax(grid)), grid.shape)
    new_t = t[0] + (t - t[0]) * stretch
    return new_t, TimeScaling(stretch, v_ratio, a_ratio, joint_names[int(which)],
                              "velocity" if by_velocity else "acceleration", float(t[int(k) + (0 if by_velocity else 1)]))


def to_servo_trajectory(times_s: np.ndarray, q: np.ndarray, joint_names: Sequence[str], servo_map: ServoMap,
                        ) -> tuple[ServoTrajectory, TimeScaling]:
    """Map every servo's joint to ticks, after re-timing to the servo map's limits. Refuses (RetargetError) a
    trajectory whose joints are not exactly the servo map's, or whose times are not finite and increasing."""
    q = np.asarray(q, dtype=float)
    if q.ndim != 2 or q.shape[1] != len(joint_names):
        raise RetargetError(f"expected (samples, {len(joint_names)}) joint values, got {q.shape}")
    mismatch = joint_mismatch(joint_names, servo_map)
    if mismatch:
        where = f" ({servo_map.source})" if servo_map.source else ""
        raise RetargetError(f"the trajectory's joints do not match the servo map{where}: {mismatch}")
    problem = times_problem(times_s, q.shape[0])
    if problem:
        raise RetargetError(f"the trajectory's times: {problem}")
    if not np.all(np.isfinite(q)):
        raise RetargetError("the trajectory holds NaN or infinite joint values")
    specs = list(servo_map.servos)
    cols = [list(joint_names).index(s.joint) for s in specs]
    qs = q[:, cols]
    for k, s in enumerate(specs):
        bad = np.nonzero((qs[:, k] < s.min_position_rad - _LIMIT_SLACK_RAD)
                         | (qs[:, k] > s.max_position_rad + _LIMIT_SLACK_RAD))[0]
        if bad.size:
            i = int(bad[0])
            raise RetargetError(f"joint {s.joint!r} leaves its servo limits [{s.min_position_rad:.3f}, "
                                f"{s.max_position_rad:.3f}] rad at t={float(times_s[i]):.3f} s ({qs[i, k]:.3f} rad)")
    vmax = np.array([s.max_velocity_rad_s for s in specs])
    amax = np.array([math.inf if s.max_acceleration_rad_s2 is None else s.max_acceleration_rad_s2 for s in specs])
    new_t, scaling = time_scale(np.asarray(times_s, dtype=float), qs, vmax, amax, [s.joint for s in specs])
    if new_t[-1] - new_t[0] > MAX_DURATION_S:
        raise RetargetError(f"re-timed to the servo map's limits the trajectory would last {new_t[-1] - new_t[0]:.3g} s "
                            f"(x{scaling.stretch:.3g}, set by joint {scaling.limiting_joint!r}'s {scaling.limit} limit at "
                            f"t={scaling.at_time_s:.2f} s), more than the {MAX_DURATION_S:g} s a trajectory may last: check "
                            "that limit in the servo map")
    ticks = np.empty(qs.shape, dtype=np.int64)
    for k, s in enumerate(specs):
        m = s.model
        ticks[:, k] = np.round(m.center_tick + s.zero_offset_ticks + s.direction * qs[:, k] / m.rad_per_tick)
    return ServoTrajectory(new_t, tuple(s.id for s in specs), ticks, tuple(s.joint for s in specs)), scaling
