"""Nonlinear MPC (CasADi) on the nonlinear cycle-averaged 6-DOF model.

Prediction model
----------------
The rigid body is exact: :func:`mavctl.dynamics.rigid_body_rhs` (gravity through the
Euler angles, Coriolis terms, Z-Y-X Euler rates, world-frame position), no wind (the
controller does not know it; integral action removes its steady part).  The
aerodynamic wrench is the cycle average of the blade-element model, in one of two forms
(``[nmpc] wrench_model``):

``"quadratic"`` (default) — the stated approximation
    the second-order Taylor expansion about hover of the *plant's own* cycle average
    (``plant.model``: the ``BladeElementModel`` defaults, 4 strips × 24 nodes per
    half-stroke at the time of writing) in the ten variables airspeed (u, v, w, p, q, r)
    and inputs, ``W(z) = W₀ + J z + ½ (zᵀ H_i z)_i``.  W₀ and J are exact (CasADi
    Jacobians); H by central differences of the exact Jacobian (steps 1e-4 of U, n and
    the input half ranges; relative error ~1e-8).  At hover the prediction model
    therefore has the plant's trim (u = 0 is an equilibrium: no offset, no re-trim) and
    exactly the plant's linearisation.
``"averaged"``
    the cycle average itself on ``BladeElementModel(vehicle, n_strips,
    points_per_halfstroke)`` of ``[nmpc]``, plus the constant wrench
    ``W_plant(hover, trim) − W_coarse(hover, trim)`` so that the plant's trim is the
    prediction model's equilibrium too (a coarse average misses the weight: 4 nodes per
    half-stroke give +4.0 % lift, 3 give −5.1 %, 6 give +0.04 %, 8 −0.007 %, for every
    vehicle).  At the plant's resolution this is the exact averaged wrench.

How close, all four vehicles (``python benchmarks/nmpc_bench.py --accuracy``; "box" =
the Bryson excursions of ``controllers/nmpc.toml``, 0.1 U, 0.05 rad per beat and the
inputs at 0.5 × their half range; wrench errors are the largest of |ΔX, ΔY, ΔZ|/mg and
|ΔL, ΔM, ΔN|/(mg R), over 200 random points)::

    wrench error vs the plant's average   0.5 box          1 box            2 boxes
    linear (first-order Taylor)           4.3e-3 – 8.5e-3  1.7e-2 – 3.0e-2  6.3e-2 – 1.2e-1
    quadratic (default)                   9.8e-5 – 3.8e-4  8.7e-4 – 2.3e-3  6.3e-3 – 1.8e-2
    averaged, 4 strips × 4 nodes          1.7e-3 – 3.3e-3  3.5e-3 – 6.8e-3  7.1e-3 – 1.5e-2

* ∂W/∂z (scaled by the box, relative Frobenius norm) at hover: quadratic exact (1e-16),
  4 × 4 average 3.1–3.5 % off; at (0.05 U, −0.05 U, 0.05 U, 0.02 n, −0.02 n, 0.02 n,
  inputs at a quarter of their half range): quadratic 0.6–0.9 %, 4 × 4 average 3.2–3.5 %.
* The linearised prediction model (A_d, B_d) per sample: quadratic = the zero-order
  hold of the plant's blade-element (A, B) to 1e-15; 4 × 4 average: A 2.3–3.9 %, B
  1.7–2.5 % off.
* 10-beat predictions along LQR recoveries from φ_b = θ_b = 0.1 rad, against
  ``AveragedDynamics(plant.model, steps_per_beat=8)``, largest state error in boxes:
  default (quadratic, exponential Euler) 4.0e-3 – 1.3e-2; quadratic with rk4 8e-4 –
  3.6e-3, with exponential-rk2 2.7e-3 – 4.3e-3; the 4 × 4 average 2.4e-2 – 1.2e-1; the
  linear model 2.1e-2 – 4.4e-2.

The coarse average (few nodes and strips) is thus no better than the linear model over
the horizon (its derivatives are 3–4 % off) and costs ~5× more per solve (4.4 ms against
0.86 ms, ``benchmarks/nmpc_bench.py --compare``).  The quadratic model's wrench is 13–19×
closer to the plant's than the linear model's at one box, at nearly the cost of a linear
model; over the horizon the first-order error of the exponential Euler step is what is
left for the hawkmoth (1.3e-2; 3.6e-3 with rk4, at 9× the solve time).  The quadratic
model misses the third-order terms (2 boxes: 1–2 % of the weight) and the kinks of the
strip integrand where the flow over a strip reverses near the stroke reversals.

Discretisation (``[nmpc] integrator``, ``substeps`` per sample of ``sample_wingbeats / n``,
the inputs held): ``"exponential-euler"`` (default) x⁺ = x + Φ₁ f(x, u), Φ₁ = ∫₀ʰ e^{As} ds
with A the Jacobian at hover — exact on the linearisation (so the linearised prediction
model is the zero-order hold of the plant's blade-element (A, B)), first order in the
nonlinear remainder, one evaluation of the dynamics per sample; ``"exponential-rk2"``
(Cox–Matthews ETD2RK: two evaluations, second order); ``"rk4"`` (four per substep).  The
step is taken for the state turned to ψ_b = 0 and turned back (the hover dynamics are
heading-invariant; Φ₁ holds the position kinematics linearised at ψ_b = 0), so the
prediction, and the law, are the same at any heading.

Optimal control problem
-----------------------
Multiple shooting over N = ``[nmpc] horizon`` samples, built once as a CasADi SX NLP
(``nlpsol``), in scaled variables (every state and input divided by its Bryson scale,
so Q̃ = I and R̃ = I: the QP is well conditioned although the SI entries span 15
decades)::

    minimise   Σ_{k=0}^{N-1} u_kᵀ R u_k + Σ_{k=1}^{N-1} (ẽ_kᵀ Q ẽ_k + ρ |ε_k|²) + ẽ_Nᵀ P ẽ_N
    subject to x_{k+1} = F(x_k, u_k),  ξ_{k+1} = ξ_k + dt Rz(−ψ_k)(p_k − p_ref)   (x_0, ξ_0 measured)
               lower ≤ u_k ≤ upper
               −b ≤ φ_b,k − b ε_k,φ ≤ b,  −b ≤ θ_b,k − b ε_k,θ ≤ b,          k = 1 … N−1
               |u_k − u_{k−1}| ≤ rate · dt  (u_{−1}: the last input; only with rate_limits)

with ẽ the error the base class feeds its linear law (the horizontal position error in
the frame of the current heading, ξ the integrators), Q, R by Bryson's rule, P the
discrete LQR Riccati solution of the linearised prediction model (terminal cost; so near
hover, with no bound active, the first input is the LQR input −K ẽ₀ and ``K`` of the
controller is that LQR gain), b = ``attitude_bound``, ρ = ``soft_penalty`` and ε the
violation as a fraction of the bound (free, quadratic penalty, as in the linear MPC; the
problem is always feasible).  Integral action: the integrators are states of the
prediction, updated as the base class updates them, so the NMPC's linearisation is the
LQR's design model with integrators.  Rate limits carry the previous input as m more
states.  Variables are ordered stage-wise, [u₀, x₁, u₁ ε₁, …, x_N], constraints [gap₀,
path₀, gap₁, path₁, …], the layout the structure-exploiting solvers (hpipm, fatrop) need.

Solvers (``[nmpc] solver``): ``"sqpmethod"`` with ``qpsol`` "qrqp" (the schema's
default: sparse active set), "hpipm" (``controllers/nmpc.toml``: Riccati interior point on
the stage structure, 10× faster here) or "osqp"; ``"ipopt"``; ``"fatrop"``
(structure-exploiting interior point; exact Hessian only).  A plugin missing from the
installed CasADi is a :class:`~mavctl.errors.SpecFileError` naming it.
``hessian = "gauss-newton"`` (default) uses the objective's Hessian, constant and
positive definite (the objective is quadratic: this drops the constraint curvature);
``"exact"`` the Lagrangian's (sqpmethod regularises it).  ``max_iterations = 1`` with
sqpmethod is the real-time iteration: one QP per sample and the full step (no line search).
Warm start: the previous primal and dual solution shifted by one sample, the LQR input
of the predicted terminal state appended (kept as CasADi DMs: the numpy → DM conversion
costs ~50 µs per vector); cold starts (first sample, after reset or a fallback) start
from the LQR closed-loop rollout of the prediction model.  ``jit = true`` compiles the
NLP's functions with the C compiler (``compiler = "shell"``, -O1, ~7 s per problem, cached
per process by the problem's serialisation; without a working compiler a warning and the
virtual machine).  Solver output is silenced.

Failure: a solve is used when the solver reports success, or — sqpmethod only — it
stopped at its iteration budget or on a vanishing step (:data:`SQP_BUDGET`; every SQP
iterate solves the linearised problem), and its first input is finite and within the
bounds.  Anything else (interior-point solvers stopped early, failed QPs, NaN in the
model far outside its range, solver exceptions) makes the controller fall back to the
LQR law clipped to the input (and rate) limits and cold-start the next sample; ``info``
counts ``solves`` and ``fallbacks`` and keeps ``last_status`` and ``last_iterations``.

Speed (``python benchmarks/nmpc_bench.py``, all four vehicles, 600 closed-loop steps on the
2-core development machine): median ``step()`` 0.86 ms (0.19 fruit-fly wingbeats), p99
1.0 ms with ``controllers/nmpc.toml``; 0.55 ms with ``jit = true``; +0.18 ms with
``rate_limits = true``.  The other variants are timed in that script's docstring.
"""

from __future__ import annotations

import hashlib
import math
import time
import warnings
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import casadi as ca
import numpy as np
import scipy.linalg

from .. import blade_element as be
from ..dynamics import rigid_body_rhs
from ..errors import ArgumentError, SpecFileError
from ..plant import Plant, mixer_matrix
from ..signals import STATES
from ..vehicle import Vehicle
from .base import INTEGRATED, Controller, bryson_weights
from .lqr import lqr_gain
from .spec import ControllerSpec

SOLVERS: tuple[str, ...] = ("sqpmethod", "ipopt", "fatrop")
QP_SOLVERS: tuple[str, ...] = ("qrqp", "hpipm", "osqp")
INTEGRATORS: tuple[str, ...] = ("exponential-euler", "exponential-rk2", "rk4")
WRENCH_MODELS: tuple[str, ...] = ("quadratic", "averaged")

#: sqpmethod statuses whose iterate is used although ``success`` is false: the iteration
#: budget (each SQP iterate solves the linearised problem; max_iterations = 1 is the
#: real-time iteration) and a step below ``min_step_size`` (the QP returns no step: a KKT
#: point to the QP solver's accuracy, which an interior-point QP reaches before tol_pr, tol_du).
SQP_BUDGET: frozenset[str] = frozenset({"Maximum_Iterations_Exceeded", "Search_Direction_Becomes_Too_Small"})

#: States bounded by ``[nmpc] attitude_bound``.
BOUNDED: tuple[str, ...] = ("phi_b", "theta_b")

N_STATES = len(STATES)


# -- the prediction wrench ----------------------------------------------------------------

def taylor_scales(plant: Plant) -> np.ndarray:
    """Typical magnitudes of (u, v, w, p, q, r, inputs): U, n [rad/s] and the input half ranges."""
    v = plant.vehicle
    half = 0.5 * (plant.limits.upper - plant.limits.lower)
    return np.concatenate([[v.mean_flapping_speed] * 3, [plant.flap_frequency] * 3, half])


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
        # schemes, whose Φ holds the kinematics (ẋ, ẏ) = Rz(ψ_b)(…) linearised at ψ_b = 0,
        # exactly heading-equivariant (RK4 is anyway).
        ix, iy, ipsi = STATES.index("x"), STATES.index("y"), STATES.index("psi_b")
        psi = x[ipsi]
        c, s_ = ca.cos(psi), ca.sin(psi)
        x0 = ca.vertcat(x)
        x0[ipsi] = 0
        x0[ix], x0[iy] = c * x[ix] + s_ * x[iy], -s_ * x[ix] + c * x[iy]
        y = raw(x0, u)
        out = ca.vertcat(y)
        out[ipsi] = y[ipsi] + psi
        out[ix], out[iy] = c * y[ix] - s_ * y[iy], s_ * y[ix] + c * y[iy]
        return ca.Function("prediction_step", [x, u], [out], ["x", "u"], ["x_next"])

    def linearise(self) -> tuple[np.ndarray, np.ndarray]:
        """(A_d, B_d) of :attr:`step` at hover."""
        return _jacobians_at_hover(self.step, self.n_inputs)

    def simulate(self, x0: np.ndarray, inputs: np.ndarray) -> np.ndarray:
        """States (len(inputs) + 1, 12) from ``x0`` under the input sequence (K, m)."""
        xs = [np.asarray(x0, float)]
        for u in np.atleast_2d(inputs):
            xs.append(np.array(self.step(xs[-1], u)).ravel())
        return np.array(xs)


def prediction_model(plant: Plant, spec: ControllerSpec) -> PredictionModel:
    """The prediction model that ``[nmpc]`` of ``spec`` asks for, on ``plant``'s vehicle and trim."""
    nm = spec.nmpc
    dt = spec.sample_wingbeats * plant.dt
    kind = nm["wrench_model"]
    if kind == "quadratic":
        q = quadratic_wrench(plant)
        nu = ca.SX.sym("velocity", 6)
        d = ca.SX.sym("delta", len(plant.inputs))
        wrench = ca.Function("quadratic_wrench", [nu, d], [q(nu, d)], ["velocity", "delta"], ["wrench"])
        m = plant.model
        what = (f"quadratic Taylor model of the cycle-averaged wrench of BladeElementModel(n_strips={m.n_strips}, "
                f"points_per_halfstroke={m.points_per_halfstroke}) about hover")
    elif kind == "averaged":
        wrench = averaged_wrench(plant, nm["n_strips"], nm["points_per_halfstroke"])
        what = (f"cycle-averaged wrench of BladeElementModel(n_strips={nm['n_strips']}, "
                f"points_per_halfstroke={nm['points_per_halfstroke']}) + constant offset to the plant's hover wrench")
    else:  # pragma: no cover - the schema restricts the choices
        raise SpecFileError(f"{spec.path}: nmpc.wrench_model: {kind!r} is not known "
                            f"(allowed: {', '.join(WRENCH_MODELS)})")
    desc = f"{what}; exact rigid body; {nm['integrator']} x {nm['substeps']} per sample of {dt:.6g} s"
    return PredictionModel(vehicle=plant.vehicle, inputs=tuple(plant.inputs), wrench=wrench, dt=dt,
                           integrator=nm["integrator"], substeps=nm["substeps"], description=desc)


# -- the optimal control problem ----------------------------------------------------------

@dataclass
class _OCP:
    """The NLP, its solver and the bookkeeping for warm starts (all in scaled variables)."""

    solver: ca.Function
    solver_name: str
    lbx: ca.DM
    ubx: ca.DM
    lbg: ca.DM
    ubg: ca.DM
    x_scale: np.ndarray        # Bryson scales of the prediction's state (12 + 3 integrators + m previous inputs)
    u_scale: np.ndarray        # (m,)
    u0: slice                  # where u_0 sits in the decision vector
    cold_start: ca.Function    # p -> w: the LQR closed-loop rollout of the prediction model
    shift: ca.Function         # (w, lam_x, lam_g, p) -> the same, one sample on, LQR input appended
    n_w: int
    n_g: int
    rate_limits: bool
    jit: bool
    jit_error: str | None = None


_JIT_CACHE: dict[str, ca.Function] = {}


def _quiet_options(name: str, spec: ControllerSpec, horizon: int, layout: dict, hess: ca.Function | None,
                   hess_triu: ca.Function | None) -> dict[str, Any]:
    nm = spec.nmpc
    it = int(nm["max_iterations"])
    tol = float(nm["tolerance"])
    opts: dict[str, Any] = {"print_time": False, "error_on_fail": False, "show_eval_warnings": False}
    if name == "sqpmethod":
        qp = nm["qpsol"]
        if qp == "qrqp":
            qopts: dict[str, Any] = {"print_iter": False, "print_header": False, "print_info": False}
        elif qp == "hpipm":
            qopts = {"N": horizon, "nx": layout["nx"], "nu": layout["nu"] + [0], "ng": layout["ng"],
                     "hpipm": {"mode": "speed_abs", "iter_max": 100}}
        else:  # osqp
            qopts = {"osqp": {"verbose": False, "eps_abs": 1e-9, "eps_rel": 1e-9, "max_iter": 20000, "polish": True},
                     "warm_start_primal": True, "warm_start_dual": True}
        qopts["error_on_fail"] = False
        opts.update(qpsol=qp, qpsol_options=qopts, max_iter=it, print_header=False, print_iteration=False,
                    print_status=False, tol_pr=tol, tol_du=tol)
        if it == 1:
            opts["max_iter_ls"] = 0   # real-time iteration: the full step
        if hess is not None:
            opts["hess_lag"] = hess
        else:
            opts["convexify_strategy"] = "regularize"
    elif name == "ipopt":
        opts["ipopt"] = {"print_level": 0, "sb": "yes", "max_iter": it, "tol": tol, "acceptable_tol": 1e3 * tol,
                         "warm_start_init_point": "yes", "warm_start_bound_push": 1e-9,
                         "warm_start_mult_bound_push": 1e-9, "mu_init": 1e-4}
        if hess_triu is not None:
            opts["hess_lag"] = hess_triu
    else:  # fatrop
        opts.update(structure_detection="manual", N=horizon, nx=layout["nx"], nu=layout["nu"] + [0], ng=layout["ng"],
                    fatrop={"print_level": 0, "max_iter": it, "tol": tol})
    return opts


def _build_ocp(plant: Plant, spec: ControllerSpec, pm: PredictionModel, Q: np.ndarray, R: np.ndarray,
               P: np.ndarray, K: np.ndarray, integral: bool) -> _OCP:
    nm = spec.nmpc
    rate_limits = bool(nm["rate_limits"])
    name = nm["solver"]
    if name not in SOLVERS:  # pragma: no cover - the schema restricts the choices
        raise SpecFileError(f"{spec.path}: nmpc.solver: {name!r} is not known (allowed: {', '.join(SOLVERS)})")
    if not ca.has_nlpsol(name):
        raise SpecFileError(f"{spec.path}: nmpc.solver: the installed CasADi {ca.__version__} has no {name!r} plugin")
    if name == "sqpmethod" and not ca.has_conic(nm["qpsol"]):
        raise SpecFileError(f"{spec.path}: nmpc.qpsol: the installed CasADi {ca.__version__} has no "
                            f"{nm['qpsol']!r} QP plugin")
    N = int(nm["horizon"])
    m = pm.n_inputs
    nq = Q.shape[0]                              # the LQR's states: 12, or 15 with integrators
    n_int = nq - N_STATES
    n_rate = m if rate_limits else 0             # the previous input, for the rate limits
    nx = nq + n_rate
    su = 1.0 / np.sqrt(np.diag(R))
    sq = 1.0 / np.sqrt(np.diag(Q))
    sx = np.concatenate([sq, su[:n_rate]])       # scales of the prediction's state
    Qs = Q * sq[:, None] * sq[None, :]
    Rs = R * su[:, None] * su[None, :]
    Ps = P * sq[:, None] * sq[None, :]
    Ks = K * sq[None, :] / su[:, None]           # ũ = −K̃ x̃
    att = [STATES.index(s) for s in BOUNDED]
    pos = [STATES.index(s) for s in INTEGRATED]
    b = float(nm["attitude_bound"])
    bs = b / sx[att]                             # the bound in scaled units, per angle
    rho = float(nm["soft_penalty"])
    ulo, uhi = plant.limits.lower / su, plant.limits.upper / su
    dt = pm.dt
    rate = plant.limits.per_beat(dt) / su        # largest change per sample, scaled

    # scaled one-sample map of the augmented state
    xa = ca.SX.sym("x", nx)
    ua = ca.SX.sym("u", m)
    ra = ca.SX.sym("ref", N_STATES)
    x_si = xa[:N_STATES] * sx[:N_STATES]
    nxt = pm.step(x_si, ua * su) / sx[:N_STATES]
    if integral:
        # the base class's integrators: the position error in the heading frame, Rz(−ψ_b)
        err = [x_si[i] - ra[i] * sx[i] for i in pos]
        psi = x_si[STATES.index("psi_b")]
        c, s_ = ca.cos(psi), ca.sin(psi)
        heading_frame = ca.vertcat(c * err[0] + s_ * err[1], -s_ * err[0] + c * err[1], err[2])
        nxt = ca.vertcat(nxt, xa[N_STATES:nq] + dt * heading_frame / sx[N_STATES:nq])
    if rate_limits:
        nxt = ca.vertcat(nxt, ua)                # the previous input of the next sample
    Fs = ca.Function("scaled_step", [xa, ua, ra], [nxt])

    p = ca.SX.sym("p", nx + N_STATES)            # [x̃₀ (with ξ̃₀ and the previous input), r̃]
    x0, ref = p[:nx], p[nx:]
    ref_aug = ca.vertcat(ref, ca.DM.zeros(n_int))
    ix, iy, ipsi = STATES.index("x"), STATES.index("y"), STATES.index("psi_b")
    c0, s0 = ca.cos(x0[ipsi] * sx[ipsi]), ca.sin(x0[ipsi] * sx[ipsi])

    def error(xk):
        # ẽ as the base class forms it: the horizontal position error in the frame of the
        # current heading (P, from the linearisation at ψ_b = 0, is not isotropic)
        e = xk[:nq] - ref_aug
        ex, ey = e[ix] * sx[ix], e[iy] * sx[iy]
        e[ix] = (c0 * ex + s0 * ey) / sx[ix]
        e[iy] = (-s0 * ex + c0 * ey) / sx[iy]
        return e

    w, lbx, ubx, g, lbg, ubg = [], [], [], [], [], []
    f = 0
    offset = 0
    idx_u, idx_x, idx_s = {}, {}, {}
    X = {0: x0}

    def add(var, lo, hi):
        nonlocal offset
        w.append(var)
        lbx.extend(lo)
        ubx.extend(hi)
        sl = slice(offset, offset + var.numel())
        offset += var.numel()
        return sl

    g_rows = {}
    g_offset = 0

    def add_g(expr, lo, hi, key):
        nonlocal g_offset
        g.append(expr)
        lbg.extend(lo)
        ubg.extend(hi)
        g_rows[key] = slice(g_offset, g_offset + expr.numel())
        g_offset += expr.numel()

    S = {}
    X.update({k: ca.SX.sym(f"x{k}", nx) for k in range(1, N + 1)})
    for k in range(N):
        if k > 0:
            idx_x[k] = add(X[k], [-np.inf] * nx, [np.inf] * nx)
        U = ca.SX.sym(f"u{k}", m)
        idx_u[k] = add(U, ulo, uhi)
        if k > 0:
            S[k] = ca.SX.sym(f"eps{k}", len(att))
            idx_s[k] = add(S[k], [-np.inf] * len(att), [np.inf] * len(att))
        # gap-closing constraint x_{k+1} − F(x_k, u_k) = 0 (fatrop wants this sign)
        add_g(X[k + 1] - Fs(X[k], U, ref), [0.0] * nx, [0.0] * nx, ("gap", k))
        rows, lo, hi = [], [], []
        if k > 0:
            rows.append(ca.vertcat(*[X[k][a] for a in att]) - bs * S[k])
            lo += list(-bs)
            hi += list(bs)
        if rate_limits:
            rows.append(U - X[k][nq:])
            lo += list(-rate)
            hi += list(rate)
        if rows:
            add_g(ca.vertcat(*rows), lo, hi, ("path", k))
        if k > 0:
            e = error(X[k])
            f += ca.bilin(ca.DM(Qs), e, e) + rho * ca.sumsqr(S[k])
        f += ca.bilin(ca.DM(Rs), U, U)
    idx_x[N] = add(X[N], [-np.inf] * nx, [np.inf] * nx)
    eN = error(X[N])
    f += ca.bilin(ca.DM(Ps), eN, eN)
    wv = ca.vertcat(*w)
    gv = ca.vertcat(*g)
    n_w, n_g = wv.numel(), gv.numel()
    nlp = {"x": wv, "p": p, "f": f, "g": gv}

    layout = {"nx": [0] + [nx] * N, "nu": [m] + [m + len(att)] * (N - 1),
              "ng": [n_rate] + [len(att) + n_rate] * (N - 1) + [0]}
    hess = hess_triu = None
    if nm["hessian"] == "gauss-newton" and name != "fatrop":
        lam_f = ca.SX.sym("lam_f")
        lam_g = ca.SX.sym("lam_g", n_g)
        Hf = ca.hessian(f, wv)[0]
        hess = ca.Function("nlp_hess_l", [wv, p, lam_f, lam_g], [lam_f * Hf],
                           ["x", "p", "lam_f", "lam_g"], ["hess_gamma_x_x"])
        hess_triu = ca.Function("nlp_hess_l", [wv, p, lam_f, lam_g], [lam_f * ca.triu(Hf)],
                                ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"])
    opts = _quiet_options(name, spec, N, layout, hess, hess_triu)

    jit_error = None
    use_jit = bool(nm["jit"])
    if use_jit:
        key = hashlib.sha1((ca.Function("nlp", [wv, p], [f, gv]).serialize() + name + repr(sorted(
            (k, v) for k, v in nm.items()))).encode()).hexdigest()
        solver = _JIT_CACHE.get(key)
        if solver is None:
            jopts = dict(opts, jit=True, compiler="shell", jit_temp_suffix=True,
                         jit_options={"flags": ["-O1"], "verbose": False})
            try:
                solver = ca.nlpsol("nmpc", name, nlp, jopts)
                _JIT_CACHE[key] = solver
            except Exception as exc:  # no compiler, compile error: fall back to the virtual machine
                jit_error = str(exc).strip().splitlines()[-1][:300]
                warnings.warn(f"NMPC: JIT compilation failed ({jit_error}); using CasADi's virtual machine",
                              RuntimeWarning, stacklevel=3)
                solver = None
                use_jit = False
    if not use_jit:
        solver = ca.nlpsol("nmpc", name, nlp, opts)

    # warm-start bookkeeping: stage k <- stage k+1, the last stage repeated
    shift = np.arange(n_w)
    for k in range(N - 1):
        shift[idx_u[k]] = np.arange(n_w)[idx_u[k + 1]]
    for k in range(1, N):
        shift[idx_x[k]] = np.arange(n_w)[idx_x[k + 1]]
    for k in range(1, N - 1):
        shift[idx_s[k]] = np.arange(n_w)[idx_s[k + 1]]
    gshift = np.arange(n_g)
    for k in range(N - 1):
        gshift[g_rows[("gap", k)]] = np.arange(n_g)[g_rows[("gap", k + 1)]]
    for k in range(N - 1):
        if ("path", k) not in g_rows:
            continue
        source = np.arange(n_g)[g_rows[("path", k + 1)]]
        # stage 0 holds the rate rows only; the later stages the attitude rows, then the rate rows
        gshift[g_rows[("path", k)]] = source if k > 0 else source[len(att):]

    # cold start: the LQR closed loop of the prediction model, inputs clipped to the bounds
    def lqr_input(x):
        # the base class's law −K ẽ in scaled variables (position error in the heading frame)
        e = x[:nq] - ref_aug
        ex, ey = e[ix] * sx[ix], e[iy] * sx[iy]
        psi = x[ipsi] * sx[ipsi]
        e[ix] = (ca.cos(psi) * ex + ca.sin(psi) * ey) / sx[ix]
        e[iy] = (-ca.sin(psi) * ex + ca.cos(psi) * ey) / sx[iy]
        u = ca.fmin(ca.fmax(-ca.mtimes(ca.DM(Ks), e), ulo), uhi)
        if rate_limits:
            u = ca.fmin(ca.fmax(u, x[nq:] - rate), x[nq:] + rate)
        return u

    wg = ca.SX.zeros(n_w)
    xk = x0
    for k in range(N):
        uk = lqr_input(xk)
        wg[idx_u[k]] = uk
        if k > 0:
            wg[idx_x[k]] = xk
            angles = ca.vertcat(*[xk[a] for a in att])
            wg[idx_s[k]] = (angles - ca.fmin(ca.fmax(angles, -bs), bs)) / bs
        xk = Fs(xk, uk, ref)
    wg[idx_x[N]] = xk
    cold = ca.Function("cold_start", [p], [wg])
    # shift: stage k <- stage k+1; the last input is the LQR input of the predicted terminal
    # state and the terminal state its successor; the last duals are repeated
    ws = ca.SX.sym("w", n_w)
    lxs = ca.SX.sym("lam_x", n_w)
    lgs = ca.SX.sym("lam_g", n_g)
    wn = ca.vertcat(*[ws[int(i)] for i in shift])
    xN = ws[idx_x[N]]
    uN = lqr_input(xN)
    wn[idx_u[N - 1]] = uN
    wn[idx_x[N]] = Fs(xN, uN, ref)
    lxn = ca.vertcat(*[lxs[int(i)] for i in shift])
    lgn = ca.vertcat(*[lgs[int(i)] for i in gshift])
    shifter = ca.Function("shift", [ws, lxs, lgs, p], [wn, lxn, lgn], ["w", "lam_x", "lam_g", "p"],
                          ["w_next", "lam_x_next", "lam_g_next"])
    return _OCP(solver=solver, solver_name=name, lbx=ca.DM(lbx), ubx=ca.DM(ubx), lbg=ca.DM(lbg), ubg=ca.DM(ubg),
                x_scale=sx, u_scale=su, u0=idx_u[0], cold_start=cold, shift=shifter, n_w=n_w, n_g=n_g,
                rate_limits=rate_limits, jit=use_jit, jit_error=jit_error)


# -- the controller -------------------------------------------------------------------------

@dataclass
class NMPCController(Controller):
    """Nonlinear MPC (see the module docstring); ``step(x, reference) -> u`` like every controller.

    Extra attributes
    ----------------
    prediction : PredictionModel
    Q, R, P : arrays — stage and terminal weights (SI, augmented with the integrators)
    horizon : int
    warm_start : bool — shift the previous solution (False: cold start every sample)
    """

    prediction: PredictionModel | None = field(default=None, repr=False)
    Q: np.ndarray | None = field(default=None, repr=False)
    R: np.ndarray | None = field(default=None, repr=False)
    P: np.ndarray | None = field(default=None, repr=False)
    horizon: int = 10
    warm_start: bool = True
    _ocp: _OCP | None = field(default=None, repr=False)
    _w: ca.DM | None = field(default=None, init=False, repr=False)
    _lam_x: ca.DM | None = field(default=None, init=False, repr=False)
    _lam_g: ca.DM | None = field(default=None, init=False, repr=False)
    _u_prev: np.ndarray | None = field(default=None, init=False, repr=False)
    last_solve_time: float = field(default=math.nan, init=False, repr=False)

    def reset(self) -> None:
        """Clear the integrators, the warm start, the previous input and the solve counters."""
        super().reset()
        self._w = self._lam_x = self._lam_g = None
        self._u_prev = np.zeros(len(self.plant.inputs))
        self.last_solve_time = math.nan
        self.info.update(solves=0, fallbacks=0, last_status=None, last_iterations=None)

    @property
    def previous_input(self) -> np.ndarray:
        return self._u_prev.copy()

    def step(self, x: np.ndarray, reference: np.ndarray | None = None) -> np.ndarray:
        """Input perturbations [SI] for state perturbation ``x`` (and reference state): one NLP solve."""
        e = self._augmented_error(x, reference)
        if not np.isfinite(e).all():
            raise ArgumentError(f"state and reference must be finite, got error {e.tolist()}")
        x = np.asarray(x, dtype=float)
        ref = np.zeros(N_STATES) if reference is None else np.array(reference, dtype=float)
        ipsi = STATES.index("psi_b")
        ref[ipsi] = x[ipsi] - e[ipsi]      # the reference heading nearest the current one (wrapped error)
        u = self._solve(x, ref, e)
        self._advance_integrators(e, u)
        return u

    def _solve(self, x: np.ndarray, ref: np.ndarray, e: np.ndarray) -> np.ndarray:
        ocp = self._ocp
        sx = ocp.x_scale
        xa = np.concatenate([x] + ([self._xi] if self.integral else []) + ([self._u_prev] if ocp.rate_limits else []))
        # CasADi's numpy -> DM conversion costs ~50 us per vector: only p is converted, the
        # warm start stays a DM from one solve to the next
        p = ca.DM(np.concatenate([xa / sx, ref / sx[:N_STATES]]).tolist())
        if self._w is None or not self.warm_start:
            w0, lam_x0, lam_g0 = ocp.cold_start(p), ca.DM.zeros(ocp.n_w), ca.DM.zeros(ocp.n_g)
        else:
            w0, lam_x0, lam_g0 = self._w, self._lam_x, self._lam_g
        t0 = time.perf_counter()
        status, ok = "exception", False
        try:
            sol = ocp.solver.call({"x0": w0, "p": p, "lbx": ocp.lbx, "ubx": ocp.ubx, "lbg": ocp.lbg, "ubg": ocp.ubg,
                                   "lam_x0": lam_x0, "lam_g0": lam_g0})
            stats = ocp.solver.stats()
            status = str(stats.get("return_status"))
            w = sol["x"]
            u = np.array(w[ocp.u0].nonzeros()) * ocp.u_scale
            ok = bool(stats.get("success")) or (ocp.solver_name == "sqpmethod" and status in SQP_BUDGET)
            lim = self.plant.limits
            slack = 1e-6 * (lim.upper - lim.lower)
            ok = (ok and math.isfinite(float(ca.sum1(w))) and bool(np.all(u >= lim.lower - slack))
                  and bool(np.all(u <= lim.upper + slack)))
            self.info["last_iterations"] = int(stats.get("iter_count", -1))
        except RuntimeError as exc:  # a solver plugin raised: treat as a failed solve
            status = f"exception: {str(exc).strip().splitlines()[-1][:200]}"
        self.last_solve_time = time.perf_counter() - t0
        if not ok:
            u = -self.K @ e
            self._w = self._lam_x = self._lam_g = None
            self.info["fallbacks"] += 1
        elif self.warm_start:
            self._w, self._lam_x, self._lam_g = ocp.shift(w, sol["lam_x"], sol["lam_g"], p)
        u = self.plant.limits.clip(u)
        if ocp.rate_limits:
            step = self.plant.limits.per_beat(self.sample_time)
            u = np.clip(u, self._u_prev - step, self._u_prev + step)
        self._u_prev = u
        self.info["solves"] += 1
        self.info["last_status"] = status
        return u


def design_nmpc(plant: Plant, spec: ControllerSpec, *, warm_start: bool = True) -> NMPCController:
    """An NMPC controller on ``plant`` (its vehicle, trim, inputs and limits) from the spec's ``[nmpc]``.

    ``K`` and ``closed_loop_eigenvalues`` are those of the discrete LQR of the linearised
    prediction model (z-plane) with the same Q, R — the NMPC's law near hover.
    """
    if not spec.discrete:
        raise SpecFileError(f"{spec.path}: time: nmpc works on the discrete plant; got {spec.time!r}")
    plant.require_stabilizable()
    pm = prediction_model(plant, spec)
    Ad, Bd = pm.linearise()
    integral = bool(spec.integral_action)
    dt = pm.dt
    if integral:
        n, m = Bd.shape
        C = np.zeros((len(INTEGRATED), n))
        for i, s in enumerate(INTEGRATED):
            C[i, STATES.index(s)] = 1.0
        A = np.block([[Ad, np.zeros((n, len(INTEGRATED)))], [dt * C, np.eye(len(INTEGRATED))]])
        B = np.vstack([Bd, np.zeros((len(INTEGRATED), m))])
    else:
        A, B = Ad, Bd
    Q, R = bryson_weights(plant, spec)
    lq = lqr_gain(A, B, Q, R, dt)
    ocp = _build_ocp(plant, spec, pm, Q, R, lq.S, lq.K, integral)
    nm = spec.nmpc
    info = {"prediction_model": pm.description, "solver": nm["solver"],
            "qpsol": nm["qpsol"] if nm["solver"] == "sqpmethod" else None,
            "hessian": "exact" if nm["solver"] == "fatrop" else nm["hessian"], "horizon": int(nm["horizon"]),
            "max_iterations": int(nm["max_iterations"]), "jit": ocp.jit, "riccati_residual": lq.riccati_residual()}
    if ocp.jit_error:
        info["jit_error"] = ocp.jit_error
    return NMPCController(name=spec.name, kind="nmpc", plant=plant, spec=spec, dt=dt, K=lq.K,
                          closed_loop_eigenvalues=lq.eigenvalues, integral=integral, info=info, prediction=pm,
                          Q=Q, R=R, P=lq.S, horizon=int(nm["horizon"]), warm_start=warm_start, _ocp=ocp)
