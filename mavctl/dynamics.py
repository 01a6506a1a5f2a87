"""Nonlinear 6-DOF rigid-body dynamics with flapping-wing aerodynamics and wind.

The 12 states of conventions §5, ``u v w p q r phi_b theta_b psi_b x y z``::

    m (ν̇ + ω × ν) = F_aero(ν − Rᵀ w, ω) + m Rᵀ (0, 0, −g)        (eqs. 24a–c)
    J ω̇ + ω × J ω = M_aero(ν − Rᵀ w, ω)                          (eqs. 24d–f)
    Euler rates (Z-Y-X):  φ̇ = p + (q sin φ + r cos φ) tan θ,  θ̇ = q cos φ − r sin φ,
                          ψ̇ = (q sin φ + r cos φ) / cos θ          (eqs. 24g–h and ψ)
    (ẋ, ẏ, ż) = R ν       (world frame, z up)

with R = Rz(ψ) Ry(θ) Rx(φ) (body → world), ν = (u, v, w) the body velocity over ground,
and w = (w_x, w_y, w_z) the wind velocity in the world frame, so gusts act through the
airspeed.  The aerodynamic wrench is either (a) cycle-averaged
(:class:`AveragedDynamics`) or (b) resolved within the wingbeat, time-periodic
(:class:`ResolvedDynamics`).  Both integrate one wingbeat at a time, as the control
is held for a beat.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import casadi as ca
import numpy as np

from . import _ops
from . import blade_element as be
from .signals import STATES
from .vehicle import Vehicle

N_STATES = len(STATES)


def rotation_body_to_world(phi, theta, psi):
    """R = Rz(ψ)·Ry(θ)·Rx(φ) as a 3×3 nested tuple (numpy or CasADi entries)."""
    cf, sf = _ops.cos(phi), _ops.sin(phi)
    ct, st = _ops.cos(theta), _ops.sin(theta)
    cp, sp = _ops.cos(psi), _ops.sin(psi)
    return ((ct * cp, sf * st * cp - cf * sp, cf * st * cp + sf * sp),
            (ct * sp, sf * st * sp + cf * cp, cf * st * sp - sf * cp),
            (-st, sf * ct, cf * ct))


def airspeed(x, wind):
    """(u, v, w, p, q, r) of the body relative to the air: ν − Rᵀ·wind, and ω."""
    R = rotation_body_to_world(x[6], x[7], x[8])
    rel = [x[i] - sum(R[j][i] * wind[j] for j in range(3)) for i in range(3)]
    return [rel[0], rel[1], rel[2], x[3], x[4], x[5]]


def rigid_body_rhs(x, wrench, vehicle: Vehicle):
    """ẋ (12 entries) for state ``x`` and aerodynamic ``wrench`` (X, Y, Z, L, M, N) in body axes."""
    u, v, w, p, q, r, phi, theta, psi = (x[i] for i in range(9))
    m, g = vehicle.mass, vehicle.gravity
    X, Y, Z, L, M, N = (wrench[i] for i in range(6))
    R = rotation_body_to_world(phi, theta, psi)
    gb = [-g * R[2][i] for i in range(3)]  # Rᵀ (0, 0, −g)
    udot = X / m + gb[0] - (q * w - r * v)
    vdot = Y / m + gb[1] - (r * u - p * w)
    wdot = Z / m + gb[2] - (p * v - q * u)
    Ixx, Iyy, Izz, Ixz = vehicle.Ixx, vehicle.Iyy, vehicle.Izz, vehicle.Ixz
    # J ω̇ = M − ω × Jω with J = [[Ixx,0,−Ixz],[0,Iyy,0],[−Ixz,0,Izz]]
    hx, hy, hz = Ixx * p - Ixz * r, Iyy * q, Izz * r - Ixz * p
    tx = L - (q * hz - r * hy)
    ty = M - (r * hx - p * hz)
    tz = N - (p * hy - q * hx)
    D = Ixx * Izz - Ixz**2
    pdot = (Izz * tx + Ixz * tz) / D
    qdot = ty / Iyy
    rdot = (Ixz * tx + Ixx * tz) / D
    sf, cf = _ops.sin(phi), _ops.cos(phi)
    phidot = p + (q * sf + r * cf) * _ops.tan(theta)
    thetadot = q * cf - r * sf
    psidot = (q * sf + r * cf) / _ops.cos(theta)
    pos = [sum(R[i][j] * x[j] for j in range(3)) for i in range(3)]
    return [udot, vdot, wdot, pdot, qdot, rdot, phidot, thetadot, psidot, *pos]


def _symbols():
    """Symbols of the state, the kinematic parameters and the wind."""
    return ca.SX.sym("x", N_STATES), ca.SX.sym("params", len(be.PARAMETERS)), ca.SX.sym("wind", 3)


def _symbolic_xdot(vehicle: Vehicle, x, wind, wrench_of_airspeed):
    """ẋ of :func:`rigid_body_rhs` with the wrench a function of the airspeed (ν − Rᵀw, ω)."""
    xs = [x[i] for i in range(N_STATES)]
    nu = ca.vertcat(*airspeed(xs, [wind[i] for i in range(3)]))
    return ca.vertcat(*rigid_body_rhs(xs, wrench_of_airspeed(nu), vehicle))


def _rk4(f, x, h):
    k1 = f(x, 0.0)
    k2 = f(x + 0.5 * h * k1, 0.5)
    k3 = f(x + 0.5 * h * k2, 0.5)
    k4 = f(x + h * k3, 1.0)
    return x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)


#: the largest |λ|·h of an averaged-model RK4 step (:func:`steps_for`)
AVERAGED_STEP_LIMIT = 0.75


def steps_for(A: np.ndarray, flap_frequency: float) -> int:
    """RK4 steps per beat for the averaged model of a vehicle whose hover matrix is ``A``:
    the fewest with |λ|max·h ≤ :data:`AVERAGED_STEP_LIMIT` (h = 1/(n·steps)).  The fruit
    fly (|λ|max/n = 0.70), stalk-eyed fly and bumblebee take 1, the hawkmoth (1.28) 2:
    20 open-loop beats from 0.1 U / 0.1 rad stay within 2e-4 (relative) of 2 steps
    per beat (``benchmarks/averaged.py``)."""
    fastest = float(np.max(np.abs(np.linalg.eigvals(A)))) / flap_frequency
    return max(1, int(np.ceil(fastest / AVERAGED_STEP_LIMIT - 1e-12)))


def hover_defect(model: be.BladeElementModel, reference: be.BladeElementModel, params) -> np.ndarray:
    """f_model(0, params, 0) − f_reference(0, params, 0) [12]: how far the cycle-averaged ẋ
    of ``model`` at hover (zero state and wind) is from that of ``reference`` (same vehicle),
    e.g. a coarse quadrature's error at the reference's trim.  Only the six velocity and rate
    entries can be non-zero.  :class:`AveragedDynamics` with ``rhs_offset`` = this has, at
    ``params``, the reference's hover ẋ to round-off: its trim is then the equilibrium."""
    x = np.zeros(N_STATES)

    def xdot(m: be.BladeElementModel) -> np.ndarray:
        return np.array(rigid_body_rhs(x, np.array(m.averaged(np.zeros(6), params)).ravel(), m.vehicle), float)

    return xdot(model) - xdot(reference)


@dataclass(frozen=True)
class _WingbeatDynamics:
    """What both models share: a blade-element model and its vehicle."""

    model: be.BladeElementModel

    @property
    def vehicle(self) -> Vehicle:
        return self.model.vehicle


@dataclass(frozen=True)
class AveragedDynamics(_WingbeatDynamics):
    """Model (a): the cycle-averaged wrench of a blade-element model.

    ``rhs(x[12], params[9], wind[3]) -> ẋ[12]`` is a CasADi function (less ``rhs_offset``,
    where given: the defect correction of a coarse average, :func:`hover_defect`); ``beat(x,
    params, wind) -> x`` integrates one wingbeat (duration 1/n) with ``steps_per_beat`` RK4 steps
    (2 by default: 20 beats from a 0.05 rad / 0.05 m/s perturbation of the fruit fly end
    within 5e-6, relative, of 8 steps per beat; :func:`steps_for` picks the fewest that
    keep the fastest mode well resolved).
    """

    steps_per_beat: int = 2
    #: a constant [12] subtracted from ẋ, or None: the defect correction of a coarse
    #: average (:func:`hover_defect`), which puts the hover back on a reference's trim
    rhs_offset: tuple[float, ...] | None = None

    @cached_property
    def rhs(self) -> ca.Function:
        x, params, wind = _symbols()
        xdot = _symbolic_xdot(self.vehicle, x, wind, lambda nu: self.model.averaged(nu, params))
        if self.rhs_offset is not None:
            # only the non-zero entries: a zero would add an instruction per stage
            xdot = ca.vertcat(*[xdot[i] - c if c != 0.0 else xdot[i] for i, c in enumerate(self.rhs_offset)])
        return ca.Function("averaged_rhs", [x, params, wind], [xdot], ["x", "params", "wind"], ["xdot"])

    @cached_property
    def beat(self) -> ca.Function:
        """The one-beat map as one expanded SX graph (no MX calls between the stages)."""
        x, params, wind = _symbols()
        h = 1.0 / (params[0] * self.steps_per_beat)
        f = lambda xx, _frac: self.rhs(xx, params, wind)  # noqa: E731
        xk = x
        for _ in range(self.steps_per_beat):
            xk = _rk4(f, xk, h)
        # the stages repeat the state-independent kinematics of every node (stroke angle,
        # rate, angle of attack and their trig): common-subexpression elimination computes
        # them once a beat (CasADi >= 3.6; the same values, fewer instructions)
        if hasattr(ca, "cse"):
            xk = ca.cse(xk)
        return ca.Function("averaged_beat", [x, params, wind], [xk], ["x", "params", "wind"], ["x_next"])

    def linearize(self, params: np.ndarray, x0: np.ndarray | None = None) -> np.ndarray:
        """∂ẋ/∂x at ``x0`` (default hover) for kinematic parameters ``params``, no wind."""
        x = ca.SX.sym("x", N_STATES)
        J = ca.Function("A", [x], [ca.jacobian(self.rhs(x, params, np.zeros(3)), x)])
        return np.array(J(np.zeros(N_STATES) if x0 is None else x0))


@dataclass(frozen=True)
class ResolvedDynamics(_WingbeatDynamics):
    """Model (b): the instantaneous, time-periodic wrench of a blade-element model.

    ``rhs(x[12], phase, params[9], wind[3]) -> ẋ[12]``.  ``beat(x, params, wind) ->
    (x_next, x_mean)`` integrates one wingbeat with ``steps_per_beat`` RK4 steps in phase
    (dx/dt̂ = ẋ/n, so a beat is t̂ ∈ [0, 1) whatever n is) and also returns the state
    averaged over the beat (trapezoidal), for comparison with the averaged model.  Note
    that the hover is a periodic orbit, not a point: a beat started from the all-zero
    state is off it (the orbit starts at a pitch rate of several rad/s);
    :func:`mavctl.simulators.periodic_orbit` finds it.

    Resolution: ``steps_per_beat=18`` with ``BladeElementModel(vehicle, n_strips=4)`` keeps
    the wingbeat-averaged response of the fruit fly within 1% of a 4x finer run (16 strips,
    72 steps) over 20-30 open-loop beats from the periodic hover (pitch, body-velocity and
    control-input perturbations; ``benchmarks/stroke_resolved.py`` has the study and the
    speed).  The error is set by the steps: any n_strips >= 4 gives the hover wrench
    exactly (the strips match r̂1..r̂3), and more strips change the response by < 1e-4.
    Keep ``steps_per_beat`` even so that the reversals of a symmetric stroke (t̂ = 0, 0.5)
    fall on step boundaries; odd values are several times less accurate.  Each step keeps
    each wing's half-stroke of its midpoint (:attr:`rhs_on_halfstroke`), so a reversal on a
    step boundary is integrated from the side of the step, whatever the last bits of σ.
    """

    steps_per_beat: int = 18

    @cached_property
    def rhs(self) -> ca.Function:
        x, params, wind = _symbols()
        phase = ca.SX.sym("phase")
        xdot = _symbolic_xdot(self.vehicle, x, wind, lambda nu: self.model.instantaneous(phase, nu, params))
        return ca.Function("resolved_rhs", [x, phase, params, wind], [xdot],
                           ["x", "phase", "params", "wind"], ["xdot"])

    @cached_property
    def step(self) -> ca.Function:
        """One RK4 step in phase: (x, phase0, params, wind) -> (x_next).

        Each wing keeps, over the whole step, the half-stroke that the step's midpoint is
        in (:attr:`mavctl.blade_element.BladeElementModel.instantaneous_on_halfstroke`):
        a reversal on a step boundary is integrated from its own side, and a round-off
        change of the split cycle there changes the step by round-off, not by a jump."""
        x = ca.SX.sym("x", N_STATES)
        t0 = ca.SX.sym("phase0")
        params = ca.SX.sym("params", len(be.PARAMETERS))
        wind = ca.SX.sym("wind", 3)
        h = 1.0 / self.steps_per_beat
        f = lambda xx, frac: self.rhs_on_halfstroke(xx, t0 + frac * h, t0 + 0.5 * h, params, wind) / params[0]  # noqa: E731
        return ca.Function("resolved_step", [x, t0, params, wind], [_rk4(f, x, h)])

    @cached_property
    def rhs_on_halfstroke(self) -> ca.Function:
        """``rhs(x[12], phase, halfstroke_phase, params[9], wind[3]) -> ẋ[12]``: :attr:`rhs` with
        each wing on the half-stroke that ``halfstroke_phase`` is in (continued smoothly past
        its reversal), what one integration step evaluates at all its stages."""
        x, params, wind = _symbols()
        phase, half = ca.SX.sym("phase"), ca.SX.sym("halfstroke_phase")
        wrench = self.model.instantaneous_on_halfstroke
        xdot = _symbolic_xdot(self.vehicle, x, wind, lambda nu: wrench(phase, half, nu, params))
        return ca.Function("resolved_rhs_on_halfstroke", [x, phase, half, params, wind], [xdot],
                           ["x", "phase", "halfstroke_phase", "params", "wind"], ["xdot"])

    @cached_property
    def beat(self) -> ca.Function:
        M = self.steps_per_beat
        x = ca.MX.sym("x", N_STATES)
        params = ca.MX.sym("params", len(be.PARAMETERS))
        wind = ca.MX.sym("wind", 3)
        phases = np.arange(M) / M
        acc = self.step.mapaccum("resolved_steps", M)
        traj = acc(x, ca.DM(phases).T, ca.repmat(params, 1, M), ca.repmat(wind, 1, M))
        x_next = traj[:, -1]
        # trapezoidal mean of the state over the beat: nodes x0, x1 … xM
        x_mean = (0.5 * x + ca.sum2(traj[:, :-1]) + 0.5 * x_next) / M
        return ca.Function("resolved_beat", [x, params, wind], [x_next, x_mean],
                           ["x", "params", "wind"], ["x_next", "x_mean"])

