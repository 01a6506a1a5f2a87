"""The linearized hover dynamics: eq. (27) of the paper, as corrected in conventions §4.

The full 12-state matrix is built from any 6×6 aerodynamic Jacobian
``∂(X, Y, Z, L, M, N)/∂(u, v, w, p, q, r)`` — the closed forms' (eight nonzero entries)
or the blade-element model's (all of them) — so both share one mechanism.  About the
hover reference (eq. 25: zero velocity and attitude, Z_e = mg)::

    [u̇ v̇ ẇ]ᵀ = J_F·ν/m + (g θ_b, −g φ_b, 0)ᵀ
    [ṗ q̇ ṙ]ᵀ = I⁻¹ J_M·ν            (I⁻¹ gives the constants C1…C4 of eq. 28)
    φ̇_b = p,  θ̇_b = q,  ψ̇_b = r,   ẋ = u,  ẏ = v,  ż = w

With the closed-form Jacobian the longitudinal and lateral blocks are eq. (27) with its
two typos corrected (row 1 column 4 is +g; row 7 column 7 is C2·N_r).
"""

from __future__ import annotations

import numpy as np

from .signals import STATES, SUBSYSTEMS
from .vehicle import Vehicle


def hover_matrix(vehicle: Vehicle, jacobian: np.ndarray) -> np.ndarray:
    """The 12×12 hover system matrix A (states :data:`mavctl.signals.STATES`), SI.

    Parameters
    ----------
    vehicle : Vehicle — mass, inertia, gravity
    jacobian : (6, 6) array — ∂(X, Y, Z, L, M, N)/∂(u, v, w, p, q, r) at hover, SI
    """
    J = np.asarray(jacobian, dtype=float)
    if J.shape != (6, 6):
        raise ValueError(f"jacobian must be 6x6, got {J.shape}")
    i = {s: k for k, s in enumerate(STATES)}
    A = np.zeros((12, 12))
    A[0:3, 0:6] = J[0:3, :] / vehicle.mass
    A[3:6, 0:6] = np.linalg.solve(vehicle.inertia_matrix, J[3:6, :])
    g = vehicle.gravity
    A[i["u"], i["theta_b"]] = g
    A[i["v"], i["phi_b"]] = -g
    for angle, rate in (("phi_b", "p"), ("theta_b", "q"), ("psi_b", "r")):
        A[i[angle], i[rate]] = 1.0
    for pos, vel in (("x", "u"), ("y", "v"), ("z", "w")):
        A[i[pos], i[vel]] = 1.0
    return A


def submatrix(A: np.ndarray, states: tuple[str, ...] | str) -> np.ndarray:
    """The block of a 12-state matrix for ``states`` (a tuple of names or a subsystem name)."""
    names = SUBSYSTEMS[states] if isinstance(states, str) else states
    idx = [STATES.index(s) for s in names]
    return np.asarray(A)[np.ix_(idx, idx)]

