"""The paper's closed-form flapping counter-forces and counter-torques.

Cheng & Deng (2011), eqs. (4), (5), (8), (9), (14), (18), (21), (23) and Table I: the
stroke-averaged aerodynamic damping of a flapping wing pair, linear in the body's
velocity.  Each wing contributes its own stroke average, so the forms are evaluated
for any per-wing kinematics (conventions §2); for the paper's symmetric kinematics they
reduce to Table I exactly.  Per wing, with φ̇ = dφ/dt::

    X_u = −ρ R² c̄ r̂1       ⟨C_D(α0) cos²φ |φ̇|⟩          Y_v likewise with sin²φ
    Z_w = −½ ρ R² c̄ r̂1     ⟨C_N'(α0) cos α0 |φ̇|⟩
    L_p = −½ ρ R⁴ c̄ r̂3³    ⟨C_N'(α0) cos α0 cos²φ |φ̇|⟩    M_q likewise with sin²φ
    N_r = −ρ R⁴ c̄ r̂3³      ⟨C_D(α0) |φ̇|⟩
    M_u = l1 X_u,   L_v = −l1 Y_v   (drag acting at the wing base, l1 above the CoM)

The forms neglect the translation of the wing base when the body rotates about its CoM
(the paper's §IV-C); :func:`base_translation_estimate` gives the paper's eq. (34)–(35)
estimate of what that leaves out.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from . import coefficients as coef
from . import kinematics as kin
from .vehicle import Vehicle

#: The eight stability derivatives the closed forms make nonzero, in the paper's order.
DERIVATIVE_NAMES: tuple[str, ...] = ("X_u", "Y_v", "Z_w", "L_p", "L_v", "M_q", "M_u", "N_r")

#: (force or moment row, velocity column) of each derivative in the 6×6 Jacobian.
JACOBIAN_ROWS: tuple[str, ...] = ("X", "Y", "Z", "L", "M", "N")
JACOBIAN_COLS: tuple[str, ...] = ("u", "v", "w", "p", "q", "r")


@dataclass(frozen=True)
class Derivatives:
    """The eight nonzero hover stability derivatives, SI.

    X_u, Y_v, Z_w [N·s/m]; L_p, M_q, N_r [N·m·s/rad]; L_v, M_u [N·s].
    """

    X_u: float
    Y_v: float
    Z_w: float
    L_p: float
    L_v: float
    M_q: float
    M_u: float
    N_r: float

    def as_dict(self) -> dict[str, float]:
        return {f.name: float(getattr(self, f.name)) for f in fields(self)}

    def jacobian(self) -> np.ndarray:
        """The 6×6 matrix ∂(X, Y, Z, L, M, N)/∂(u, v, w, p, q, r) these derivatives fill."""
        J = np.zeros((6, 6))
        for name, value in self.as_dict().items():
            row, col = name.split("_")
            J[JACOBIAN_ROWS.index(row), JACOBIAN_COLS.index(col)] = value
        return J

    @classmethod
    def from_jacobian(cls, J: np.ndarray) -> "Derivatives":
        J = np.asarray(J)
        return cls(**{n: float(J[JACOBIAN_ROWS.index(n[0]), JACOBIAN_COLS.index(n[2])]) for n in DERIVATIVE_NAMES})


@dataclass(frozen=True)
class ReferenceScales:
    """The paper's nondimensionalising factors (Table I footnote), SI.

    force : float — ρURc̄, for X_u, Y_v, Z_w [N·s/m]
    rate : float — ρU²Rc̄²/n, for L_p, M_q, N_r [N·m·s]
    cross : float — ρURc̄², for L_v, M_u [N·s]
    """

    force: float
    rate: float
    cross: float

    def of(self, name: str) -> float:
        """The scale of the derivative ``name`` (one of :data:`DERIVATIVE_NAMES`)."""
        if name in ("X_u", "Y_v", "Z_w"):
            return self.force
        if name in ("L_p", "M_q", "N_r"):
            return self.rate
        if name in ("L_v", "M_u"):
            return self.cross
        raise KeyError(f"no derivative named {name!r} (known: {', '.join(DERIVATIVE_NAMES)})")


def reference_scales(vehicle: Vehicle) -> ReferenceScales:
    """The paper's nondimensionalising factors at the vehicle file's kinematics, with
    U = 2ΦnR·r̂2: see :class:`ReferenceScales`."""
    rho, R, c, n, U = (vehicle.air_density, vehicle.wing_length, vehicle.mean_chord,
                       vehicle.flap_frequency, vehicle.mean_flapping_speed)
    return ReferenceScales(force=rho * U * R * c, rate=rho * U**2 * R * c**2 / n, cross=rho * U * R * c**2)


def nondimensionalise(derivatives: Derivatives, vehicle: Vehicle) -> dict[str, float]:
    """Derivatives divided by :func:`reference_scales` [-]."""
    scales = reference_scales(vehicle)
    return {k: v / scales.of(k) for k, v in derivatives.as_dict().items()}


def flapping_damping(vehicle: Vehicle, kinematics: kin.Kinematics | None = None,
                     points_per_halfstroke: int = 64) -> Derivatives:
    """The closed-form stroke-averaged damping derivatives of the wing pair, SI.

    Parameters
    ----------
    vehicle : Vehicle — morphology and air density
    kinematics : Kinematics, optional — per-wing kinematics; default the vehicle file's
    points_per_halfstroke : int — Gauss–Legendre nodes per half-stroke for the averages

    Returns
    -------
    Derivatives
    """
    k = kinematics if kinematics is not None else kin.from_vehicle(vehicle)
    rho, R, c = vehicle.air_density, vehicle.wing_length, vehicle.mean_chord
    r1, r3 = vehicle.r1, vehicle.r3
    total = dict.fromkeys(("X_u", "Y_v", "Z_w", "L_p", "M_q", "N_r"), 0.0)
    for _side, _s, wing in k.wings():
        t, w = kin.stroke_quadrature(wing.split_cycle, points_per_halfstroke)
        phi = kin.stroke_angle(t, wing)
        rate = np.abs(kin.stroke_rate(t, wing, k.flap_frequency))
        alpha = kin.angle_of_attack(t, wing)
        cd = coef.drag_coefficient(alpha)
        lift_slope = coef.normal_coefficient_slope(alpha) * np.cos(alpha)
        cos2, sin2 = np.cos(phi) ** 2, np.sin(phi) ** 2
        mean = lambda f: float(np.dot(w, f))  # noqa: E731
        total["X_u"] += -rho * R**2 * c * r1 * mean(cd * cos2 * rate)
        total["Y_v"] += -rho * R**2 * c * r1 * mean(cd * sin2 * rate)
        total["Z_w"] += -0.5 * rho * R**2 * c * r1 * mean(lift_slope * rate)
        total["L_p"] += -0.5 * rho * R**4 * c * r3**3 * mean(lift_slope * cos2 * rate)
        total["M_q"] += -0.5 * rho * R**4 * c * r3**3 * mean(lift_slope * sin2 * rate)
        total["N_r"] += -rho * R**4 * c * r3**3 * mean(cd * rate)
    l1 = vehicle.wing_base_height
    return Derivatives(M_u=l1 * total["X_u"], L_v=-l1 * total["Y_v"], **total)


def base_translation_estimate(vehicle: Vehicle, derivatives: Derivatives | None = None) -> dict[str, float]:
    """The paper's eqs. (34)–(35): the part of M_q⁺ (and L_p⁺) the closed forms leave out.

    M̃_q⁺ = M_u⁺ · L̂·l̂1 / (2Φ r̂2) with L̂·l̂1 = l1/R: a pitch rate q moves the wing base
    at q·l1 along x, whose drag acts at the arm l1 (dimensionally M̃_q = l1·M_u).  The
    roll analogue (the paper's eq. 35, printed L̃_q⁺) is L̃_p = −l1·L_v = l1²·Y_v.  Both are
    returned signed, as the change they make (more damping, so negative), nondimensional,
    with the common factor l1/(2ΦR r̂2).
    """
    d = derivatives if derivatives is not None else flapping_damping(vehicle)
    nd = nondimensionalise(d, vehicle)
    factor = (vehicle.wing_base_height / vehicle.wing_length) / (2.0 * vehicle.stroke_amplitude * vehicle.r2)
    return {"M_q": nd["M_u"] * factor, "L_p": -nd["L_v"] * factor, "factor": factor}
