"""Wingbeat-resolved quasi-steady blade-element (strip) model of both wings.

For the kinematic parameters of each wing (conventions §2) and the body's velocity
relative to the air, the instantaneous aerodynamic force and moment about the CoM at
phase t̂ are summed over spanwise strips (conventions §3).  Per strip at radius r of a
wing on side s (left +1, right −1) with stroke angle φ::

    e_r = (−sin φ, s cos φ, 0)        span
    e_φ = (−cos φ, −s sin φ, 0)       stroke tangent (direction of increasing φ)
    P   = (0, 0, l1) + r e_r          strip position relative to the CoM
    V   = r φ̇ e_φ + ν + ω × P         strip velocity relative to the air
          (ω × (r e_r) only, with the wing-base translation neglected as in the paper)
    V_t = V·e_φ,  V_z = V·e_z,  U² = V_t² + V_z²   (spanwise component ignored)
    α   = α_geo − atan2(V_z, s_m V_t)  (s_m = −1 on the downstroke, +1 on the upstroke)
    dF  = ½ ρ c(r) dr C_N(α) U² e_n,  e_n = −sin α_geo s_m e_φ + cos α_geo e_z
          (normal-force form; the lift/drag form uses C_L, C_D about the velocity)
    dM  = P × dF

Strips (:mod:`mavctl.strips`) sit at the nodes of a Gauss–Jacobi rule whose weights are a chord distribution
that reproduces the vehicle's r̂1, r̂2 and r̂3 exactly (a beta distribution tilted by the
exponential of a cubic), so derivatives about hover — which depend on the chord only through those
moments — come out exact with four strips or more.

One symbolic (CasADi) model serves everything: the instantaneous wrench for
wingbeat-resolved simulation, its cycle average, and exact Jacobians of the average with
respect to the body velocity (stability derivatives) and to every kinematic parameter
(control derivatives).  The same formulas evaluate on numpy arrays
(:func:`wing_wrench` with numpy inputs), which the benchmark uses as its baseline.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
import functools
from functools import cached_property

import casadi as ca
import numpy as np

from . import _ops
from . import coefficients as coef
from . import kinematics as kin
from .errors import ArgumentError
from .strips import MAX_STRIPS, TABLE_STRIPS, ChordShape, Strips, chord_shape, strips  # noqa: F401 - re-exported
from .vehicle import Vehicle, unit_gauss_legendre

#: Names of the kinematic parameter vector, in order: the flap frequency, then per wing.
WING_PARAMETERS: tuple[str, ...] = ("stroke_amplitude", "stroke_offset", "split_cycle", "rotation_amplitude")
PARAMETERS: tuple[str, ...] = ("flap_frequency",) + tuple(
    f"{side}_{p}" for side, _ in kin.SIDES for p in WING_PARAMETERS)
VELOCITIES: tuple[str, ...] = ("u", "v", "w", "p", "q", "r")
WRENCH: tuple[str, ...] = ("X", "Y", "Z", "L", "M", "N")
FORCE_MODELS: tuple[str, ...] = ("normal", "lift-drag")


# -- the instantaneous wrench of one wing -------------------------------------------------

def wing_wrench(phase, velocity, wing: kin.WingKinematics, flap_frequency, side_sign: int,
                radii, areas, *, wing_base_height: float, air_density: float,
                neglect_base_translation: bool = False, force_model: str = "normal", down=None):
    """Force and moment about the CoM of one wing at phase t̂, in body axes.

    ``down`` picks the half-stroke (default: the one t̂ is in; see
    :func:`mavctl.kinematics.stroke_phase_angle`); the rest as :func:`stroke_wrench`.
    """
    if down is None:
        down = phase < wing.split_cycle
    theta = kin.stroke_phase_angle(phase, wing.split_cycle, down)
    rate = kin.stroke_phase_rate(phase, wing.split_cycle, down)
    return stroke_wrench(theta, rate, down, velocity, wing, flap_frequency, side_sign, radii, areas,
                         wing_base_height=wing_base_height, air_density=air_density,
                         neglect_base_translation=neglect_base_translation, force_model=force_model)


def stroke_wrench(theta, theta_rate, down, velocity, wing: kin.WingKinematics, flap_frequency, side_sign: int,
                  radii, areas, *, wing_base_height: float, air_density: float,
                  neglect_base_translation: bool = False, force_model: str = "normal"):
    """Force and moment about the CoM of one wing at stroke phase angle θ, in body axes.

    Parameters
    ----------
    theta : θ, the stroke phase angle [rad] (numbers, arrays or CasADi expressions)
    theta_rate : dθ/dt̂ [rad per beat]
    down : True on the downstroke, False on the upstroke (a bool, a bool array or an expression)
    velocity : 6 components (u, v, w, p, q, r) of the body relative to the air [m/s, rad/s]
    wing : WingKinematics (fields may be CasADi symbols)
    flap_frequency : n [Hz]
    side_sign : +1 left, −1 right
    radii, areas : strip radii [m] and areas [m²]: numpy arrays (vectorised) or sequences
        (one symbolic term per strip)
    wing_base_height : l1 [m];  air_density : ρ [kg/m³]

    Returns
    -------
    tuple of 6 — (X, Y, Z, L, M, N) [N, N·m]; numpy arrays broadcast over ``theta``
    """
    u, v, w, p, q, r = velocity
    s = side_sign
    phi = kin.stroke_angle_at(theta, wing)
    phidot = kin.stroke_rate_at(theta, theta_rate, wing, flap_frequency)
    alpha_geo = kin.angle_of_attack_at(theta, wing, down)
    s_m = _ops.where(down, -1.0 + 0 * theta, 1.0 + 0 * theta)  # direction of stroke motion
    sphi, cphi = _ops.sin(phi), _ops.cos(phi)
    er = (-sphi, s * cphi, 0.0)
    ephi = (-cphi, -s * sphi, 0.0)
    l1 = wing_base_height
    # velocity of the wing base: ν + ω × (0, 0, l1) unless neglected
    bx, by = (u, v) if neglect_base_translation else (u + q * l1, v - p * l1)
    bz = w
    # ω × e_r (per unit radius)
    wx = q * er[2] - r * er[1]
    wy = r * er[0] - p * er[2]
    wz = p * er[1] - q * er[0]
    ca_, sa_ = _ops.cos(alpha_geo), _ops.sin(alpha_geo)
    # normal direction, fixed to the chord
    en = (-sa_ * s_m * ephi[0], -sa_ * s_m * ephi[1], ca_)
    symbolic = _ops.is_symbolic(theta, u, wing.stroke_amplitude, flap_frequency)
    if symbolic:
        terms = [(float(ri), float(ai)) for ri, ai in zip(radii, areas)]
    else:
        shape = np.shape(theta)
        terms = [(np.asarray(radii).reshape((-1,) + (1,) * len(shape)),
                  np.asarray(areas).reshape((-1,) + (1,) * len(shape)))]
    if force_model == "normal":
        return _normal_force_wrench(terms, not symbolic, phidot, ephi, er, en, (bx, by, bz), (wx, wy, wz), s_m,
                                    alpha_geo, l1, air_density)
    out = _lift_drag_wrench(terms, phidot, ephi, er, (bx, by, bz), (wx, wy, wz), s_m, alpha_geo, l1, air_density)
    return tuple(np.sum(o, axis=0) for o in out) if not symbolic else tuple(out)


def _normal_force_wrench(terms, vectorised, phidot, ephi, er, en, base, spin, s_m, alpha_geo, l1, air_density):
    """The normal-force wrench of a wing's strips (one term per strip, or one ``vectorised``
    term whose leading axis is the strips): every strip's force lies along the chord normal
    e_n, so the strips add up as two sums, Σ f and Σ r·f, and F = Σf·e_n,
    M = l1·e_z × F + Σ(r f)·(e_r × e_n)."""
    bx, by, bz = base
    wx, wy, wz = spin
    along = phidot + wx * ephi[0] + wy * ephi[1]   # V_t per unit radius, less the base's part
    bt = bx * ephi[0] + by * ephi[1]
    total, moment = 0.0, 0.0
    for ri, ai in terms:
        Vt = ri * along + bt
        Vz = bz + ri * wz
        U2 = Vt * Vt + Vz * Vz
        alpha = alpha_geo - _ops.atan2(Vz, s_m * Vt)
        fn = (0.5 * air_density * ai) * U2 * coef.normal_coefficient(alpha)
        total = total + fn
        moment = moment + ri * fn
    if vectorised:
        total, moment = np.sum(total, axis=0), np.sum(moment, axis=0)
    F = (total * en[0], total * en[1], total * en[2])
    rxn = (er[1] * en[2] - er[2] * en[1], er[2] * en[0] - er[0] * en[2], er[0] * en[1] - er[1] * en[0])
    return (F[0], F[1], F[2], -l1 * F[1] + moment * rxn[0], l1 * F[0] + moment * rxn[1], moment * rxn[2])


def _lift_drag_wrench(terms, phidot, ephi, er, base, spin, s_m, alpha_geo, l1, air_density):
    """The lift-drag wrench of a wing's strips: force about each strip's chordwise-plane velocity."""
    bx, by, bz = base
    wx, wy, wz = spin
    out = [0.0] * 6
    for ri, ai in terms:
        Vx = ri * phidot * ephi[0] + bx + ri * wx
        Vy = ri * phidot * ephi[1] + by + ri * wy
        Vz = bz + ri * wz
        Vt = Vx * ephi[0] + Vy * ephi[1]
        U2 = Vt * Vt + Vz * Vz
        a = s_m * Vt
        alpha = alpha_geo - _ops.atan2(Vz, a)
        qd = 0.5 * air_density * ai * U2
        Um = _ops.sqrt(U2 + 1e-300)
        cl, cd = coef.lift_coefficient(alpha), coef.drag_coefficient(alpha)
        along = (-cd * a - cl * Vz) / Um   # component along s_m e_φ
        up = (-cd * Vz + cl * a) / Um       # component along e_z
        Fx = qd * along * s_m * ephi[0]
        Fy = qd * along * s_m * ephi[1]
        Fz = qd * up
        Px, Py, Pz = ri * er[0], ri * er[1], l1 + ri * er[2]
        for k, value in enumerate((Fx, Fy, Fz, Py * Fz - Pz * Fy, Pz * Fx - Px * Fz, Px * Fy - Py * Fx)):
            out[k] = out[k] + value
    return out


# -- the symbolic model ---------------------------------------------------------------------

def parameter_vector(kinematics: kin.Kinematics) -> np.ndarray:
    """Kinematics as the vector :data:`PARAMETERS`."""
    vals = [kinematics.flap_frequency]
    for _side, _s, wing in kinematics.wings():
        vals += [getattr(wing, p) for p in WING_PARAMETERS]
    return np.array(vals, dtype=float)


def kinematics_from_vector(x) -> kin.Kinematics:
    """Inverse of :func:`parameter_vector` (entries may be CasADi symbols)."""
    wings = [kin.WingKinematics(*[x[1 + 4 * i + j] for j in range(4)]) for i in range(2)]
    return kin.Kinematics(x[0], wings[0], wings[1])


#: CasADi functions of strip models, by (model, name): equal models (the plants of one
#: vehicle, one per controller) build each once; the oldest are dropped past the limit
_SHARED_FUNCTIONS: dict = {}
_SHARED_LIMIT = 64


def _shared_between_equal_models(build):
    """A read-only property computed once per *equal* model (not per instance)."""
    name = build.__name__

    @functools.wraps(build)
    def get(self):
        key = (self, name)
        value = _SHARED_FUNCTIONS.get(key)
        if value is None:
            value = build(self)
            if len(_SHARED_FUNCTIONS) >= _SHARED_LIMIT:
                _SHARED_FUNCTIONS.pop(next(iter(_SHARED_FUNCTIONS)))
            _SHARED_FUNCTIONS[key] = value
        return value

    return property(get)


@dataclass(frozen=True)
class BladeElementModel:
    """The strip model of a vehicle's wing pair, with symbolic averages and Jacobians.

    Parameters
    ----------
    vehicle : Vehicle
    n_strips : int — spanwise strips per wing (Gauss–Jacobi; ≥ 4).  Any n_strips ≥ 4 gives
        the hover wrench and its derivatives exactly (the strips match r̂1..r̂3); away from
        hover 4 and 6 strips differ by < 1e-4 (benchmarks/stroke_resolved.py).
    points_per_halfstroke : int — Gauss–Legendre nodes per half-stroke for cycle averages.
        24 (default) puts hover derivatives and trim within ~1e-9 of converged.  Away from
        hover the integrand has kinks where the flow over a strip reverses near the stroke
        reversals, so convergence there is algebraic: 12 nodes keep the averaged wrench
        within ~2e-5 of the weight of a 48-node average at perturbations of 0.1 U and
        0.1 rad per beat; the averaged closed-loop fidelity uses 7, defect-corrected at
        the trim, which keep its response within 1% of 48 nodes
        (:data:`mavctl.simulators.AVERAGED_POINTS_PER_HALFSTROKE` has the study)
    neglect_base_translation : bool — drop ω × (0, 0, l1) from the strip velocity (the paper)
    force_model : str — "normal" (default, matches the closed forms) or "lift-drag"
    """

    vehicle: Vehicle
    n_strips: int = 4
    points_per_halfstroke: int = 24
    neglect_base_translation: bool = False
    force_model: str = "normal"

    def __post_init__(self):
        if self.force_model not in FORCE_MODELS:
            raise ArgumentError(f"force_model {self.force_model!r} is not known (allowed: {', '.join(FORCE_MODELS)})")
        if self.n_strips < 4:
            raise ArgumentError(f"need at least 4 strips to match three area moments exactly, got {self.n_strips}")
        if self.points_per_halfstroke < 2:
            raise ArgumentError(f"points_per_halfstroke must be >= 2, got {self.points_per_halfstroke}")

    @cached_property
    def strips(self) -> Strips:
        return strips(self.vehicle, self.n_strips)

    def _options(self) -> dict:
        return dict(wing_base_height=self.vehicle.wing_base_height, air_density=self.vehicle.air_density,
                    neglect_base_translation=self.neglect_base_translation, force_model=self.force_model)

    def _wing(self, phase, nu, wing, n, s, down=None):
        return wing_wrench(phase, nu, wing, n, s, self.strips.radii, self.strips.areas, down=down, **self._options())

    def _instantaneous_total(self, phase, nu, x, halfstroke_phase=None):
        k = kinematics_from_vector(x)
        total = [0] * 6
        for _side, s, wing in k.wings():
            down = None if halfstroke_phase is None else halfstroke_phase < wing.split_cycle
            part = self._wing(phase, [nu[i] for i in range(6)], wing, k.flap_frequency, s, down)
            total = [a + b for a, b in zip(total, part)]
        return ca.vertcat(*total)

    @_shared_between_equal_models
    def instantaneous(self) -> ca.Function:
        """CasADi ``wrench(phase, velocity[6], params[9]) -> [6]`` at one phase of the beat."""
        phase, nu, x = ca.SX.sym("phase"), ca.SX.sym("velocity", 6), ca.SX.sym("params", len(PARAMETERS))
        return ca.Function("instantaneous_wrench", [phase, nu, x], [self._instantaneous_total(phase, nu, x)],
                           ["phase", "velocity", "params"], ["wrench"])

    @_shared_between_equal_models
    def instantaneous_on_halfstroke(self) -> ca.Function:
        """CasADi ``wrench(phase, halfstroke_phase, velocity[6], params[9]) -> [6]``: the
        instantaneous wrench with each wing on the half-stroke that ``halfstroke_phase`` is
        in, continued smoothly past its reversal (:func:`mavctl.kinematics.stroke_phase_angle`).
        An integration step that takes its midpoint here keeps one half-stroke throughout,
        so a reversal on a step boundary is taken from the side the step integrates and a
        round-off change of the split cycle cannot flip it."""
        phase, half = ca.SX.sym("phase"), ca.SX.sym("halfstroke_phase")
        nu, x = ca.SX.sym("velocity", 6), ca.SX.sym("params", len(PARAMETERS))
        return ca.Function("instantaneous_wrench_on_halfstroke", [phase, half, nu, x],
                           [self._instantaneous_total(phase, nu, x, half)],
                           ["phase", "halfstroke_phase", "velocity", "params"], ["wrench"])

    @_shared_between_equal_models
    def averaged(self) -> ca.Function:
        """CasADi ``wrench(velocity[6], params[9]) -> [6]``: the cycle average.

        Each wing is averaged over its own beat with Gauss–Legendre nodes on each
        half-stroke placed at t̂ = σ·x and σ + (1 − σ)·x, so the split cycle σ enters the
        nodes symbolically and derivatives with respect to it are exact.
        """
        nu = ca.SX.sym("velocity", 6)
        x = ca.SX.sym("params", len(PARAMETERS))
        k = kinematics_from_vector(x)
        g01, w01 = unit_gauss_legendre(self.points_per_halfstroke)
        velocity = [nu[i] for i in range(6)]
        total = [0] * 6
        for _side, s, wing in k.wings():
            sig = wing.split_cycle
            # t̂ = σ·x on the downstroke, σ + (1 − σ)·x on the upstroke: θ = π·x and π + π·x
            halves = ((True, 0.0, math.pi / sig, sig), (False, math.pi, math.pi / (1 - sig), 1 - sig))
            for xk, wk in zip(g01, w01):
                for down, theta0, rate, share in halves:
                    part = stroke_wrench(theta0 + math.pi * float(xk), rate, down, velocity, wing, k.flap_frequency,
                                         s, self.strips.radii, self.strips.areas, **self._options())
                    total = [a + (share * float(wk)) * b for a, b in zip(total, part)]
        return ca.Function("averaged_wrench", [nu, x], [ca.vertcat(*total)], ["velocity", "params"], ["wrench"])

    @_shared_between_equal_models
    def averaged_jacobians(self) -> ca.Function:
        """CasADi ``(velocity, params) -> (wrench, ∂wrench/∂velocity [6×6], ∂wrench/∂params [6×9])``."""
        nu = ca.SX.sym("velocity", 6)
        x = ca.SX.sym("params", len(PARAMETERS))
        f = self.averaged(nu, x)
        return ca.Function("averaged_jacobians", [nu, x], [f, ca.jacobian(f, nu), ca.jacobian(f, x)],
                           ["velocity", "params"], ["wrench", "d_velocity", "d_params"])

    # -- numeric conveniences ---------------------------------------------------------
    def mean_wrench(self, kinematics: kin.Kinematics, velocity=(0, 0, 0, 0, 0, 0)) -> np.ndarray:
        """Cycle-averaged (X, Y, Z, L, M, N) [N, N·m]."""
        return np.array(self.averaged(np.asarray(velocity, float), parameter_vector(kinematics))).ravel()

    def wrench(self, phase: float, kinematics: kin.Kinematics, velocity=(0, 0, 0, 0, 0, 0)) -> np.ndarray:
        """Instantaneous (X, Y, Z, L, M, N) at phase t̂ [N, N·m]."""
        return np.array(self.instantaneous(phase, np.asarray(velocity, float), parameter_vector(kinematics))).ravel()

    def stability_jacobian(self, kinematics: kin.Kinematics, velocity=(0, 0, 0, 0, 0, 0)) -> np.ndarray:
        """∂(X, Y, Z, L, M, N)/∂(u, v, w, p, q, r) of the cycle average, exact, SI (6×6)."""
        _f, J, _P = self.averaged_jacobians(np.asarray(velocity, float), parameter_vector(kinematics))
        return np.array(J)

    def parameter_jacobian(self, kinematics: kin.Kinematics, velocity=(0, 0, 0, 0, 0, 0)) -> np.ndarray:
        """∂(X, Y, Z, L, M, N)/∂(:data:`PARAMETERS`) of the cycle average, exact, SI (6×9)."""
        _f, _J, P = self.averaged_jacobians(np.asarray(velocity, float), parameter_vector(kinematics))
        return np.array(P)
