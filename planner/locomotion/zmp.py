"""ZMP preview control on the cart-table model (Kajita et al., ICRA 2003).

The centre of mass at constant height z_c is a cart on a table: its jerk is the input,
the zero-moment point p = c - z_c / g * c'' the output. An optimal tracking controller
with preview of the future reference (about 1.6 s) gives a CoM trajectory whose ZMP
follows the reference from the footsteps.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import solve_discrete_are

__all__ = ["PreviewController", "GRAVITY_M_S2", "DEFAULT_PREVIEW_S"]

GRAVITY_M_S2 = 9.81
DEFAULT_PREVIEW_S = 1.6


@dataclass(frozen=True)
class PreviewController:
    dt_s: float
    com_height_m: float
    preview_steps: int
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    gain_integral: float
    gain_state: np.ndarray  # (3,)
    gain_preview: np.ndarray  # (preview_steps,)

    @classmethod
    def design(cls, dt_s: float, com_height_m: float, preview_s: float = DEFAULT_PREVIEW_S,
               q_error: float = 1.0, r_input: float = 1e-6) -> PreviewController:
        dt = dt_s
        A = np.array([[1.0, dt, dt * dt / 2], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])
        B = np.array([[dt ** 3 / 6], [dt * dt / 2], [dt]])
        C = np.array([[1.0, 0.0, -com_height_m / GRAVITY_M_S2]])
        # augmented with the integral of the ZMP error
        At = np.block([[np.eye(1), C @ A], [np.zeros((3, 1)), A]])
        Bt = np.vstack([C @ B, B])
        It = np.array([[1.0], [0.0], [0.0], [0.0]])
        Q = np.zeros((4, 4))
        Q[0, 0] = q_error
        R = np.array([[r_input]])
        P = solve_discrete_are(At, Bt, Q, R)
        S = R + Bt.T @ P @ Bt
        K = np.linalg.solve(S, Bt.T @ P @ At)  # (1, 4)
        n = max(int(round(preview_s / dt)), 1)
        Ac = At - Bt @ K
        X = -Ac.T @ P @ It
        gains = np.empty(n)
        gains[0] = -K[0, 0]
        for j in range(1, n):
            gains[j] = float(np.linalg.solve(S, Bt.T @ X)[0, 0])
            X = Ac.T @ X
        return cls(dt, com_height_m, n, A, B, C, float(K[0, 0]), K[0, 1:].copy(), gains)

    def track(self, zmp_ref: np.ndarray, x0: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """CoM positions and model ZMP (N, D) for a reference (N, D) (each axis separately); the reference is held
        at its last value beyond its end for the preview."""
        ref = np.asarray(zmp_ref, dtype=float)
        N, D = ref.shape
        padded = np.concatenate([ref, np.repeat(ref[-1:], self.preview_steps, axis=0)])
        com = np.empty((N, D))
        zmp = np.empty((N, D))
        for d in range(D):
            x = np.array([ref[0, d], 0.0, 0.0]) if x0 is None else np.asarray(x0[:, d], dtype=float).copy()
            err_sum = 0.0
            for k in range(N):
                p = float(self.C[0] @ x)
                err_sum += p - ref[k, d]
                preview = float(self.gain_preview @ padded[k + 1:k + 1 + self.preview_steps, d])
                u = -self.gain_integral * err_sum - float(self.gain_state @ x) - preview
                com[k, d] = x[0]
                zmp[k, d] = p
                x = self.A @ x + self.B[:, 0] * u
        return com, zmp
