"""LQR on the plant augmented with the vehicle's discrete actuator states (spec ``actuator_states = true``).

Over one sample T, input j's actuator (:func:`mavctl.actuators.response`) has the state s_j (position
[, rate]) and s_j⁺ = Φ_j s_j + Γ_j c_j for the command c_j; the input applied over the sample is the
position at its end, u_j = e₀ᵀ(Φ_j s_j + Γ_j c_j) (as :class:`~mavctl.actuators.WithActuators` applies
it).  With z the stacked actuator states before the sample, u = M z + N c (an input without an
actuator: u_j = c_j), so the design model is

    [x⁺]   [A  B M] [x]   [B N]
    [z⁺] = [0   Φ ] [z] + [ Γ ] c,

with the spec's Bryson weights on x (and the integrators), none on z, and the same R on c.  The law is
c = −K [x̃; ξ] − K_z z; it propagates its own copy of z from its commands (the deadband is not
modelled).  The loop margins, the frequency responses and the export see K on the plant's states
(and integrators) only, as for any linear law: the actuator copy is not in them.  At an infinite bandwidth (Φ = 0, Γ = e₀) z does not act on x and K_z = 0: the plain LQR.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.linalg

from ..actuators import response
from ..errors import ArgumentError
from ..plant import Plant
from .base import Controller, bryson_weights, design_matrices
from .lqr import LQRDesign, lqr_gain
from .spec import ControllerSpec

__all__ = ["ActuatorAwareController", "ActuatorAwareDesign", "actuator_model", "design_lqr_with_actuators"]


def actuator_model(plant: Plant, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(Φ, Γ, M, N) of the vehicle's actuators over ``dt`` [s] (see the module docstring); z is
    empty when the vehicle has none for ``plant``'s inputs."""
    inputs = tuple(plant.inputs)
    m = len(inputs)
    dynamics = plant.vehicle.actuator_dynamics
    dynamics = None if dynamics is None else dynamics.restricted(inputs)
    blocks = [] if dynamics is None else [(inputs.index(a.input), *response(a, plant.flap_frequency, dt))
                                           for a in dynamics.actuators]
    nz = sum(len(phi) for _, phi, _ in blocks)
    Phi = scipy.linalg.block_diag(*[phi for _, phi, _ in blocks]) if blocks else np.zeros((0, 0))
    Gamma, M, N = np.zeros((nz, m)), np.zeros((m, nz)), np.eye(m)
    row = 0
    for j, phi, gamma in blocks:
        k = len(phi)
        Gamma[row:row + k, j] = gamma
        M[j, row:row + k] = phi[0]
        N[j, j] = gamma[0]
        row += k
    return Phi, Gamma, M, N


@dataclass(frozen=True, eq=False)
class ActuatorAwareDesign(LQRDesign):
    """An LQR design with actuator states: K on [x̃; ξ] as any LQR's, K_actuators (m, n_z) on the
    actuator states, their model (Φ, Γ), and the augmented closed loop's eigenvalues."""

    K_actuators: np.ndarray | None = None
    actuator_phi: np.ndarray | None = None
    actuator_gamma: np.ndarray | None = None

    def extras(self) -> dict[str, Any]:
        return {**super().extras(), "actuator_states": int(len(self.actuator_phi)),
                "K_actuators": np.asarray(self.K_actuators).tolist()}


class ActuatorAwareController(Controller):
    """The law of an :class:`ActuatorAwareDesign`: c = −K [x̃; ξ] − K_z z, z propagated from c."""

    design_type = ActuatorAwareDesign

    def reset(self) -> None:
        super().reset()
        self._z = np.zeros(len(self.design.actuator_phi))

    def step(self, x: np.ndarray, reference: np.ndarray | None = None) -> np.ndarray:
        e = self._augmented_error(x, self._filtered_reference(reference))
        c = -self.K @ e - self.design.K_actuators @ self._z
        self._advance_integrators(e, c)
        self._z = self.design.actuator_phi @ self._z + self.design.actuator_gamma @ c
        return c


def design_lqr_with_actuators(plant: Plant, spec: ControllerSpec) -> Controller:
    """The LQR of ``spec``'s weights on ``plant`` augmented with its vehicle's actuator states."""
    A, B, dt = design_matrices(plant, spec)
    if dt is None:
        raise ArgumentError(f"spec {spec.name!r}: actuator_states needs a discrete design")
    Q, R = bryson_weights(plant, spec)
    Phi, Gamma, M, N = actuator_model(plant, dt)
    n, nz = len(A), len(Phi)
    A_big = np.block([[A, B @ M], [np.zeros((nz, n)), Phi]])
    B_big = np.vstack([B @ N, Gamma])
    Q_big = scipy.linalg.block_diag(Q, np.zeros((nz, nz)))
    su = 1.0 / np.sqrt(np.diag(R))
    z_scale = np.abs(Gamma) @ su + (np.abs(Gamma).sum(axis=1) == 0)   # each state in its input's scale
    result = lqr_gain(A_big, B_big, Q_big, R, dt, state_scale=np.concatenate([1.0 / np.sqrt(np.diag(Q)), z_scale]),
                      input_scale=su)
    return ActuatorAwareController(ActuatorAwareDesign(
        name=spec.name, kind="lqr", plant=plant, spec=spec, dt=dt, K=result.K[:, :n],
        closed_loop_eigenvalues=result.eigenvalues, integral=spec.integral_action,
        riccati_residual=result.riccati_residual(), K_actuators=result.K[:, n:], actuator_phi=Phi,
        actuator_gamma=Gamma))
