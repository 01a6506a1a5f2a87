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
    exactly the plant's linearization.
``"averaged"``
    the cycle average itself on ``BladeElementModel(vehicle, n_strips,
    points_per_halfstroke)`` of ``[nmpc]``, plus the constant wrench
    ``W_plant(hover, trim) − W_coarse(hover, trim)`` so that the plant's trim is the
    prediction model's equilibrium too (a coarse average misses the weight: 4 nodes per
    half-stroke give +4.0 % lift, 3 give −5.1 %, 6 give +0.04 %, 8 −0.007 %, for every
    vehicle).  At the plant's resolution this is the exact averaged wrench.

The accuracy of each wrench model against the plant's average (wrench errors, Jacobians,
predictions along LQR recoveries) is measured by ``python benchmarks/nmpc_bench.py --accuracy``
(figures in the README's speed and accuracy section).  The coarse average is no better
than the linear model over the horizon; the quadratic model misses the third-order terms
and the kinks of the strip integrand where the flow over a strip reverses near the
stroke reversals.

Discretisation (``[nmpc] integrator``, ``substeps`` per sample of ``sample_wingbeats / n``,
the inputs held): ``"exponential-euler"`` (default) x⁺ = x + Φ₁ f(x, u), Φ₁ = ∫₀ʰ e^{As} ds
with A the Jacobian at hover — exact on the linearization (so the linearized prediction
model is the zero-order hold of the plant's blade-element (A, B)), first order in the
nonlinear remainder, one evaluation of the dynamics per sample; ``"exponential-rk2"``
(Cox–Matthews ETD2RK: two evaluations, second order); ``"rk4"`` (four per substep).  The
step is taken for the state turned to ψ_b = 0 and turned back (the hover dynamics are
heading-invariant; Φ₁ holds the position kinematics linearized at ψ_b = 0), so the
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
discrete LQR Riccati solution of the linearized prediction model (terminal cost; so near
hover, with no bound active, the first input is the LQR input −K ẽ₀ and ``K`` of the
controller is that LQR gain), b = ``attitude_bound``, ρ = ``soft_penalty`` and ε the
violation as a fraction of the bound (free, quadratic penalty, as in the linear MPC; the
problem is always feasible).  Integral action: the integrators are states of the
prediction, updated as the base class updates them, so the NMPC's linearization is the
LQR's design model with integrators.  Rate limits carry the previous input as m more
states.  Variables are ordered stage-wise, [u₀, x₁, u₁ ε₁, …, x_N], constraints [gap₀,
path₀, gap₁, path₁, …], the layout the structure-exploiting solvers (hpipm, fatrop) need.

Preview (``NMPCController.preview``, on by default; ``preview_samples`` = N): stage k's error
ẽ_k and integrator update use the reference r_k of the closed loop's preview instead of one
reference held over the horizon.  That is a second OCP (``NMPCDesign.preview_ocp``, parameter
p = [x̃₀, r̃₀ … r̃_N]) with the same variables and constraints, so warm starts carry over; the
first (p = [x̃₀, r̃]) is the one the C export fills, without preview.

Solvers (``[nmpc] solver``): ``"sqpmethod"`` with ``qpsol`` "qrqp" (the schema's
default: sparse active set), "hpipm" (``controllers/nmpc.toml``: Riccati interior point on
the stage structure, the fastest here) or "osqp"; ``"ipopt"``; ``"fatrop"``
(structure-exploiting interior point; exact Hessian only).  A plugin missing from the
installed CasADi is a :class:`~mavctl.errors.SpecFileError` naming it.
``hessian = "gauss-newton"`` (default) uses the objective's Hessian, constant and
positive definite (the objective is quadratic: this drops the constraint curvature);
``"exact"`` the Lagrangian's (sqpmethod regularises it).  ``max_iterations = 1`` with
sqpmethod is the real-time iteration: one QP per sample and the full step (no line search).

Direct real-time iteration (:mod:`.rti`, :attr:`OCP.rti`): for sqpmethod with one iteration,
the Gauss–Newton Hessian and no JIT (the bundled ``controllers/nmpc.toml``, any qpsol) the
controller computes sqpmethod's iterate itself — one SX function (built once per OCP, on the
first step) gives the QP data at the warm start (H, ∇f, g, ∂g/∂w with fixed sparsity), one
``conic`` of the same plugin and options solves the QP, then w = w₀ + Δw, λ = the QP's
multipliers, and sqpmethod's convergence test and statuses (``Solve_Succeeded``,
``Maximum_Iterations_Exceeded``, ``Non_Regular_Sensitivities``) — without sqpmethod's second
Jacobian, its bookkeeping and the DM conversions: 0.51 ms a step against sqpmethod's 0.73
(``benchmarks/nmpc_bench.py``, same run; the QP itself, ~0.21 ms, is the floor of both).  The
same inputs as sqpmethod's to round-off
(tests/test_nmpc_rti.py: qrqp ≤ 1e-9, hpipm ≤ 1e-6 of the half range; equal statuses and
fallbacks).  ``NMPCController(design, direct=False)`` keeps sqpmethod itself; ``OCP.solver``
stays the sqpmethod the C export generates.

Warm start: the previous primal and dual solution shifted by one sample, the LQR input
of the predicted terminal state appended (numpy arrays through ``Function.buffer`` calls for
the direct iteration; CasADi DMs for sqpmethod: the numpy → DM conversion is slow); cold
starts (first sample, after reset or a fallback) start from the LQR closed-loop rollout of
the prediction model.  ``jit = true`` compiles the
NLP's functions with the C compiler (``compiler = "shell"``, -O1, cached
per process by the problem's serialisation; without a working compiler a warning and the
virtual machine).  Solver output is silenced.

Failure: a solve is used when the solver reports success, or — sqpmethod only — it
stopped at its iteration budget or on a vanishing step (:data:`SQP_BUDGET`; every SQP
iterate solves the linearized problem), and its first input is finite and within the
bounds.  Anything else (interior-point solvers stopped early, failed QPs, NaN in the
model far outside its range, solver exceptions) makes the controller fall back to the
LQR law clipped to the input (and rate) limits and cold-start the next sample; the controller
counts ``solves`` and ``fallbacks`` and keeps ``last_status`` and ``last_iterations`` (also in ``info``).

Speed: ``python benchmarks/nmpc_bench.py`` (figures in the README's speed section).

Modules: :mod:`.prediction` (the prediction wrench and model), :mod:`.ocp` (the optimal
control problem, cold start and shift), :mod:`.solvers` (the NLP solver's options),
:mod:`.rti` (the direct real-time iteration), :mod:`.controller` (the design and the runtime law).
"""

from .controller import NMPCController, NMPCDesign, design_nmpc
from .ocp import OCP, QP_SOLVERS, SOLVERS, SQP_BUDGET, build_ocp
from .prediction import (BOUNDED, INTEGRATORS, WRENCH_MODELS, PredictionModel, QuadraticWrench, averaged_wrench,
                         prediction_model, quadratic_wrench, taylor_scales)
from .rti import RealTimeIteration, RTIStep
from .solvers import direct_rti

__all__ = ["BOUNDED", "INTEGRATORS", "NMPCController", "NMPCDesign", "OCP", "PredictionModel", "QP_SOLVERS",
           "QuadraticWrench", "RTIStep", "RealTimeIteration", "SOLVERS", "SQP_BUDGET", "WRENCH_MODELS",
           "averaged_wrench", "build_ocp", "design_nmpc", "direct_rti", "prediction_model", "quadratic_wrench",
           "taylor_scales"]
