"""The NMPC's prediction: the aerodynamic wrench (quadratic Taylor model or coarse cycle
average) and one sample of the nonlinear averaged 6-DOF model (see :mod:`mavctl.controllers.nmpc`)."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import casadi as ca
import numpy as np
import scipy.linalg

from ... import blade_element as be
from ...dynamics import rigid_body_rhs
from ...errors import ArgumentError, SpecFileError
from ...frames import to_heading_frame
from ...plant import Plant, mixer_matrix
from ...scales import state_scales
from ...signals import STATES
from ...vehicle import Vehicle
from ..spec import ControllerSpec

INTEGRATORS: tuple[str, ...] = ("exponential-euler", "exponential-rk2", "rk4")
WRENCH_MODELS: tuple[str, ...] = ("quadratic", "averaged")

#: States bounded by ``[nmpc] attitude_bound``.
BOUNDED: tuple[str, ...] = ("phi_b", "theta_b")

N_STATES = len(STATES)


# -- the prediction wrench ----------------------------------------------------------------

def taylor_scales(plant: Plant) -> np.ndarray:
    """Typical magnitudes of (u, v, w, p, q, r, inputs): U, n [rad/s] and the input half ranges."""
    half = 0.5 * (plant.limits.upper - plant.limits.lower)
    return np.concatenate([state_scales(plant.vehicle, plant.flap_frequency)[:6], half])


@dataclass(frozen=True)
class QuadraticWrench:
    """W(z) = W₀ + J z + ½ (zᵀ H_i z)_i, z = (airspeed (6), input perturbations (m)), SI.

    W0 : (6,) [N, N·m];  J : (6, 6 + m);  H : (6, 6 + m, 6 + m), symmetric in the last two axes
    """

    W0: np.ndarray
    J: np.ndarray
    H: np.ndarray

    def __call__(self, velocity, delta):
        """The wrench (6) for airspeed ``velocity`` (6) and inputs ``delta`` (m): numpy or CasADi."""
        if isinstance(velocity, (ca.SX, ca.MX)) or isinstance(delta, (ca.SX, ca.MX)):
            z = ca.vertcat(velocity, delta)
            out = [self.W0[i] + ca.dot(ca.DM(self.J[i]), z) + 0.5 * ca.bilin(ca.DM(ca.sparsify(ca.DM(self.H[i]))), z, z)
                   for i in range(6)]
            return ca.vertcat(*out)
        z = np.concatenate([np.asarray(velocity, float), np.asarray(delta, float)])
        return self.W0 + self.J @ z + 0.5 * np.einsum("ijk,j,k->i", self.H, z, z)


def quadratic_wrench(plant: Plant, relative_step: float = 1e-4) -> QuadraticWrench:
    """Second-order Taylor model of ``plant.model``'s cycle average about hover at the plant's trim.

    W₀ and J from the exact CasADi Jacobian; H by central differences of that Jacobian
    with steps ``relative_step`` × (U, n, input half range).  Entries below 1e-12 of the
    largest (scaled) are round-off of the exact zeros of the left–right symmetry and dropped.
    """
    p0 = plant.trim_params
    M = mixer_matrix(plant.inputs)
    nz = 6 + len(plant.inputs)
    scale = taylor_scales(plant)

    def jac(z):
        f, Jv, Pp = plant.model.averaged_jacobians(z[:6], p0 + M @ z[6:])
        return np.array(f).ravel(), np.hstack([np.array(Jv), np.array(Pp) @ M])

    W0, J = jac(np.zeros(nz))
    H = np.zeros((6, nz, nz))
    for k in range(nz):
        h = relative_step * scale[k]
        dz = np.zeros(nz)
        dz[k] = h
        H[:, :, k] = (jac(dz)[1] - jac(-dz)[1]) / (2 * h)
    H = 0.5 * (H + H.transpose(0, 2, 1))
    # round-off of exact zeros, judged per output in scaled variables
    for i in range(6):
        Hs = H[i] * scale[:, None] * scale[None, :]
        Js = J[i] * scale
        big = max(np.abs(Hs).max(), np.abs(Js).max(), abs(W0[i]))
        H[i][np.abs(Hs) < 1e-12 * big] = 0.0
        J[i][np.abs(Js) < 1e-12 * big] = 0.0
    return QuadraticWrench(W0=W0, J=J, H=H)


def averaged_wrench(plant: Plant, n_strips: int, points_per_halfstroke: int) -> ca.Function:
    """The cycle average on a (coarser) strip model plus the constant that restores the plant's trim.

    ``(velocity[6], delta[m]) -> wrench[6]``, SI.
    """
    model = be.BladeElementModel(plant.vehicle, n_strips=n_strips, points_per_halfstroke=points_per_halfstroke)
    p0 = plant.trim_params
    M = mixer_matrix(plant.inputs)
    offset = (np.array(plant.model.averaged(np.zeros(6), p0)).ravel()
              - np.array(model.averaged(np.zeros(6), p0)).ravel())
    nu = ca.SX.sym("velocity", 6)
    d = ca.SX.sym("delta", len(plant.inputs))
    return ca.Function("averaged_wrench", [nu, d], [model.averaged(nu, p0 + ca.mtimes(ca.DM(M), d)) + offset],
                       ["velocity", "delta"], ["wrench"])


# -- the prediction model -----------------------------------------------------------------

def _jacobians_at_hover(fn: ca.Function, n_inputs: int) -> tuple[np.ndarray, np.ndarray]:
    """(∂fn/∂x, ∂fn/∂u) of ``fn(x[12], u[m])`` at x = 0, u = 0."""
    x = ca.SX.sym("x", N_STATES)
    u = ca.SX.sym("u", n_inputs)
    y = fn(x, u)
    A, B = ca.Function("jacobians", [x, u], [ca.jacobian(y, x), ca.jacobian(y, u)])(np.zeros(N_STATES),
                                                                                   np.zeros(n_inputs))
    return np.array(A), np.array(B)


def _phi_matrices(A: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """(h φ₁(hA), h φ₂(hA)) from one matrix exponential (φ₁(z) = (eᶻ − 1)/z, φ₂ = (eᶻ − 1 − z)/z²)."""
    n = A.shape[0]
    M = np.zeros((3 * n, 3 * n))
    M[:n, :n] = A * h
    M[:n, n:2 * n] = np.eye(n)
    M[n:2 * n, 2 * n:] = np.eye(n)
    E = scipy.linalg.expm(M)
    return E[:n, n:2 * n] * h, E[:n, 2 * n:] * h


@dataclass(frozen=True)
class PredictionModel:
    """One sample of the nonlinear averaged 6-DOF hover model, as CasADi SX functions.

    vehicle : Vehicle
    inputs : tuple[str] — the plant's inputs (perturbations from trim)
    wrench : Function (velocity[6], delta[m]) -> wrench[6] — the aerodynamic model, SI
    dt : float — sample time [s]; the inputs are held over it
    integrator : str — one of :data:`INTEGRATORS`
    substeps : int — integrator steps per sample
    description : str
    """

    vehicle: Vehicle
    inputs: tuple[str, ...]
    wrench: ca.Function
    dt: float
    integrator: str = "exponential-euler"
    substeps: int = 1
    description: str = ""

    @property
    def n_inputs(self) -> int:
        return len(self.inputs)

    @cached_property
    def rhs(self) -> ca.Function:
        """ẋ (12) for state ``x`` (12, perturbation from hover = the state) and inputs ``u``, no wind."""
        x = ca.SX.sym("x", N_STATES)
        u = ca.SX.sym("u", self.n_inputs)
        xs = [x[i] for i in range(N_STATES)]
        W = self.wrench(x[0:6], u)   # airspeed = (ν, ω) without wind
        return ca.Function("prediction_rhs", [x, u], [ca.vertcat(*rigid_body_rhs(xs, W, self.vehicle))],
                           ["x", "u"], ["xdot"])

    @cached_property
    def continuous_jacobians(self) -> tuple[np.ndarray, np.ndarray]:
        """(∂ẋ/∂x, ∂ẋ/∂u) at hover."""
        return _jacobians_at_hover(self.rhs, self.n_inputs)

    @cached_property
    def step(self) -> ca.Function:
        """``(x[12], u[m]) -> x_next[12]``: one sample."""
        if self.integrator not in INTEGRATORS:
            raise ArgumentError(f"integrator {self.integrator!r} is not known (allowed: {', '.join(INTEGRATORS)})")
        x = ca.SX.sym("x", N_STATES)
        u = ca.SX.sym("u", self.n_inputs)
        h = self.dt / self.substeps
        f = lambda xx: self.rhs(xx, u)  # noqa: E731
        A = self.continuous_jacobians[0]
        P1, P2 = _phi_matrices(A, h)
        P1, P2, Ad = ca.DM(P1), ca.DM(P2), ca.DM(A)
        xk = x
        for _ in range(self.substeps):
            if self.integrator == "rk4":
                k1 = f(xk)
                k2 = f(xk + 0.5 * h * k1)
                k3 = f(xk + 0.5 * h * k2)
                k4 = f(xk + h * k3)
                xk = xk + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
            elif self.integrator == "exponential-euler":
                xk = xk + ca.mtimes(P1, f(xk))
            else:  # exponential-rk2 (ETD2RK): a = x + Φ₁ f(x); x⁺ = a + Φ₂ (N(a) − N(x)), N = f − A x
                fx = f(xk)
                a = xk + ca.mtimes(P1, fx)
                xk = a + ca.mtimes(P2, f(a) - ca.mtimes(Ad, a) - fx + ca.mtimes(Ad, xk))
        raw = ca.Function("prediction_step_at_zero_heading", [x, u], [xk])
        # The hover dynamics are invariant to the heading: step the state turned to ψ_b = 0
        # (positions by Rz(−ψ_b)) and turn the result back.  This keeps the exponential
        # schemes, whose Φ holds the kinematics (ẋ, ẏ) = Rz(ψ_b)(…) linearized at ψ_b = 0,
        # exactly heading-equivariant (RK4 is anyway).
        ix, iy, ipsi = STATES.index("x"), STATES.index("y"), STATES.index("psi_b")
        psi = x[ipsi]
        c, s_ = ca.cos(psi), ca.sin(psi)
        x0 = ca.vertcat(x)
        x0[ipsi] = 0
        x0[ix], x0[iy] = to_heading_frame(x[ix], x[iy], psi)
        y = raw(x0, u)
        out = ca.vertcat(y)
        out[ipsi] = y[ipsi] + psi
        out[ix], out[iy] = c * y[ix] - s_ * y[iy], s_ * y[ix] + c * y[iy]
        return ca.Function("prediction_step", [x, u], [out], ["x", "u"], ["x_next"])

    def linearize(self) -> tuple[np.ndarray, np.ndarray]:
        """(A_d, B_d) of :attr:`step` at hover."""
        return _jacobians_at_hover(self.step, self.n_inputs)


def prediction_model(plant: Plant, spec: ControllerSpec) -> PredictionModel:
    """The prediction model that ``[nmpc]`` of ``spec`` asks for, on ``plant``'s vehicle and trim."""
    nm = spec.nmpc
    dt = spec.sample_wingbeats * plant.dt
    kind = nm.wrench_model
    if kind == "quadratic":
        q = quadratic_wrench(plant)
        nu = ca.SX.sym("velocity", 6)
        d = ca.SX.sym("delta", len(plant.inputs))
        wrench = ca.Function("quadratic_wrench", [nu, d], [q(nu, d)], ["velocity", "delta"], ["wrench"])
        m = plant.model
        what = (f"quadratic Taylor model of the cycle-averaged wrench of BladeElementModel(n_strips={m.n_strips}, "
                f"points_per_halfstroke={m.points_per_halfstroke}) about hover")
    elif kind == "averaged":
        wrench = averaged_wrench(plant, nm.n_strips, nm.points_per_halfstroke)
        what = (f"cycle-averaged wrench of BladeElementModel(n_strips={nm.n_strips}, "
                f"points_per_halfstroke={nm.points_per_halfstroke}) + constant offset to the plant's hover wrench")
    else:  # pragma: no cover - the schema restricts the choices
        raise SpecFileError(f"{spec.path}: nmpc.wrench_model: {kind!r} is not known "
                            f"(allowed: {', '.join(WRENCH_MODELS)})")
    desc = f"{what}; exact rigid body; {nm.integrator} x {nm.substeps} per sample of {dt:.6g} s"
    return PredictionModel(vehicle=plant.vehicle, inputs=tuple(plant.inputs), wrench=wrench, dt=dt,
                           integrator=nm.integrator, substeps=nm.substeps, description=desc)
