"""Joint trajectories (radians) to servo trajectories (ticks) within the servo map's limits.

A trajectory that would exceed a joint's velocity or acceleration limit is re-timed
(uniformly slowed down, which keeps its path and its shape); one that leaves a
joint's position limits is refused, naming the joint and the time: nothing is
clipped silently.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .errors import RetargetError
from .servo_map import ServoMap

__all__ = ["ServoTrajectory", "TimeScaling", "to_servo_trajectory", "time_scale"]

_LIMIT_SLACK_RAD = 1e-9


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
    """How much the trajectory was slowed down and which joint and limit decided it."""

    stretch: float
    velocity_ratio: float
    acceleration_ratio: float
    limiting_joint: str


def time_scale(times_s: np.ndarray, q: np.ndarray, max_velocity: np.ndarray, max_acceleration: np.ndarray,
               joint_names: Sequence[str]) -> tuple[np.ndarray, TimeScaling]:
    """New sample times so that no joint exceeds its velocity or acceleration limit."""
    t = np.asarray(times_s, dtype=float)
    if t.ndim != 1 or len(t) != q.shape[0] or len(t) < 2 or np.any(np.diff(t) <= 0):
        raise RetargetError("times must be increasing, one per sample (at least two)")
    dt = np.diff(t)
    v = np.diff(q, axis=0) / dt[:, None]
    rv = np.abs(v) / max_velocity
    ra = np.zeros_like(rv[:1])
    if len(t) > 2:
        a = np.diff(v, axis=0) / (0.5 * (dt[1:] + dt[:-1]))[:, None]
        ra = np.abs(a) / max_acceleration
    v_ratio, a_ratio = float(rv.max()), float(ra.max())
    stretch = max(1.0, v_ratio, float(np.sqrt(a_ratio)))
    which = int(np.argmax(rv.max(axis=0))) if v_ratio >= np.sqrt(a_ratio) else int(np.argmax(ra.max(axis=0)))
    new_t = t[0] + (t - t[0]) * stretch
    return new_t, TimeScaling(stretch, v_ratio, a_ratio, joint_names[which])


def to_servo_trajectory(times_s: np.ndarray, q: np.ndarray, joint_names: Sequence[str], servo_map: ServoMap,
                        ) -> tuple[ServoTrajectory, TimeScaling]:
    """Map the joints that have servos to ticks, after re-timing to the servo map's limits."""
    q = np.asarray(q, dtype=float)
    if q.ndim != 2 or q.shape[1] != len(joint_names):
        raise RetargetError(f"expected (samples, {len(joint_names)}) joint values, got {q.shape}")
    if not np.all(np.isfinite(q)):
        raise RetargetError("the trajectory holds NaN or infinite joint values")
    specs = [s for s in servo_map.servos if s.joint in joint_names]
    if not specs:
        raise RetargetError("no joint of the trajectory has a servo in the servo map")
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
    amax = np.array([s.max_acceleration_rad_s2 for s in specs])
    new_t, scaling = time_scale(np.asarray(times_s, dtype=float), qs, vmax, amax, [s.joint for s in specs])
    ticks = np.empty(qs.shape, dtype=np.int64)
    for k, s in enumerate(specs):
        m = s.model
        ticks[:, k] = np.round(m.center_tick + s.zero_offset_ticks + s.direction * qs[:, k] / m.rad_per_tick)
    return ServoTrajectory(new_t, tuple(s.id for s in specs), ticks, tuple(s.joint for s in specs)), scaling
