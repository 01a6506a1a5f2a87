"""Linear-quadratic regulators, continuous and discrete (at the wingbeat rate)."""

from __future__ import annotations

from dataclasses import dataclass

import control
import numpy as np

from ..errors import NotStabilizableError
from ..plant import Plant
from .base import Controller, bryson_weights, design_matrices, is_stable
from .spec import ControllerSpec


@dataclass(frozen=True)
class LQRResult:
    """K (gain), S (Riccati solution), closed-loop eigenvalues, the weights and the design model."""

    K: np.ndarray
    S: np.ndarray
    eigenvalues: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    A: np.ndarray
    B: np.ndarray
    dt: float | None

    @property
    def stable(self) -> bool:
        return is_stable(self.eigenvalues, self.dt is not None)

    def riccati_residual(self) -> float:
        """‖residual‖ / ‖S‖ of the (continuous or discrete) algebraic Riccati equation."""
        A, B, Q, R, S = self.A, self.B, self.Q, self.R, self.S
        if self.dt is None:
            res = A.T @ S + S @ A - S @ B @ np.linalg.solve(R, B.T @ S) + Q
        else:
            G = R + B.T @ S @ B
            res = A.T @ S @ A - S - A.T @ S @ B @ np.linalg.solve(G, B.T @ S @ A) + Q
        return float(np.linalg.norm(res) / np.linalg.norm(S))


def lqr_gain(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, dt: float | None) -> LQRResult:
    """LQR by python-control (``lqr`` or ``dlqr``); stability is checked, never assumed."""
    try:
        if dt is None:
            K, S, E = control.lqr(A, B, Q, R)
        else:
            K, S, E = control.dlqr(A, B, Q, R)
    except Exception as exc:  # python-control / slycot / scipy raise various types
        raise NotStabilizableError(f"LQR synthesis failed: {exc}") from None
    result = LQRResult(np.asarray(K), np.asarray(S), np.asarray(E), Q, R, A, B, dt)
    cl = np.linalg.eigvals(A - B @ result.K)
    result = LQRResult(result.K, result.S, cl, Q, R, A, B, dt)
    if not result.stable:
        raise NotStabilizableError(f"LQR closed loop is not stable: eigenvalues {np.round(cl, 4).tolist()}")
    return result


def design_lqr(plant: Plant, spec: ControllerSpec) -> Controller:
    """An LQR controller from Bryson weights of the spec, on the continuous or discrete plant."""
    plant.require_stabilizable()
    A, B, dt = design_matrices(plant, spec)
    Q, R = bryson_weights(plant, spec)
    result = lqr_gain(A, B, Q, R, dt)
    return Controller(name=spec.name, kind="lqr", plant=plant, spec=spec, dt=dt, K=result.K,
                      closed_loop_eigenvalues=result.eigenvalues, integral=spec.integral_action,
                      info={"riccati_residual": result.riccati_residual()})
