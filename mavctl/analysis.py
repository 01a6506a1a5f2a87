"""Open-loop hover analysis: vehicle → stability derivatives → A matrix → modes.

:func:`analyze` is what ``mavctl analyze`` prints.  The ``"analytical"`` method uses the
paper's closed forms (:mod:`mavctl.closed_form`); ``"blade-element"`` the exact
Jacobian of the cycle-averaged strip model (:mod:`mavctl.blade_element`), optionally
with the wing-base translation neglected as in the paper.  Either is evaluated at the
vehicle file's kinematics (the paper's) or, with ``trimmed=True``, at the hover trim.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from . import blade_element as be
from . import closed_form as cf
from . import kinematics as kin
from . import linear, modes
from . import trim as trim_mod
from .errors import ArgumentError
from .signals import METHODS, SUBSYSTEMS
from .vehicle import Vehicle, load_vehicle

#: The 6×6 Jacobian's rows and columns.
JACOBIAN_ROWS, JACOBIAN_COLS = cf.JACOBIAN_ROWS, cf.JACOBIAN_COLS

DERIVATIVE_UNITS: dict[str, str] = {
    "X_u": "N*s/m", "Y_v": "N*s/m", "Z_w": "N*s/m", "L_p": "N*m*s", "M_q": "N*m*s", "N_r": "N*m*s",
    "L_v": "N*s", "M_u": "N*s",
}


@dataclass(frozen=True)
class DerivativeComparison:
    """One nondimensional derivative from the strip model beside the closed form's [-].

    blade_element, closed_form : float — the two values [-]
    relative_difference : float — blade_element / closed_form − 1 [-]
    """

    blade_element: float
    closed_form: float
    relative_difference: float

    def to_dict(self) -> dict[str, float]:
        return {"blade_element": self.blade_element, "closed_form": self.closed_form,
                "relative_difference": self.relative_difference}


@dataclass(frozen=True)
class BaseTranslationChange:
    """What the wing-base translation adds to the rotational damping, nondimensional [-].

    M_q_change_vs_closed_form : float — M_q⁺(strip) − M_q⁺(closed form) [-]
    M_q_change_eq34 : float — the paper's eq. (34) estimate of it [-]
    L_p_change_vs_closed_form : float — L_p⁺(strip) − L_p⁺(closed form) [-]
    L_p_change_eq35 : float — the paper's eq. (35) estimate of it [-]
    """

    M_q_change_vs_closed_form: float
    M_q_change_eq34: float
    L_p_change_vs_closed_form: float
    L_p_change_eq35: float

    def to_dict(self) -> dict[str, float]:
        return {"M_q_change_vs_closed_form": self.M_q_change_vs_closed_form, "M_q_change_eq34": self.M_q_change_eq34,
                "L_p_change_vs_closed_form": self.L_p_change_vs_closed_form, "L_p_change_eq35": self.L_p_change_eq35}


@dataclass(frozen=True)
class BladeElementExtras:
    """What the blade-element method adds to an :class:`Analysis`.

    jacobian_nondimensional : (6, 6) array — all 36 entries, each by the paper's scale of its
        kind (forces per velocity ρURc̄, moments per rate ρU²Rc̄²/n, cross terms ρURc̄²) [-]
    lift_over_weight : float — mean lift ÷ weight at the analysed kinematics [-]
    mean_wrench : (6,) array — cycle-averaged X, Y, Z [N] and L, M, N [N·m]
    neglect_base_translation : bool — whether the strip model drops the wing-base velocity
    n_strips, points_per_halfstroke : int — the strip model's resolution
    force_model : str — the strip model's force law
    closed_form_comparison : dict[str, DerivativeComparison] — per derivative name
    couplings : dict[str, float] — the nondimensional entries the closed forms set to zero,
        named "<row>_<col>" (e.g. "L_u") [-]
    largest_coupling : str — the name of the largest of them in magnitude
    base_translation : BaseTranslationChange | None — None when the translation is neglected
    """

    jacobian_nondimensional: np.ndarray
    lift_over_weight: float
    mean_wrench: np.ndarray
    neglect_base_translation: bool
    n_strips: int
    points_per_halfstroke: int
    force_model: str
    closed_form_comparison: dict[str, DerivativeComparison]
    couplings: dict[str, float]
    largest_coupling: str
    base_translation: BaseTranslationChange | None

    @property
    def largest_closed_form_difference(self) -> tuple[str, DerivativeComparison]:
        """(name, comparison) of the derivative where strip model and closed form differ most."""
        return max(self.closed_form_comparison.items(), key=lambda kv: abs(kv[1].relative_difference))

    def to_dict(self, jacobian: np.ndarray) -> dict[str, Any]:
        """JSON form; ``jacobian`` is the dimensional (6, 6) Jacobian the extras belong to."""
        out: dict[str, Any] = {
            "jacobian": {"rows": list(cf.JACOBIAN_ROWS), "cols": list(cf.JACOBIAN_COLS),
                         "dimensional": np.asarray(jacobian).tolist(),
                         "nondimensional": self.jacobian_nondimensional.tolist()},
            "lift_over_weight": self.lift_over_weight,
            "mean_wrench": dict(zip(be.WRENCH, map(float, self.mean_wrench))),
            "neglect_base_translation": self.neglect_base_translation,
            "resolution": {"n_strips": self.n_strips, "points_per_halfstroke": self.points_per_halfstroke,
                           "force_model": self.force_model},
            "closed_form_comparison": {k: c.to_dict() for k, c in self.closed_form_comparison.items()},
            "couplings": {"nondimensional": self.couplings,
                          "largest": {"name": self.largest_coupling,
                                      "value": self.couplings[self.largest_coupling]}},
        }
        if self.base_translation is not None:
            out["base_translation"] = self.base_translation.to_dict()
        return out


@dataclass(frozen=True)
class Analysis:
    """The result of :func:`analyze`.

    vehicle : Vehicle — at the analysed kinematics (the trimmed ones with ``trimmed=True``)
    method : str — one of :data:`mavctl.signals.METHODS`
    derivatives : Derivatives — the eight paper derivatives, SI
    jacobian : (6, 6) array — ∂(X,Y,Z,L,M,N)/∂(u,v,w,p,q,r), SI
    A : (12, 12) array — hover system matrix, states :data:`mavctl.signals.STATES`
    modes : list[Mode] — longitudinal then lateral
    trim : Trim | None — the hover trim analysed at (``trimmed=True``), else None
    base_translation_estimate : dict[str, float] | None — analytical method only: the paper's
        eqs. (34)–(35), :func:`mavctl.closed_form.base_translation_estimate` [-]
    blade_element : BladeElementExtras | None — blade-element method only
    """

    vehicle: Vehicle
    method: str
    derivatives: cf.Derivatives
    jacobian: np.ndarray
    A: np.ndarray
    modes: list[modes.Mode]
    trim: trim_mod.Trim | None = None
    base_translation_estimate: dict[str, float] | None = None
    blade_element: BladeElementExtras | None = None

    @property
    def nondimensional(self) -> dict[str, float]:
        return cf.nondimensionalise(self.derivatives, self.vehicle)

    @property
    def derivative_units(self) -> dict[str, str]:
        """The SI unit of each dimensional derivative, by name."""
        return DERIVATIVE_UNITS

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
        if self.trim is not None:
            out["trim"] = self.trim.to_dict()
        if self.base_translation_estimate is not None:
            out["base_translation_estimate"] = self.base_translation_estimate
        if self.blade_element is not None:
            out.update(self.blade_element.to_dict(self.jacobian))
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
    k = kin.from_vehicle(v)
    t = None
    if trimmed:
        t = trim_mod.trim(v, model)
        v = trim_mod.trimmed_vehicle(v, t)  # nondimensional scales (U) at the trimmed kinematics
        k = t.kinematics
    if method == "analytical":
        d = cf.flapping_damping(v, k)
        J = d.jacobian()
        return _assemble(v, method, d, J, trim=t, base_translation_estimate=cf.base_translation_estimate(v, d))
    J = model.stability_jacobian(k)
    d = cf.Derivatives.from_jacobian(J)
    return _assemble(v, method, d, J, trim=t, blade_element=_blade_element_extras(v, model, k, J, d))


def _nondimensional_jacobian(J: np.ndarray, scales: cf.ReferenceScales) -> np.ndarray:
    """All 36 entries, each by the paper's scale of the derivative of the same kind [-]."""
    nd_J = np.empty((6, 6))
    for i in range(6):
        for j in range(6):
            force_row, velocity_col = i < 3, j < 3
            if force_row and velocity_col:
                s = scales.force
            elif not force_row and not velocity_col:
                s = scales.rate
            else:
                s = scales.cross
            nd_J[i, j] = J[i, j] / s
    return nd_J


def _blade_element_extras(v: Vehicle, model: be.BladeElementModel, k: kin.Kinematics, J: np.ndarray,
                          d: cf.Derivatives) -> BladeElementExtras:
    wrench = model.mean_wrench(k)
    closed = cf.flapping_damping(v, k)
    nd_closed = cf.nondimensionalise(closed, v)
    nd_be = cf.nondimensionalise(d, v)
    nd_J = _nondimensional_jacobian(J, cf.reference_scales(v))
    paper_entries = {(cf.JACOBIAN_ROWS.index(n[0]), cf.JACOBIAN_COLS.index(n[2])) for n in cf.DERIVATIVE_NAMES}
    couplings = {f"{cf.JACOBIAN_ROWS[i]}_{cf.JACOBIAN_COLS[j]}": float(nd_J[i, j])
                 for i in range(6) for j in range(6) if (i, j) not in paper_entries}
    largest = max(couplings.items(), key=lambda kv: abs(kv[1]))
    base = None
    if not model.neglect_base_translation:
        est = cf.base_translation_estimate(v, closed)
        base = BaseTranslationChange(
            M_q_change_vs_closed_form=nd_be["M_q"] - nd_closed["M_q"], M_q_change_eq34=est["M_q"],
            L_p_change_vs_closed_form=nd_be["L_p"] - nd_closed["L_p"], L_p_change_eq35=est["L_p"])
    return BladeElementExtras(
        jacobian_nondimensional=nd_J, lift_over_weight=float(wrench[2] / v.weight), mean_wrench=np.asarray(wrench),
        neglect_base_translation=model.neglect_base_translation, n_strips=model.n_strips,
        points_per_halfstroke=model.points_per_halfstroke, force_model=model.force_model,
        closed_form_comparison={
            name: DerivativeComparison(blade_element=nd_be[name], closed_form=nd_closed[name],
                                       relative_difference=nd_be[name] / nd_closed[name] - 1.0)
            for name in cf.DERIVATIVE_NAMES},
        couplings=couplings, largest_coupling=largest[0], base_translation=base)


def _assemble(v: Vehicle, method: str, d: cf.Derivatives, J: np.ndarray, **extras) -> Analysis:
    A = linear.hover_matrix(v, J)
    found = [m for sub in SUBSYSTEMS for m in modes.modal_analysis(linear.submatrix(A, sub), sub, v)]
    return Analysis(vehicle=v, method=method, derivatives=d, jacobian=J, A=A, modes=found, **extras)
