"""Open-loop hover analysis: vehicle → stability derivatives → A matrix → modes.

:func:`analyze` is what ``mavctl analyze`` prints.  The ``"analytical"`` method uses the
paper's closed forms (:mod:`mavctl.closed_form`); ``"blade-element"`` the exact
Jacobian of the cycle-averaged strip model (:mod:`mavctl.blade_element`), optionally
with the wing-base translation neglected as in the paper.  Either is evaluated at the
vehicle file's kinematics (the paper's) or, with ``trimmed=True``, at the hover trim.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from . import blade_element as be
from . import closed_form as cf
from . import kinematics as kin
from . import linear, modes
from . import trim as trim_mod
from .errors import ArgumentError
from .signals import SUBSYSTEMS
from .vehicle import Vehicle, load_vehicle

METHODS: tuple[str, ...] = ("analytical", "blade-element")

#: The 6×6 Jacobian's rows and columns.
JACOBIAN_ROWS, JACOBIAN_COLS = cf.JACOBIAN_ROWS, cf.JACOBIAN_COLS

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


def analyze(vehicle: Vehicle | str, method: str = "analytical", *, neglect_base_translation: bool = False,
            trimmed: bool = False, model: be.BladeElementModel | None = None) -> Analysis:
    """Stability derivatives, hover A matrix and modal analysis of a vehicle.

    Parameters
    ----------
    vehicle : Vehicle or str — a vehicle, a bundled name or a path to a vehicle file
    method : str — "analytical" (the paper's closed forms) or "blade-element"
    neglect_base_translation : bool — blade-element only: drop the wing-base velocity
        caused by body rotation, as the closed forms do
    trimmed : bool — analyse at the hover trim (:func:`mavctl.trim.trim`) instead of the
        file's kinematics
    model : BladeElementModel, optional — reuse an already built strip model
    """
    v = load_vehicle(vehicle)
    if method not in METHODS:
        raise ArgumentError(f"method {method!r} is not known (allowed: {', '.join(METHODS)})")
    if neglect_base_translation and method != "blade-element":
        raise ArgumentError("--neglect-base-translation applies to --method blade-element only "
                            "(the closed forms always neglect it)")
    needs_model = method == "blade-element" or trimmed
    if needs_model and model is None:
        model = be.BladeElementModel(v, neglect_base_translation=neglect_base_translation)
    extra: dict[str, Any] = {}
    k = kin.from_vehicle(v)
    if trimmed:
        t = trim_mod.trim(v, model)
        v = trim_mod.trimmed_vehicle(v, t)  # nondimensional scales (U) at the trimmed kinematics
        k = t.kinematics
        extra["trim"] = t.to_dict()
    if method == "analytical":
        d = cf.flapping_damping(v, k)
        J = d.jacobian()
        extra["base_translation_estimate"] = cf.base_translation_estimate(v, d)
        return _assemble(v, method, d, J, extra)
    J = model.stability_jacobian(k)
    d = cf.Derivatives.from_jacobian(J)
    extra.update(_blade_element_extras(v, model, k, J, d))
    return _assemble(v, method, d, J, extra)


def _blade_element_extras(v: Vehicle, model: be.BladeElementModel, k: kin.Kinematics, J: np.ndarray,
                          d: cf.Derivatives) -> dict[str, Any]:
    wrench = model.mean_wrench(k)
    closed = cf.flapping_damping(v, k)
    nd_closed = cf.nondimensionalise(closed, v)
    nd_be = cf.nondimensionalise(d, v)
    # all 36 entries nondimensional, with the scale of the paper's derivative of the same kind
    scales = cf.reference_scales(v)
    force, rate, cross = scales["X_u"], scales["L_p"], scales["L_v"]
    nd_J = np.empty((6, 6))
    for i in range(6):
        for j in range(6):
            force_row, velocity_col = i < 3, j < 3
            if force_row and velocity_col:
                s = force
            elif not force_row and not velocity_col:
                s = rate
            else:
                s = cross
            nd_J[i, j] = J[i, j] / s
    paper_entries = {(cf.JACOBIAN_ROWS.index(n[0]), cf.JACOBIAN_COLS.index(n[2])) for n in cf.DERIVATIVE_NAMES}
    couplings = {f"{cf.JACOBIAN_ROWS[i]}_{cf.JACOBIAN_COLS[j]}": float(nd_J[i, j])
                 for i in range(6) for j in range(6) if (i, j) not in paper_entries}
    largest = max(couplings.items(), key=lambda kv: abs(kv[1]))
    out: dict[str, Any] = {
        "jacobian": {"rows": list(cf.JACOBIAN_ROWS), "cols": list(cf.JACOBIAN_COLS), "dimensional": J.tolist(),
                     "nondimensional": nd_J.tolist()},
        "lift_over_weight": float(wrench[2] / v.weight),
        "mean_wrench": dict(zip(be.WRENCH, map(float, wrench))),
        "neglect_base_translation": model.neglect_base_translation,
        "resolution": {"n_strips": model.n_strips, "points_per_halfstroke": model.points_per_halfstroke,
                       "force_model": model.force_model},
        "closed_form_comparison": {
            name: {"blade_element": nd_be[name], "closed_form": nd_closed[name],
                   "relative_difference": nd_be[name] / nd_closed[name] - 1.0}
            for name in cf.DERIVATIVE_NAMES},
        "couplings": {"nondimensional": couplings, "largest": {"name": largest[0], "value": largest[1]}},
    }
    if not model.neglect_base_translation:
        est = cf.base_translation_estimate(v, closed)
        out["base_translation"] = {
            "M_q_change_vs_closed_form": nd_be["M_q"] - nd_closed["M_q"], "M_q_change_eq34": est["M_q"],
            "L_p_change_vs_closed_form": nd_be["L_p"] - nd_closed["L_p"], "L_p_change_eq35": est["L_p"],
        }
    return out


def _assemble(v: Vehicle, method: str, d: cf.Derivatives, J: np.ndarray, extra: dict) -> Analysis:
    A = linear.hover_matrix(v, J)
    found = [m for sub in SUBSYSTEMS for m in modes.modal_analysis(linear.submatrix(A, sub), sub, v)]
    return Analysis(vehicle=v, method=method, derivatives=d, jacobian=J, A=A, modes=found, extra=extra)
