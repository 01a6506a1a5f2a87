"""Open-loop hover analysis: vehicle → stability derivatives → A matrix → modes.

:func:`analyze` is what ``mavctl analyze`` prints.  The ``"analytical"`` method uses the
paper's closed forms (:mod:`mavctl.closed_form`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from . import closed_form as cf
from . import linear, modes
from .errors import ArgumentError
from .signals import SUBSYSTEMS
from .vehicle import Vehicle, load_vehicle

METHODS: tuple[str, ...] = ("analytical",)

DERIVATIVE_UNITS: dict[str, str] = {
    "X_u": "N*s/m", "Y_v": "N*s/m", "Z_w": "N*s/m", "L_p": "N*m*s", "M_q": "N*m*s", "N_r": "N*m*s",
    "L_v": "N*s", "M_u": "N*s",
}


@dataclass(frozen=True)
class Analysis:
    """The result of :func:`analyze`.

    vehicle : Vehicle
    method : str
    derivatives : Derivatives — the eight paper derivatives, SI
    jacobian : (6, 6) array — ∂(X,Y,Z,L,M,N)/∂(u,v,w,p,q,r), SI
    A : (12, 12) array — hover system matrix, states :data:`mavctl.signals.STATES`
    modes : list[Mode] — longitudinal then lateral
    extra : dict — method-specific results (e.g. lift/weight)
    """

    vehicle: Vehicle
    method: str
    derivatives: cf.Derivatives
    jacobian: np.ndarray
    A: np.ndarray
    modes: list[modes.Mode]
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def nondimensional(self) -> dict[str, float]:
        return cf.nondimensionalise(self.derivatives, self.vehicle)

    def subsystem_matrix(self, subsystem: str) -> np.ndarray:
        return linear.submatrix(self.A, subsystem)

    def mode(self, number: int) -> modes.Mode:
        for m in self.modes:
            if m.number == number:
                return m
        raise KeyError(f"no mode numbered {number}")

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "plant": self.vehicle.name,
            "method": self.method,
            "derivatives": {"nondimensional": self.nondimensional, "dimensional": self.derivatives.as_dict(),
                            "units": DERIVATIVE_UNITS},
        }
        for sub, key in (("longitudinal", "A_longitudinal"), ("lateral", "A_lateral")):
            out[key] = {"states": list(SUBSYSTEMS[sub]), "matrix": self.subsystem_matrix(sub).tolist()}
        out["modes"] = [m.to_dict() for m in self.modes]
        out.update(self.extra)
        return out


def analyze(vehicle: Vehicle | str, method: str = "analytical") -> Analysis:
    """Stability derivatives, hover A matrix and modal analysis of a vehicle.

    Parameters
    ----------
    vehicle : Vehicle or str — a vehicle, a bundled name or a path to a vehicle file
    method : str — "analytical" (the paper's closed forms)
    """
    v = load_vehicle(vehicle)
    if method not in METHODS:
        raise ArgumentError(f"method {method!r} is not known (allowed: {', '.join(METHODS)})")
    d = cf.flapping_damping(v)
    J = d.jacobian()
    extra = {"base_translation_estimate": cf.base_translation_estimate(v, d)}
    return _assemble(v, method, d, J, extra)


def _assemble(v: Vehicle, method: str, d: cf.Derivatives, J: np.ndarray, extra: dict) -> Analysis:
    A = linear.hover_matrix(v, J)
    found = [m for sub in SUBSYSTEMS for m in modes.modal_analysis(linear.submatrix(A, sub), sub, v)]
    return Analysis(vehicle=v, method=method, derivatives=d, jacobian=J, A=A, modes=found, extra=extra)
