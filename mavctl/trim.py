"""Hover trim on the blade-element model (conventions §6).

Finds the kinematics at which the cycle-averaged wrench balances the weight with zero
moment: the trim variable (stroke amplitude by default, or flap frequency) carries the
weight, and the stroke offset φ0 zeroes the pitch moment.  The other four components
vanish by the left–right and up/down-stroke symmetry of the kinematics, and are reported
in the residual.  Newton's method on the exact (CasADi) Jacobian.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from . import blade_element as be
from . import kinematics as kin
from .errors import TrimError
from .scales import DEG
from .vehicle import Vehicle

TRIM_VARIABLES: tuple[str, ...] = ("stroke_amplitude", "flap_frequency")


@dataclass(frozen=True)
class Trim:
    """A trimmed hover.

    trim_variable : str — what carries the weight
    value : float — its trimmed value, SI (rad or Hz)
    kinematics : Kinematics — all trimmed parameters
    lift_over_weight_untrimmed : float — mean lift ÷ weight at the vehicle file's kinematics
    residual : (6,) array — (X, Y, Z − mg)/mg and (L, M, N)/(mg·R) at trim
    iterations : int
    """

    trim_variable: str
    value: float
    kinematics: kin.Kinematics
    lift_over_weight_untrimmed: float
    residual: np.ndarray
    iterations: int

    def to_dict(self) -> dict:
        k = self.kinematics
        wing = {p: getattr(k.left, p) for p in be.WING_PARAMETERS}
        return {
            "trim_variable": self.trim_variable,
            "value": self.value,
            "kinematics": {"flap_frequency": k.flap_frequency, **wing,
                           "left": {p: getattr(k.left, p) for p in be.WING_PARAMETERS},
                           "right": {p: getattr(k.right, p) for p in be.WING_PARAMETERS}},
            "lift_over_weight_untrimmed": self.lift_over_weight_untrimmed,
            "residual": dict(zip(be.WRENCH, map(float, self.residual))),
            "iterations": self.iterations,
        }


def wrench_scale(vehicle: Vehicle) -> np.ndarray:
    """(6,) factors that normalise a wrench: forces ÷ weight [1/N], moments ÷ (weight·R) [1/(N·m)]."""
    R = vehicle.wing_length
    return np.array([1, 1, 1, 1 / R, 1 / R, 1 / R]) / vehicle.weight


def _residual(model: be.BladeElementModel, k: kin.Kinematics) -> tuple[np.ndarray, np.ndarray]:
    v = model.vehicle
    f, _J, P = model.averaged_jacobians(np.zeros(6), be.parameter_vector(k))
    f, P = np.array(f).ravel(), np.array(P)
    scale = wrench_scale(v)
    r = (f - np.array([0, 0, v.weight, 0, 0, 0])) * scale
    return r, P * scale[:, None]


def trim(vehicle: Vehicle, model: be.BladeElementModel | None = None, variable: str | None = None,
         tol: float = 1e-12, max_iterations: int = 50) -> Trim:
    """Trim the hover of ``vehicle`` on its blade-element model.

    Parameters
    ----------
    vehicle : Vehicle
    model : BladeElementModel, optional — default ``BladeElementModel(vehicle)``
    variable : str, optional — "stroke_amplitude" or "flap_frequency"; default the vehicle file's
    tol : float — on the normalised residual (forces ÷ weight, moments ÷ weight·R)

    Raises
    ------
    TrimError — when the trim would pass the vehicle's limits or Newton's method fails.
    """
    model = model if model is not None else be.BladeElementModel(vehicle)
    variable = variable or vehicle.trim_variable
    if variable not in TRIM_VARIABLES:
        raise TrimError(f"trim variable {variable!r} is not known (allowed: {', '.join(TRIM_VARIABLES)})")
    k = kin.from_vehicle(vehicle)
    untrimmed = float(model.mean_wrench(k)[2] / vehicle.weight)
    if untrimmed <= 0:
        raise TrimError(f"{vehicle.name}: the wings make no lift at the file's kinematics (lift/weight {untrimmed:g})")
    names = list(be.PARAMETERS)
    if variable == "stroke_amplitude":
        cols = [names.index("left_stroke_amplitude"), names.index("right_stroke_amplitude")]
        limit, unit, scale = vehicle.max_stroke_amplitude, "deg", 1 / DEG
    else:
        cols = [names.index("flap_frequency")]
        limit, unit, scale = vehicle.max_flap_frequency, "Hz", 1.0
    offset_cols = [names.index("left_stroke_offset"), names.index("right_stroke_offset")]
    x = be.parameter_vector(k)
    for iteration in range(1, max_iterations + 1):
        r, P = _residual(model, be.kinematics_from_vector(x))
        if np.max(np.abs(r)) <= tol:
            break
        # two unknowns (trim variable, stroke offset) for the lift and the pitch moment
        G = np.array([[P[2, cols].sum(), P[2, offset_cols].sum()], [P[4, cols].sum(), P[4, offset_cols].sum()]])
        try:
            dx = np.linalg.solve(G, -r[[2, 4]])
        except np.linalg.LinAlgError:
            raise TrimError(f"{vehicle.name}: trim Jacobian is singular at {variable} = {x[cols[0]] * scale:g} {unit}") from None
        step = 1.0
        value = x[cols[0]] + dx[0]
        if value <= 0:
            step = 0.5 * x[cols[0]] / abs(dx[0])
        x[cols] += step * dx[0]
        x[offset_cols] += step * dx[1]
        if variable == "stroke_amplitude" and x[cols[0]] > 2 * math.pi:
            raise TrimError(f"{vehicle.name}: hover trim would need a stroke amplitude beyond 360 deg "
                            f"(lift/weight is {untrimmed:.3f} at the file's kinematics)")
    else:
        raise TrimError(f"{vehicle.name}: trim did not converge in {max_iterations} iterations "
                        f"(residual {np.max(np.abs(r)):.2e})")
    trimmed = be.kinematics_from_vector(x)
    if x[cols[0]] > limit * (1 + 1e-12):
        key = "max_stroke_amplitude" if variable == "stroke_amplitude" else "max_flap_frequency"
        raise TrimError(f"{vehicle.name}: hover trim needs {variable} = {x[cols[0]] * scale:g} {unit}, above the "
                        f"limit {key} = {limit * scale:g} {unit} of [trim] (lift/weight is {untrimmed:.3f} at the "
                        "file's kinematics)")
    if abs(trimmed.left.stroke_offset) + trimmed.left.stroke_amplitude / 2 > math.pi:
        raise TrimError(f"{vehicle.name}: trimmed stroke offset {trimmed.left.stroke_offset / DEG:g} deg would "
                        "sweep the wing through the body")
    return Trim(trim_variable=variable, value=float(x[cols[0]]), kinematics=trimmed,
                lift_over_weight_untrimmed=untrimmed, residual=r, iterations=iteration)


def trimmed_vehicle(vehicle: Vehicle, result: Trim) -> Vehicle:
    """The vehicle with its file's kinematics replaced by the trimmed ones (symmetric trims only)."""
    k = result.kinematics
    return replace(vehicle, flap_frequency=k.flap_frequency, stroke_amplitude=k.left.stroke_amplitude,
                   stroke_offset=k.left.stroke_offset, split_cycle=k.left.split_cycle,
                   rotation_amplitude=k.left.rotation_amplitude)
