"""Footsteps: stance-foot placements along a walk's root path, within the robot's step limits.

The root path comes from the motion-graph walk (human clips scaled to the robot's legs).
Steps alternate sides along it; each advances the stance by at most the step length and
turns by at most the turn limit (as many steps as the path needs), with the feet a
constant width apart; the walk starts and ends with both feet side by side. The path's
heading is first rounded over about a step's length (:func:`rounded_heading`): the
motion graph's transitions turn the root within a frame or two, and a corner laid step
by step would take several short steps on the spot (stutter steps).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import gaussian_filter1d

from ..model.robot import StepLimits

__all__ = ["Footstep", "footsteps_along", "rounded_heading", "step_limit_violations", "relative_step",
           "within_step_limits"]

# the heading is rounded with a Gaussian over the arc length of this many step lengths (its standard deviation)
ROUNDING_STEPS = 1.0
# a step going sideways stays this share of the width range inside it; the advance is found by bisection, and is at
# least this share of a step length (the limits then clamp the foot)
WIDTH_MARGIN, WIDTH_BISECTIONS, MIN_ADVANCE_SHARE = 0.05, 12, 0.05


@dataclass(frozen=True)
class Footstep:
    """Where and when a foot lands: its sole centre on the floor, its heading, the time it is down."""

    side: str  # "left" or "right"
    x_m: float
    y_m: float
    yaw_rad: float
    t_s: float

    @property
    def xy(self) -> np.ndarray:
        return np.array([self.x_m, self.y_m])


def relative_step(prev: Footstep, step: Footstep) -> tuple[float, float, float]:
    """``step`` in the frame of the previous (other) foot: forward, sideways (away from prev), turn."""
    c, s = math.cos(prev.yaw_rad), math.sin(prev.yaw_rad)
    dx, dy = step.x_m - prev.x_m, step.y_m - prev.y_m
    forward = c * dx + s * dy
    lateral = -s * dx + c * dy
    away = lateral if step.side == "left" else -lateral
    turn = (step.yaw_rad - prev.yaw_rad + math.pi) % (2 * math.pi) - math.pi
    return forward, away, turn


def step_limit_violations(steps: list[Footstep], limits: StepLimits, tol: float = 1e-9) -> list[str]:
    """One line per step that breaks a limit (empty when all are within)."""
    out = []
    for k in range(1, len(steps)):
        prev, step = steps[k - 1], steps[k]
        if prev.side == step.side:
            out.append(f"step {k}: two {step.side} steps in a row")
            continue
        fwd, away, turn = relative_step(prev, step)
        if abs(fwd) > limits.max_length_m + tol:
            out.append(f"step {k}: length {fwd:.3f} m > {limits.max_length_m} m")
        if not limits.min_width_m - tol <= away <= limits.max_width_m + tol:
            out.append(f"step {k}: width {away:.3f} m outside [{limits.min_width_m}, {limits.max_width_m}] m")
        if abs(turn) > limits.max_turn_rad + tol:
            out.append(f"step {k}: turn {turn:.3f} rad > {limits.max_turn_rad} rad")
    return out


def _arc_length(xy: np.ndarray) -> np.ndarray:
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=1))])


def rounded_heading(s_m: np.ndarray, yaw_rad: np.ndarray, sigma_m: float) -> np.ndarray:
    """``yaw_rad`` (unwrapped, at ``s_m``: increasing distances along the path) smoothed by a Gaussian of
    ``sigma_m`` over those distances, its first and last values kept: the correction that keeps them fades out
    within 3 sigma of either end."""
    total = float(s_m[-1])
    if sigma_m <= 0.0 or total <= 1e-9 or len(s_m) < 3:
        return yaw_rad.copy()
    grid = np.linspace(0.0, total, max(int(math.ceil(total / (0.1 * sigma_m))), 2) + 1)
    smooth = gaussian_filter1d(np.interp(grid, s_m, yaw_rad), sigma_m / (grid[1] - grid[0]), mode="nearest",
                               truncate=3.0)
    out = np.interp(s_m, grid, smooth)
    fade = 3.0 * sigma_m
    w0 = np.clip(1.0 - s_m / fade, 0.0, 1.0)
    w1 = np.clip(1.0 - (total - s_m) / fade, 0.0, 1.0)
    out += w0 * (yaw_rad[0] - out[0]) + w1 * (yaw_rad[-1] - out[-1])
    out[0], out[-1] = yaw_rad[0], yaw_rad[-1]
    return out


def footsteps_along(root_path: np.ndarray, limits: StepLimits, t0_s: float = 0.0,
                    first_side: str = "right") -> list[Footstep]:
    """Footsteps following ``root_path`` rows (t, x, y, yaw) from its first pose to its last.

    Each step moves the swing foot to the path point reached after at most ``max_length_m``
    of arc length (less where the heading turns faster than ``max_turn_rad`` per step, and
    shorter while turning, in proportion to the turn, down to half the step length at the
    turn limit, so the feet stay inside the width limits; and, going sideways, no further than the
    width limits let the foot step out or close in), offset sideways by half the stance width; a
    step takes ``period_s``. The heading is rounded first (:func:`rounded_heading`, over
    ``ROUNDING_STEPS`` step lengths); the first and the last pose are kept.
    """
    xy = root_path[:, 1:3]
    s = _arc_length(xy)
    width = 0.5 * (limits.min_width_m + limits.max_width_m)
    half = 0.5 * width
    raw_yaw = np.unwrap(root_path[:, 3])
    # rounded over the way the feet go: a turn on the spot moves them by half the width per radian
    feet_way = s + half * np.concatenate([[0.0], np.cumsum(np.abs(np.diff(raw_yaw)))])
    yaw = rounded_heading(feet_way, raw_yaw, ROUNDING_STEPS * limits.max_length_m)
    # margin inside the limits: the relative step is measured from the previous foot, which sits half a width aside
    max_len = 0.97 * limits.max_length_m
    max_turn = 0.9 * limits.max_turn_rad

    def foot_at(side: str, i_s: float) -> tuple[float, float, float]:
        x = float(np.interp(i_s, s, xy[:, 0]))
        y = float(np.interp(i_s, s, xy[:, 1]))
        h = float(np.interp(i_s, s, yaw))
        sign = 1.0 if side == "left" else -1.0
        return x - sign * half * math.sin(h), y + sign * half * math.cos(h), h

    lo_width = limits.min_width_m + WIDTH_MARGIN * (limits.max_width_m - limits.min_width_m)
    hi_width = limits.max_width_m - WIDTH_MARGIN * (limits.max_width_m - limits.min_width_m)

    def width_ok(prev: Footstep, side: str, i_s: float) -> bool:
        away = relative_step(prev, Footstep(side, *foot_at(side, i_s), 0.0))[1]
        return lo_width <= away <= hi_width

    other = {"left": "right", "right": "left"}
    t = t0_s
    steps = [Footstep(other[first_side], *foot_at(other[first_side], 0.0), t),
             Footstep(first_side, *foot_at(first_side, 0.0), t)]
    pos = 0.0
    side = other[first_side]
    total = float(s[-1])
    while True:
        # advance along the path: limited by length, and by the heading change per step
        nxt = min(pos + max_len, total)
        h0 = float(np.interp(pos, s, yaw))
        while nxt > pos + 1e-4 and abs(float(np.interp(nxt, s, yaw)) - h0) > max_turn:
            nxt = pos + 0.5 * (nxt - pos)
        # turning: shorter steps keep the inner foot clear, the sharper the turn the shorter (half at the turn limit)
        turn = abs(float(np.interp(nxt, s, yaw)) - h0)
        nxt = min(nxt, pos + max_len * (1.0 - 0.5 * min(turn / max_turn, 1.0)))
        # going sideways (a side-step): no further than the stance width's slack lets the foot go out or in
        if not width_ok(steps[-1], side, nxt):
            lo, hi = pos, nxt
            for _ in range(WIDTH_BISECTIONS):
                mid = 0.5 * (lo + hi)
                lo, hi = (mid, hi) if width_ok(steps[-1], side, mid) else (lo, mid)
            nxt = max(lo, pos + MIN_ADVANCE_SHARE * max_len)  # (always some progress; the limits clamp the rest)
        t += limits.period_s
        steps.append(within_step_limits(steps[-1], Footstep(side, *foot_at(side, nxt), t), limits))
        pos = nxt
        side = other[side]
        if pos >= total - 1e-6:
            break
    # the trailing foot comes alongside
    t += limits.period_s
    steps.append(within_step_limits(steps[-1], Footstep(side, *foot_at(side, total), t), limits))
    return steps


def within_step_limits(prev: Footstep, step: Footstep, limits: StepLimits) -> Footstep:
    """``step`` moved, in the previous foot's frame, to the nearest placement the limits allow."""
    fwd, away, turn = relative_step(prev, step)
    fwd = min(max(fwd, -limits.max_length_m), limits.max_length_m)
    away = min(max(away, limits.min_width_m), limits.max_width_m)
    turn = min(max(turn, -limits.max_turn_rad), limits.max_turn_rad)
    lateral = away if step.side == "left" else -away
    c, s = math.cos(prev.yaw_rad), math.sin(prev.yaw_rad)
    return Footstep(step.side, prev.x_m + c * fwd - s * lateral, prev.y_m + s * fwd + c * lateral,
                    prev.yaw_rad + turn, step.t_s)
