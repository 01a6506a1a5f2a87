"""Linear model-predictive control on the discrete hover plant, solved by OSQP.

Each sample the controller solves, for the error ẽ₀ = (x − x_ref, ξ) of the design model
(:func:`~mavctl.controllers.base.design_matrices`: ZOH per ``sample_wingbeats``, with the
integrators ξ of x, y, z under integral action)::

    minimise   Σ_{k=0}^{N-1} (ẽ_kᵀ Q ẽ_k + u_kᵀ R u_k) + ẽ_Nᵀ P ẽ_N  +  ρ Σ_{k,a} ε_{k,a}²
    subject to ẽ_{k+1} = A ẽ_k + B u_k
               lower ≤ u_k ≤ upper                        (perturbations about trim)
               |u_0 − u_prev| ≤ r,  |u_k − u_{k-1}| ≤ r   (r = rate × dt; infinite r: no row)
               −b ≤ a_k − b ε_{k,a} ≤ b   for a = φ_b, θ_b and k = 1 … N

with Q, R by Bryson's rule (:func:`~mavctl.controllers.base.bryson_weights`), P the
discrete LQR Riccati solution for the same Q, R (so that, while no constraint is active,
the first input is the LQR input −K ẽ₀: ``K`` of the controller is that LQR gain),
b = ``[mpc] attitude_bound`` and ρ = ``[mpc] soft_penalty``.  The slack ε_{k,a} is the
bound violation as a fraction of b, free, with a quadratic penalty; it keeps the QP
feasible.  With ``soft_constraints = false`` there is no slack: the attitude rows are
hard.

Formulation: **condensed**.  The states are eliminated (ẽ = Φ ẽ₀ + Γ U), the decision
variables are the N·m inputs scaled by their half ranges (v = u / half range, so every
box is [−1, 1]-sized) and the 2N slacks.  For N = 20, 15 states and 4 inputs this is a
QP of 120 variables and 196 rows (80 input boxes, 76 rate rows, 40 attitude rows),
against 420 variables and 576 rows for the sparse (states kept) form.  The hover plant's
longitudinal and lateral blocks are decoupled and heave is decoupled from pitch, so
the condensed Hessian is block diagonal; entries below 1e-12 of a matrix's largest
(round-off of exact zeros) are dropped so that OSQP's factorisation sees those blocks.

The penalty is quadratic, not L1 (exact), because that needs one two-sided row per
bounded angle and step instead of three one-sided rows, adds no large linear cost
terms (which loosen OSQP's relative tolerance for every variable) and took about half
the ADMM iterations in saturated transients.  Its price: where a bound is active the
solution exceeds it by λ/(2ρ) of b (λ the bound's multiplier).  In position-step
transients that make the bound active and that hard bounds can hold, the excess was
≤ 1.7% of b at ρ = 1e4 (``controllers/mpc.toml``) and ≤ 0.02% at ρ = 1e6;
:attr:`MPCStep.max_slack` reports it.  The larger ρ converges badly when the attitude
starts well outside the bound (up to 4000 iterations instead of ≤ 900 from 60° with
b = 30°), hence 1e4.

All matrices are built once (:func:`condensed_qp`); per sample only the vectors q, l, u
change (``OSQP.update``).  Warm start: the previous solution shifted by one step with
the LQR input of the predicted terminal state appended (exactly the new optimum while
the constraints stay inactive and the plant follows the model; OSQP checks termination
every iteration, so it then stops after one), and the duals shifted likewise.  Cold
starts (after :meth:`reset` or a fallback) start from the unconstrained optimum, the LQR
sequence.

OSQP's status is checked on every solve; a solution is used only when the status is
"solved" or "solved inaccurate" (counted in ``inaccurate``) and it is finite.
Otherwise the controller falls back, counts it in ``fallbacks`` (per kind and status in
``fallback_counts``) and reports it
in :attr:`MPCController.last` (``fallback``, ``status``; ``last_status``):

- hard attitude bounds that are infeasible (``primal infeasible``) or a hard QP that
  did not converge: the same QP with soft bounds is solved (``fallback = "relaxed"``);
- otherwise (maximum iterations reached, non-finite result, or the relaxed QP failing
  too): the LQR law, saturated to the input and rate limits (``"saturated LQR"``).
  This fallback is weak: it plans nothing over the rate limits and the integrators wind
  up under it, and from large perturbations that the MPC recovers from it can diverge.

The returned input is always finite and projected onto the input and rate limits.

Preview (``MPCController.preview``, on by default; :attr:`MPCController.preview_samples` = N): the
closed loop passes the reference at the next N samples, and a moving reference r_0 … r_N enters
the error model as ẽ_{k+1} = A ẽ_k + B u_k + d_k with d_k = A r_k − r_{k+1} (positions in the
heading frame of the current ψ_b).  The predicted errors gain Λ D (:func:`~.qp.preview_matrix`,
D = (d_0 … d_{N-1})), so the linear cost, the attitude rows (which bound x = ẽ + r_{k+1}) and the
warm-start tail gain ``preview_G @ D``.  A reference at rest at an equilibrium (position and
heading commands) has D = 0: steps and MPC = LQR are unchanged.  Without a preview the
reference is held over the horizon, as the exported C law does.

Modules: :mod:`.qp` builds the condensed QP; :mod:`.controller` holds the design, the
OSQP solver and the runtime law.
"""

from .controller import ACCEPTED, MPCController, MPCDesign, MPCStep, design_mpc, osqp_settings
from .qp import BOUNDED, SPARSITY_TOLERANCE, CondensedQP, condensed_qp, prediction_matrices, preview_matrix

__all__ = ["ACCEPTED", "BOUNDED", "SPARSITY_TOLERANCE", "CondensedQP", "MPCController", "MPCDesign", "MPCStep",
           "condensed_qp", "design_mpc", "osqp_settings", "prediction_matrices", "preview_matrix"]
