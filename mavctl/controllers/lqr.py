"""Linear-quadratic regulators, continuous and discrete (at the wingbeat rate)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import control
import numpy as np

from ..errors import NotStabilizableError
from ..plant import Plant
from .base import Controller, Design, bryson_weights, design_matrices, is_stable
from .spec import ControllerSpec

#: What the linear-algebra synthesis routines (python-control, slycot, scipy) raise when the
#: problem has no solution: dimension and value errors, slycot's parameter (ValueError) and
#: arithmetic (ArithmeticError) errors, numpy's LinAlgError (a ValueError).
SYNTHESIS_ERRORS: tuple[type[Exception], ...] = (ValueError, ArithmeticError, np.linalg.LinAlgError)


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


def lqr_gain(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, dt: float | None,
             state_scale: np.ndarray | None = None, input_scale: np.ndarray | None = None) -> LQRResult:
    """LQR by python-control (``lqr`` or ``dlqr``); stability is checked, never assumed.

    The Riccati equation is solved in scaled coordinates x̃ = x / state_scale,
    ũ = u / input_scale (default: the Bryson scales 1/√Q_ii, 1/√R_jj), where the
    problem is well conditioned even when SI entries span twenty orders of magnitude
    (an insect's inertia is ~1e-13 kg·m²); K and S are returned in SI.
    """
    sx = 1.0 / np.sqrt(np.diag(Q)) if state_scale is None else np.asarray(state_scale, float)
    su = 1.0 / np.sqrt(np.diag(R)) if input_scale is None else np.asarray(input_scale, float)
    As = A * sx[None, :] / sx[:, None]
    Bs = B * su[None, :] / sx[:, None]
    Qs = Q * sx[:, None] * sx[None, :]
    Rs = R * su[:, None] * su[None, :]
    try:
        if dt is None:
            Ks, Ss, _E = control.lqr(As, Bs, Qs, Rs)
        else:
            Ks, Ss, _E = control.dlqr(As, Bs, Qs, Rs)
    except SYNTHESIS_ERRORS as exc:
        raise NotStabilizableError(f"LQR synthesis failed: {exc}") from None
    K = su[:, None] * np.asarray(Ks) / sx[None, :]
    S = np.asarray(Ss) / sx[:, None] / sx[None, :]
    result = LQRResult(K, S, np.zeros(0), Q, R, A, B, dt)
    cl = np.linalg.eigvals(A - B @ result.K)
    result = LQRResult(result.K, result.S, cl, Q, R, A, B, dt)
    if not result.stable:
        raise NotStabilizableError(f"LQR closed loop is not stable: eigenvalues {np.round(cl, 4).tolist()}")
    return result


@dataclass(frozen=True, eq=False)
class LQRDesign(Design):
    """An LQR design: the :class:`~.base.Design` fields and the Riccati residual (‖res‖ / ‖S‖ [-])."""

    riccati_residual: float

    def extras(self) -> dict[str, Any]:
        return {"riccati_residual": self.riccati_residual}


def design_lqr(plant: Plant, spec: ControllerSpec) -> Controller:
    """An LQR controller from Bryson weights of the spec, on the continuous or discrete plant (with
    ``actuator_states``: on the plant augmented with the vehicle's actuators, :mod:`.actuator_aware`)."""
    plant.require_stabilizable()
    if spec.actuator_states:
        from .actuator_aware import design_lqr_with_actuators

        return design_lqr_with_actuators(plant, spec)
    A, B, dt = design_matrices(plant, spec)
    Q, R = bryson_weights(plant, spec)
    result = lqr_gain(A, B, Q, R, dt)
    return Controller(LQRDesign(name=spec.name, kind="lqr", plant=plant, spec=spec, dt=dt, K=result.K,
                                closed_loop_eigenvalues=result.eigenvalues, integral=spec.integral_action,
                                riccati_residual=result.riccati_residual()))
