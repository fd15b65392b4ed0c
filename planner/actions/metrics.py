"""How humanlike a motion is, from its joint trajectory alone (DESIGN.md section 9).

* precision: end-effector distance to the goal at the stroke (mm);
* example distance: per frame, the smallest joint-space distance (rad, acting arm) to any
  example frame at a similar normalised time; mean and max;
* smoothness: log dimensionless jerk (LDLJ) of the end-effector path, and SPARC of its speed;
* velocity profile: correlation of the end-effector speed profile with that of the
  example most similar in duration, after time normalisation;
* approach: the angle between the hand's direction of travel over its last
  :data:`APPROACH_PATH_M` before the stroke and the direction the target asks for (a press
  into its surface).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model.robot import Robot
from .action_db import ActionDatabase

__all__ = ["APPROACH_PATH_M", "MotionQuality", "approach_error_deg", "motion_quality", "ldlj", "sparc",
           "example_distance"]

APPROACH_PATH_M = 0.02  # the stretch of the hand's path before the stroke whose direction is its approach

_TIME_WINDOW = 0.05  # "similar normalised time": within 5 % of the motion
_PROFILE_SAMPLES = 50


@dataclass(frozen=True)
class MotionQuality:
    precision_mm: float
    example_distance_mean: float
    example_distance_max: float
    ldlj: float
    sparc: float
    velocity_profile_corr: float


def ldlj(path_m: np.ndarray, dt_s: float) -> float:
    """Log dimensionless jerk of a path (N, 3) sampled every dt_s (higher is smoother)."""
    if len(path_m) < 5:
        return float("nan")
    v = np.gradient(path_m, dt_s, axis=0)
    jerk = np.gradient(np.gradient(v, dt_s, axis=0), dt_s, axis=0)
    duration = dt_s * (len(path_m) - 1)
    peak = float(np.linalg.norm(v, axis=1).max())
    if peak <= 0:
        return float("nan")
    dj = duration**3 / peak**2 * float(np.sum(np.sum(jerk**2, axis=1)) * dt_s)
    return float(-np.log(max(dj, 1e-300)))


def approach_error_deg(hand_path_m: np.ndarray, direction: np.ndarray, path_m: float = APPROACH_PATH_M) -> float:
    """Degrees between ``direction`` and the hand's travel over the last ``path_m`` of ``hand_path_m`` (N, 3), the
    path up to the stroke (its last row); nan when the hand moves less than that."""
    p = np.asarray(hand_path_m, dtype=float)
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])
    if len(p) < 2 or s[-1] < path_m:
        return float("nan")
    k = int(np.searchsorted(s, s[-1] - path_m, side="right")) - 1
    travel = p[-1] - p[max(k, 0)]
    d = np.asarray(direction, dtype=float)
    c = float(travel @ d / (np.linalg.norm(travel) * np.linalg.norm(d)))
    return float(np.degrees(np.arccos(min(max(c, -1.0), 1.0))))


def sparc(speed: np.ndarray, dt_s: float, cutoff_hz: float = 10.0, pad_to: int = 4096) -> float:
    """Spectral arc length of a speed profile (closer to 0 is smoother)."""
    if len(speed) < 3 or speed.max() <= 0:
        return float("nan")
    spectrum = np.abs(np.fft.rfft(speed, n=max(pad_to, len(speed))))
    freq = np.fft.rfftfreq(max(pad_to, len(speed)), dt_s)
    keep = freq <= cutoff_hz
    mag = spectrum[keep] / spectrum[0]
    f = freq[keep] / cutoff_hz
    return float(-np.sum(np.sqrt(np.diff(f) ** 2 + np.diff(mag) ** 2)))


def example_distance(q_arm: np.ndarray, examples_arm: np.ndarray) -> np.ndarray:
    """Per frame of q_arm (N, m), the nearest example frame (E, T, m) within the normalised-time window."""
    n, T = len(q_arm), examples_arm.shape[1]
    tau = np.linspace(0.0, 1.0, n)
    ex_tau = np.linspace(0.0, 1.0, T)
    out = np.empty(n)
    for i in range(n):
        window = np.abs(ex_tau - tau[i]) <= _TIME_WINDOW
        d = np.linalg.norm(examples_arm[:, window] - q_arm[i], axis=2)
        out[i] = d.min()
    return out


def _profile(speed: np.ndarray) -> np.ndarray:
    return np.interp(np.linspace(0, 1, _PROFILE_SAMPLES), np.linspace(0, 1, len(speed)), speed)


def motion_quality(robot: Robot, db: ActionDatabase, q_reach: np.ndarray, dt_s: float, hand_goal: np.ndarray,
                   duration_s: float | None = None) -> MotionQuality:
    """Metrics of a reach (t_a to t_g) in robot joint space, against the database it came from (or competes with)."""
    arm = robot.arm(db.arm)
    idx = list(arm.q_indices)
    path = robot.tree.fk_batch(q_reach)[:, arm.end_effector_link, :3, 3]
    precision = float(np.linalg.norm(path[-1] - hand_goal) * 1e3)
    examples = db.motions[:, : db.stroke_frame + 1][:, :, idx]
    dist = example_distance(q_reach[:, idx], examples)
    speed = np.linalg.norm(np.diff(path, axis=0), axis=1) / dt_s
    duration = duration_s if duration_s is not None else dt_s * (len(q_reach) - 1)
    ref = int(np.argmin(np.abs(db.durations_s - duration / max(db.stroke_frame / (db.n_frames - 1), 1e-9))))
    ref_path = robot.tree.fk_batch(db.motions[ref, : db.stroke_frame + 1])[:, arm.end_effector_link, :3, 3]
    ref_speed = np.linalg.norm(np.diff(ref_path, axis=0), axis=1)
    a, b = _profile(speed), _profile(ref_speed)
    corr = float(np.corrcoef(a, b)[0, 1]) if a.std() > 0 and b.std() > 0 else 0.0
    return MotionQuality(precision, float(dist.mean()), float(dist.max()), ldlj(path, dt_s), sparc(speed, dt_s), corr)
