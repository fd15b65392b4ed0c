"""Time parameterization of a joint path under its joints' drives: slow only where the limits need it.

A motion's samples (t, q) define a path. TOPP-RA (PyPI ``toppra``: time-optimal path
parameterization by reachability analysis, Pham & Pham 2018) computes the fastest timing of
that path under per-joint velocity and acceleration bounds; each stretch of the path then
takes the longer of its planned and its fastest time: as planned wherever the planned
timing is within the limits (the examples' velocity profile is kept), slower only where it
is not. Where the motion stands still it is held for its planned time. The bounds come from each
joint's drive at the most torque it holds along the path (:mod:`planner.model.drive`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import PlannerError
from .drive import JointDrive, acceleration_bounds, static_torques, velocity_bounds
from .robot import Robot

__all__ = ["Retiming", "retime", "path_bounds", "GRID_POINTS_PER_S", "OUTPUT_DT_S"]

GRID_POINTS_PER_S = 60  # TOPP-RA's grid along the path
OUTPUT_DT_S = 0.01


@dataclass(frozen=True)
class Retiming:
    """A re-timed motion: its samples every OUTPUT_DT_S, and how much slower than planned it became."""

    t_s: np.ndarray
    q: np.ndarray
    source_t_s: np.ndarray  # the planned time of each sample (for what else follows the path: a root pose)
    duration_ratio: float  # re-timed duration over planned (1: nothing needed slowing)
    slowest_share: float  # the lowest ds/dt along the path (1: as planned everywhere)


def path_bounds(robot: Robot, drive: JointDrive, q: np.ndarray, root_in_world: np.ndarray,
                load_share: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(velocity, acceleration) bounds per joint for a path: the drive's line and left-over torque at the most
    torque each joint holds along it (quasi-static)."""
    tau = np.abs(static_torques(robot, q, root_in_world, load_share)).max(axis=0)
    return velocity_bounds(drive, tau), acceleration_bounds(robot, drive, q[len(q) // 2], tau)


STILL_RAD = 1e-6  # samples closer than this (every joint) are a still stretch: held as planned


def _moving_runs(q: np.ndarray) -> list[tuple[int, int, bool]]:
    """(first, last, moving) sample ranges covering the motion: stretches where it moves, and where it stands
    still (TOPP-RA's constraints degenerate where the path does not move)."""
    step = np.abs(np.diff(q, axis=0)).max(axis=1) > STILL_RAD
    runs: list[tuple[int, int, bool]] = []
    k = 0
    while k < len(step):
        j = k
        while j + 1 < len(step) and step[j + 1] == step[k]:
            j += 1
        runs.append((k, j + 1, bool(step[k])))
        k = j + 1
    return runs


def _topp(t: np.ndarray, qs: np.ndarray, v_max: np.ndarray, a_max: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One moving stretch (planned times ``t``, postures ``qs``): (planned time, re-timed time) at each point of a
    grid along its arc length. TOPP-RA runs on the path parameterized by joint-space arc length (well conditioned
    wherever the motion moves), from rest to rest; each grid interval then takes the longer of its planned and its
    TOPP-RA time."""
    import toppra as ta
    import toppra.algorithm as algo
    import toppra.constraint as constraint

    sigma = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(qs, axis=0), axis=1))])
    duration = float(t[-1] - t[0])
    path = ta.SplineInterpolator(sigma, qs)
    grid = np.linspace(0.0, float(sigma[-1]), max(int(duration * GRID_POINTS_PER_S) + 1, 8))
    vlim = np.stack([-np.asarray(v_max, float), np.asarray(v_max, float)], axis=1)
    alim = np.stack([-np.asarray(a_max, float), np.asarray(a_max, float)], axis=1)
    inst = algo.TOPPRA([constraint.JointVelocityConstraint(vlim), constraint.JointAccelerationConstraint(alim)],
                       path, gridpoints=grid)
    _, sd, _ = inst.compute_parameterization(0.0, 0.0)
    if sd is None or np.any(~np.isfinite(sd)):
        raise PlannerError(f"no timing of a {duration:.2f} s motion keeps its joints within their drives' limits")
    # an interval where TOPP-RA comes to (near) rest at both ends — the spline's curvature at a path's end point,
    # an artefact of the interpolation — takes what the slowest joint's acceleration bound gives from rest over it
    ds = np.diff(grid)
    sd = np.clip(sd, 0.0, None)
    floor = np.sqrt(float(np.min(a_max)) * ds)
    dt_topp = 2.0 * ds / np.maximum(sd[1:] + sd[:-1], floor)
    t_planned = np.interp(grid, sigma, t)
    dt = np.maximum(np.diff(t_planned), dt_topp)
    return t_planned, np.concatenate([[0.0], np.cumsum(dt)])


VELOCITY_MARGIN = 1e-3  # the output stays this share under a velocity bound where the read-back is slowed


def retime(t_s: np.ndarray, q: np.ndarray, v_max: np.ndarray, a_max: np.ndarray,
           dt_s: float = OUTPUT_DT_S) -> Retiming:
    """The motion (t_s, q) (N, n_q) re-timed under ``v_max`` and ``a_max`` (n_q,), as the module describes. Still
    stretches are held for their planned time; each moving stretch between them is re-timed from rest to rest.
    Raises :class:`PlannerError` when TOPP-RA finds no feasible timing."""
    import toppra as ta

    t = np.asarray(t_s, dtype=float)
    q = np.asarray(q, dtype=float)
    keep = np.concatenate([[True], np.diff(t) > 1e-9])
    t, q = t[keep], q[keep]
    if len(t) < 2:
        return Retiming(t.copy(), q.copy(), t.copy(), 1.0, 1.0)
    ta.setup_logging("WARNING")
    # a piecewise map from planned time (source) to re-timed time (target), run by run
    src: list[np.ndarray] = [np.array([t[0]])]
    dst: list[np.ndarray] = [np.array([0.0])]
    slowest = 1.0
    for a, b, moving in _moving_runs(q):
        t_end = float(dst[-1][-1])
        if not moving or b - a < 2:
            src.append(np.array([t[b]]))
            dst.append(np.array([t_end + (t[b] - t[a])]))
            continue
        planned, t_grid = _topp(t[a:b + 1], q[a:b + 1], v_max, a_max)
        slowest = min(slowest, float(np.min(np.diff(planned) / np.maximum(np.diff(t_grid), 1e-12))))
        src.append(planned[1:])
        dst.append(t_end + t_grid[1:])
    s_map, t_map = np.concatenate(src), np.concatenate(dst)
    steps = max(int(np.ceil(t_map[-1] / dt_s - 1e-9)), 1)  # a whole number of output steps, ending on the last
    t_map = t_map * (steps * dt_s / t_map[-1])  # posture: at most one step slower
    # TOPP-RA timed a spline through the samples; read back through the samples themselves, a sharp corner (a
    # joint-space path's) could still run over a velocity bound for a step: the time map is slowed, segment by
    # segment of the samples, to the bound the straight segment between two samples sets
    grid = np.union1d(s_map, t)
    t_grid = np.interp(grid, s_map, t_map)
    slope = np.abs(np.diff(q, axis=0)) / np.maximum(np.diff(t), 1e-12)[:, None]  # dq/ds on each sample segment
    seg = np.clip(np.searchsorted(t, 0.5 * (grid[1:] + grid[:-1])) - 1, 0, len(t) - 2)
    rate = np.min(np.where(slope[seg] > 1e-12, np.maximum(v_max, 1e-12) / np.maximum(slope[seg], 1e-12), np.inf),
                  axis=1)  # the fastest ds/dt each interval allows
    dt_grid = np.maximum(np.diff(t_grid), np.diff(grid) / rate * (1.0 + VELOCITY_MARGIN))
    if np.any(dt_grid > np.diff(t_grid) + 1e-12):
        s_map, t_map = grid, np.concatenate([[0.0], np.cumsum(dt_grid)])
        steps = max(int(np.ceil(t_map[-1] / dt_s - 1e-9)), 1)
        t_map = t_map * (steps * dt_s / t_map[-1])
    t_out = np.arange(steps + 1) * dt_s
    s_out = np.interp(t_out, t_map, s_map)
    q_out = np.stack([np.interp(s_out, t, q[:, j]) for j in range(q.shape[1])], axis=1)
    return Retiming(t[0] + t_out, q_out, s_out, float(t_out[-1] / (t[-1] - t[0])), slowest)
