"""The controller interface shared by every synthesis method, and what they share.

A controller maps the state perturbation from trim (12 states, conventions §5) and an
optional reference state to the input perturbations (the plant's inputs), once per
sample.  Internal state — integrators, warm starts, the previous input — lives in the
controller: :meth:`Controller.reset` clears it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..plant import Plant
from ..signals import STATES
from .spec import ControllerSpec

#: States whose error is integrated with integral action.
INTEGRATED: tuple[str, ...] = ("x", "y", "z")
_INTEGRATED_INDEX = np.array([STATES.index(s) for s in INTEGRATED])
_IX, _IY, _IPSI = STATES.index("x"), STATES.index("y"), STATES.index("psi_b")


def bryson_weights(plant: Plant, spec: ControllerSpec, integral: bool | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Diagonal Q and R by Bryson's rule from the spec's allowed excursions (scaled by the vehicle).

    Q_ii = 1 / (largest allowed x_i)², R_jj = 1 / (largest allowed u_j)².  With integral
    action, Q gains three entries for the integrated x, y, z errors.
    """
    w = spec.weights
    v = plant.vehicle
    U, n, R = v.mean_flapping_speed, plant.flap_frequency, v.wing_length
    xmax = {"u": w["velocity"] * U, "v": w["velocity"] * U, "w": w["velocity"] * U,
            "p": w["rate"] * n, "q": w["rate"] * n, "r": w["rate"] * n,
            "phi_b": w["attitude"], "theta_b": w["attitude"], "psi_b": w["heading"],
            "x": w["position"] * R, "y": w["position"] * R, "z": w["position"] * R}
    q = [1.0 / xmax[s] ** 2 for s in STATES]
    if spec.integral_action if integral is None else integral:
        q += [1.0 / (w["position_integral"] * R / n) ** 2] * len(INTEGRATED)
    half_range = 0.5 * (plant.limits.upper - plant.limits.lower)
    r = 1.0 / (w["input"] * half_range) ** 2
    return np.diag(q), np.diag(r)


def design_matrices(plant: Plant, spec: ControllerSpec, integral: bool | None = None
                    ) -> tuple[np.ndarray, np.ndarray, float | None]:
    """(A, B, dt) of the design model: continuous or ZOH-discrete, with integrators if asked.

    Integrators: ξ̇ = (x, y, z) − reference (continuous), ξ⁺ = ξ + dt·((x, y, z) − reference).
    """
    integral = spec.integral_action if integral is None else integral
    if spec.discrete:
        dt = spec.sample_wingbeats * plant.dt
        sysd = plant.discrete(dt=dt)
        A, B = np.asarray(sysd.A), np.asarray(sysd.B)
    else:
        dt = None
        A, B = plant.A, plant.B
    if integral:
        A, B = augment_with_integrators(A, B, dt)
    return A, B, dt


def augment_with_integrators(A: np.ndarray, B: np.ndarray, dt: float | None) -> tuple[np.ndarray, np.ndarray]:
    """Append the x, y, z error integrators: ξ̇ = (x, y, z) (continuous), ξ⁺ = ξ + dt·(x, y, z) (discrete)."""
    n, m = B.shape
    k = len(INTEGRATED)
    C = np.zeros((k, n))
    for i, s in enumerate(INTEGRATED):
        C[i, STATES.index(s)] = 1.0
    if dt is None:
        A = np.block([[A, np.zeros((n, k))], [C, np.zeros((k, k))]])
    else:
        A = np.block([[A, np.zeros((n, k))], [dt * C, np.eye(k)]])
    return A, np.vstack([B, np.zeros((k, m))])


def is_stable(eigenvalues: np.ndarray, discrete: bool, margin: float = 1e-9) -> bool:
    ev = np.asarray(eigenvalues)
    return bool(np.all(np.abs(ev) < 1 - margin)) if discrete else bool(np.all(ev.real < -margin))


def design_state_names(integral: bool) -> list[str]:
    return list(STATES) + ([f"integral_{s}" for s in INTEGRATED] if integral else [])


@dataclass
class Controller:
    """Base class: a state-feedback law u = −K (x̃ − x̃_ref) with optional integrators.

    Attributes
    ----------
    name : str — the spec's name
    kind : str — lqr, pole_placement, mpc or nmpc
    plant : Plant — the design plant
    spec : ControllerSpec
    dt : float | None — sample time of the design (None: continuous design)
    K : (m, n) array — the linear law (for MPC: the gain of the unconstrained law)
    closed_loop_eigenvalues : array — in the s-plane (continuous) or z-plane (discrete)
    integral : bool — integral action on x, y, z
    """

    name: str
    kind: str
    plant: Plant
    spec: ControllerSpec
    dt: float | None
    K: np.ndarray
    closed_loop_eigenvalues: np.ndarray
    integral: bool
    info: dict[str, Any] = field(default_factory=dict)
    _xi: np.ndarray = field(default=None, repr=False)

    def __post_init__(self):
        self.reset()

    @property
    def inputs(self) -> tuple[str, ...]:
        return self.plant.inputs

    @property
    def states(self) -> list[str]:
        return design_state_names(self.integral)

    @property
    def stable(self) -> bool:
        return is_stable(self.closed_loop_eigenvalues, self.dt is not None)

    @property
    def sample_time(self) -> float:
        """How often the controller runs in a sampled loop [s]: its dt, or one wingbeat."""
        return self.dt if self.dt is not None else self.plant.dt

    def reset(self) -> None:
        """Clear internal state (integrators, warm starts, previous input)."""
        self._xi = np.zeros(len(INTEGRATED))

    def _augmented_error(self, x: np.ndarray, reference: np.ndarray | None) -> np.ndarray:
        """State error for the linear law: the horizontal position error is turned into the
        heading frame (Rz(−ψ_b)) and the heading error wrapped to (−π, π], so the law —
        linearised about ψ_b = 0 — means the same at any heading."""
        x = np.asarray(x, dtype=float)
        if x.shape != (len(STATES),):
            raise ValueError(f"state must have {len(STATES)} entries ({' '.join(STATES)}), got shape {x.shape}")
        e = x - (np.zeros(len(STATES)) if reference is None else np.asarray(reference, dtype=float))
        e[_IPSI] = (e[_IPSI] + np.pi) % (2 * np.pi) - np.pi
        c, s = np.cos(x[_IPSI]), np.sin(x[_IPSI])
        e[_IX], e[_IY] = c * e[_IX] + s * e[_IY], -s * e[_IX] + c * e[_IY]
        return np.concatenate([e, self._xi]) if self.integral else e

    def _advance_integrators(self, e: np.ndarray, u: np.ndarray | None = None) -> None:
        """Integrate the position error — unless ``u`` is outside the actuator range
        (conditional integration: the integrators do not wind up while the inputs saturate)."""
        if not self.integral:
            return
        if u is not None:
            lim = self.plant.limits
            if np.any(u > lim.upper) or np.any(u < lim.lower):
                return
        self._xi = self._xi + self.sample_time * e[_INTEGRATED_INDEX]

    def step(self, x: np.ndarray, reference: np.ndarray | None = None) -> np.ndarray:
        """Input perturbations for state perturbation ``x`` (and reference state) [SI]."""
        e = self._augmented_error(x, reference)
        u = -self.K @ e
        self._advance_integrators(e, u)
        return u

    def to_dict(self) -> dict[str, Any]:
        ev = np.asarray(self.closed_loop_eigenvalues)
        return {
            "controller": self.name, "type": self.kind, "plant": self.plant.vehicle.name,
            "design_model": self.plant.method, "dt": self.dt, "inputs": list(self.inputs), "states": self.states,
            "K": np.asarray(self.K).tolist(),
            "closed_loop_eigenvalues": [[float(z.real), float(z.imag)] for z in ev],
            "eigenvalue_plane": "z" if self.dt is not None else "s",
            "stable": self.stable, "integral_action": self.integral, **self.info,
        }
