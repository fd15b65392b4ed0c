"""Inverse blending (Huang and Kallmann 2010, as used by the paper): weights that reach a target.

Start from the examples at the k stroke spots nearest the target (ActionDatabase.nearest), with weights
from inverse distances; then minimise the end effector's distance to the target at the
stroke over the simplex (w >= 0, sum w = 1), parametrised as w = x^2 / |x|^2 so that
Levenberg-Marquardt runs unconstrained. It stops when the residual is below the
tolerance (success) or can no longer be reduced (failure, with the reason).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from ..model.kinematics import _fk_into, point_jacobian_into
from ..model.robot import Robot
from .action_db import ActionDatabase

__all__ = ["InverseBlendResult", "inverse_blend", "DEFAULT_K", "DEFAULT_TOLERANCE_M"]

# stroke spots: with 10, inverse blending missed 66 of 1,500 targets drawn as the planner bench draws them (3 with 16)
DEFAULT_K = 16
DEFAULT_TOLERANCE_M = 0.001
_MAX_ITERATIONS = 40
# Levenberg-Marquardt on x with w = x^2 / |x|^2 (the simplex without inequality constraints)
_LINE_SEARCH_STEPS = 12
_LM_INITIAL = 1e-3
_LM_INCREASE = 8.0
_LM_DECREASE = 0.3
_LM_MIN = 1e-6
_EPS_DISTANCE_M = 1e-6
REASON_OK = ""
REASON_OUT_OF_REACH = "out of reach"
REASON_LOCAL_MINIMUM = "stuck in a local minimum"


@dataclass(frozen=True)
class InverseBlendResult:
    """Weights over the whole database (E,), the residual (m), and a reason when it failed."""

    weights: np.ndarray
    residual_m: float
    success: bool
    reason: str
    iterations: int
    used: np.ndarray  # indices of the examples blended (those at the k nearest stroke spots)
    reached_m: np.ndarray  # end effector at the stroke for the weights


_IDENTITY = np.eye(4)  # the root frame (read by the compiled forward kinematics, never written)


@njit(cache=True)
def _solve(Qg, target, w, max_iter, tol, base, parent, jtype, qidx, origin, axis, n_links, eef):  # pragma: no cover
    k = Qg.shape[0]
    nq = Qg.shape[1]
    poses = np.empty((n_links, 4, 4))
    J = np.zeros((3, nq))
    x = np.sqrt(w)
    q = w @ Qg
    _fk_into(q, base, parent, jtype, qidx, origin, axis, poses)
    r = target - poses[eef, :3, 3]
    res = np.sqrt(np.sum(r * r))
    lam = _LM_INITIAL
    it = 0
    D = np.zeros((k, k))
    while it < max_iter:
        if res < tol:
            break
        it += 1
        point_jacobian_into(poses, eef, parent, jtype, qidx, axis, J)
        Jw = J @ Qg.T
        S = np.sum(x * x)
        for i in range(k):
            for j in range(k):
                D[i, j] = -2.0 * x[i] * x[i] * x[j] / (S * S)
            D[i, i] += 2.0 * x[i] / S
        Jx = Jw @ D
        H = Jx.T @ Jx
        g = Jx.T @ r
        improved = False
        mean_diag = 0.0
        for i in range(k):
            mean_diag += H[i, i] / k
        for _ in range(_LINE_SEARCH_STEPS):
            A = H.copy()
            for i in range(k):
                A[i, i] += lam * (mean_diag + 1e-15)
            dx = np.linalg.solve(A, g)
            xn = x + dx
            wn = xn * xn
            wn /= np.sum(wn)
            qn = wn @ Qg
            _fk_into(qn, base, parent, jtype, qidx, origin, axis, poses)
            rn = target - poses[eef, :3, 3]
            resn = np.sqrt(np.sum(rn * rn))
            if resn < res:
                x = xn / np.sqrt(np.sum(xn * xn))
                w = wn
                r = rn
                res = resn
                lam = max(lam * _LM_DECREASE, _LM_MIN)
                improved = True
                break
            lam *= _LM_INCREASE
        if not improved:
            _fk_into(w @ Qg, base, parent, jtype, qidx, origin, axis, poses)
            break
    return w, res, it, target - r  # (r: the residual at w, so the last term is where the hand is)


def inverse_blend(db: ActionDatabase, robot: Robot, target_in_root_m: np.ndarray, k: int = DEFAULT_K,
                  tolerance_m: float = DEFAULT_TOLERANCE_M, max_iterations: int = _MAX_ITERATIONS) -> InverseBlendResult:
    """Weights that put the end effector on ``target_in_root_m`` at the stroke (robot root frame)."""
    target = np.ascontiguousarray(target_in_root_m, dtype=np.float64)
    used = db.nearest(target, k)
    d = np.linalg.norm(db.reached_m[used] - target, axis=1)
    w0 = 1.0 / (d + _EPS_DISTANCE_M)
    w0 /= w0.sum()
    tree = robot.tree
    eef = robot.arm(db.arm).end_effector_link
    Qg = np.ascontiguousarray(db.stroke_postures[used])
    w, res, it, reached = _solve(Qg, target, w0, max_iterations, tolerance_m, _IDENTITY, tree.parent_link,
                                 tree.joint_type, tree.q_index, tree.origin, tree.axis, tree.n_links, eef)
    weights = np.zeros(db.n_examples)
    weights[used] = w
    success = bool(res <= tolerance_m)
    reason = REASON_OK
    if not success:
        shoulder = tree.fk(robot.home())[robot.shoulder_centre_link(db.arm), :3, 3]
        reach = np.linalg.norm(db.reached_m - shoulder, axis=1).max()
        outside = np.linalg.norm(target - shoulder) > reach + tolerance_m
        reason = REASON_OUT_OF_REACH if outside or res > 0.5 * d.min() else REASON_LOCAL_MINIMUM
    return InverseBlendResult(weights, float(res), success, reason, int(it), used, reached)
