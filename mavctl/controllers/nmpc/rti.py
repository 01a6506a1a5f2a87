"""The NMPC's direct real-time iteration: the first iterate of CasADi's ``sqpmethod`` (one SQP
step, full step, Gauss–Newton Hessian) computed by one evaluation of the QP data and one QP
solve, without the solver's bookkeeping (see :mod:`mavctl.controllers.nmpc`).

What ``sqpmethod`` does with ``max_iter = 1``, ``max_iter_ls = 0`` (CasADi 3.6–3.8,
``Sqpmethod::solve``), and what :meth:`RealTimeIteration.solve` repeats:

1. at the warm start w₀ (multipliers λ₀): f, ∇f, g and ∂g/∂w; a non-finite value is
   ``Non_Regular_Sensitivities`` (no step; here a non-finite H too, which sqpmethod finds
   after step 2 — H depends on the heading alone and is finite);
2. converged already (primal violation of [w₀; g(w₀)] and ‖∇f + Jᵀλ_g + λ_x‖∞ both below
   ``tolerance``): ``Solve_Succeeded``, w₀ returned, 0 iterations;
3. the QP  min ½ΔwᵀHΔw + ∇fᵀΔw,  lbx − w₀ ≤ Δw ≤ ubx − w₀,  lbg − g(w₀) ≤ JΔw ≤ ubg − g(w₀),
   from Δw = 0 and the multipliers λ₀; its success flag is not looked at (sqpmethod without
   elastic mode goes on whatever the QP reports);
4. the full step w₁ = w₀ + Δw, λ = the QP's multipliers (λ_x its ``lam_x``, λ_g its ``lam_a``);
5. the convergence test at w₁: ``Solve_Succeeded`` when it passes, else
   ``Maximum_Iterations_Exceeded``; a non-finite f, g or ∇f + Jᵀλ_g at w₁ is
   ``Non_Regular_Sensitivities`` (sqpmethod: f, ∇f, g or J).

sqpmethod evaluates f, ∇f, g and the whole Jacobian at w₁ for step 5 (and, after it, the
gradient in p for ``lam_p``, which the controller does not use); here f, g and ∇f + Jᵀλ_g are
evaluated at w₁, the last by reverse mode, in the same call as the QP.  Non-finite values are
found from sums (NaN and ±Inf propagate), not entry by entry: they differ only where finite
entries sum beyond ~1e308, and where J(w₁) is not finite but f, g and Jᵀλ_g are (an infinite
derivative of a finite function meeting a zero multiplier: the quadratic wrench and the rigid
body have none), where sqpmethod would say ``Non_Regular_Sensitivities``.  The QP solver is a
``conic`` of the same plugin with the same options as sqpmethod's, called with clean work
arrays as sqpmethod's is (:func:`_fresh_call`).
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from ...simulators import numeric

#: sqpmethod's status names (``return_status``) for the outcomes of one iteration.
SUCCEEDED = "Solve_Succeeded"
BUDGET = "Maximum_Iterations_Exceeded"
NON_REGULAR = "Non_Regular_Sensitivities"


@dataclass(frozen=True)
class RTIStep:
    """One real-time iteration: the iterate w and multipliers λ_x, λ_g (scaled variables, numpy),
    sqpmethod's ``return_status``, ``success`` and ``iter_count``."""

    w: np.ndarray
    lam_x: np.ndarray
    lam_g: np.ndarray
    status: str
    success: bool
    iterations: int


def _cse(expressions: list) -> list:
    """Common subexpressions merged (``ca.cse``, CasADi ≥ 3.6.? — the same operations on the same
    values, so the same numbers); unchanged where the installed CasADi has no ``cse``."""
    cse = getattr(ca, "cse", None)
    if cse is None:
        return expressions
    try:
        return list(cse(expressions))
    except (RuntimeError, NotImplementedError, TypeError):  # pragma: no cover - an older signature
        return expressions


def _fresh_call(f: ca.Function):
    """``f`` on numpy arrays through a new ``Function.buffer`` per call: zeroed work arrays, as a call
    with DMs gets them (hpipm's answer depends on what its previous solve left in them: its
    first iterate is sqpmethod's only with clean ones), without making DMs; ``(*args) -> [outputs]``."""
    if not hasattr(f, "buffer"):   # pragma: no cover - CasADi without Function.buffer
        return numeric(f)
    n_out = [f.nnz_out(i) for i in range(f.n_out())]

    def call(*values):
        buf, trigger = f.buffer()
        args = [np.ascontiguousarray(v, dtype=float) for v in values]
        res = [np.empty(n) for n in n_out]
        for i, a in enumerate(args):
            buf.set_arg(i, memoryview(a))
        for i, r in enumerate(res):
            buf.set_res(i, memoryview(r))
        trigger()
        return res

    return call


def _sum(*xs) -> ca.SX:
    """The sum of every entry: finite exactly when every entry is (NaN and ±Inf propagate; the
    sum of finite entries overflows only beyond ~1e308, which no state within the controller's
    :data:`~mavctl.controllers.base.STATE_LIMIT` reaches)."""
    return sum((ca.sum1(ca.vec(x)) for x in xs), ca.SX(0))


def _violation(z: ca.SX, lbz: np.ndarray, ubz: np.ndarray) -> ca.SX:
    """sqpmethod's ``pr_inf`` (``casadi_max_viol``): max(0, zᵢ − ubᵢ, lbᵢ − zᵢ) over the finite bounds."""
    r = ca.SX(0)
    for i in np.flatnonzero(np.isfinite(ubz)):
        r = ca.fmax(r, z[int(i)] - ubz[i])
    for i in np.flatnonzero(np.isfinite(lbz)):
        r = ca.fmax(r, lbz[i] - z[int(i)])
    return r


class _Compiled:
    """The functions of one problem, built once.

    ``data_function`` (w, p, λ_x, λ_g) -> ∇f, g, J, H at a point, and three numbers for
    sqpmethod's tests there: the sum of f, ∇f, g, J and H (finite when they are), ``pr_inf`` and
    ``du_inf`` = ‖∇f + Jᵀλ_g + λ_x‖∞;  ``iteration`` (w₀, p, λ_x, λ_g) -> whether the data are
    finite, whether w₀ passes the tests, and — only when it is finite and does not (a
    conditional: else the warm start comes back) — w₁, the QP's λ_x and λ_g and the same three
    numbers at w₁ (f and g, ∇f + Jᵀλ_g by reverse mode: no Jacobian); one call, with clean work
    arrays (:func:`_fresh_call`).
    """

    def __init__(self, w: ca.SX, p: ca.SX, f: ca.SX, g: ca.SX, bounds: tuple[np.ndarray, ...], qpsol: str,
                 qpsol_options: dict[str, Any], tolerance: float):
        lbx, ubx, lbg, ubg = bounds
        lbz, ubz = np.concatenate([lbx, lbg]), np.concatenate([ubx, ubg])
        n_w, n_g = w.numel(), g.numel()
        lam_x = ca.SX.sym("lam_x", n_w)
        lam_g = ca.SX.sym("lam_g", n_g)
        H = ca.hessian(f, w)[0]          # the Gauss–Newton Hessian: the objective's (constant in w)
        grad = ca.densify(ca.gradient(f, w))
        J = ca.jacobian(g, w)
        names = ["w", "p", "lam_x", "lam_g"]
        tests = ["finite", "pr_inf", "du_inf"]
        du = ca.norm_inf(grad + ca.mtimes(J.T, lam_g) + lam_x)           # sqpmethod's gLag
        self.data_function = ca.Function(
            "rti_qp_data", [w, p, lam_x, lam_g],
            _cse([grad, g, J, H, _sum(f, grad, g, J, H), _violation(ca.vertcat(w, g), lbz, ubz), du]),
            names, ["grad_f", "g", "jac_g", "hess"] + tests)
        lag = ca.densify(ca.gradient(f + ca.dot(lam_g, g), w)) + lam_x
        after = ca.Function("rti_after_step", [w, p, lam_x, lam_g],
                            _cse([_sum(f, g, lag), _violation(ca.vertcat(w, g), lbz, ubz), ca.norm_inf(lag)]),
                            names, tests)
        conic = ca.conic("rti_qp", qpsol, {"h": H.sparsity(), "a": J.sparsity()}, dict(qpsol_options))
        ins = [ca.MX.sym("w", n_w), ca.MX.sym("p", p.numel()), ca.MX.sym("hess", H.sparsity()),
               ca.MX.sym("grad_f", n_w), ca.MX.sym("g", n_g), ca.MX.sym("jac_g", J.sparsity()),
               ca.MX.sym("lam_x", n_w), ca.MX.sym("lam_g", n_g)]
        w0, pm, Hm, gm, g0, Jm, lx, lg = ins
        # sqpmethod's QP: from Δw = 0 and the multipliers, the bounds taken from w₀ and g(w₀)
        qp = conic(h=Hm, g=gm, a=Jm, lbx=ca.DM(lbx) - w0, ubx=ca.DM(ubx) - w0, lba=ca.DM(lbg) - g0,
                   uba=ca.DM(ubg) - g0, x0=ca.DM.zeros(n_w), lam_x0=lx, lam_a0=lg)
        w1 = w0 + qp["x"]
        outs = [w1, qp["lam_x"], qp["lam_a"], *after(w1, pm, qp["lam_x"], qp["lam_a"])]
        step = ca.Function("rti_step", ins, outs, [n.name() for n in ins],
                           ["w_next", "lam_x_next", "lam_g_next"] + [t + "_next" for t in tests])
        # no step: the warm start back, the tests' numbers zero
        stay = ca.Function("rti_stay", ins, [w0, lx, lg, ca.MX(0), ca.MX(0), ca.MX(0)], [n.name() for n in ins],
                           step.name_out())
        # the whole iteration in one call: the data, sqpmethod's tests at w₀, and only when they
        # ask for it (finite data, not converged) the QP and the evaluation after it
        w_, p_, lx_, lg_ = (ca.MX.sym(n, x.numel()) for n, x in zip(names, (w, p, lam_x, lam_g)))
        grad0, g0_, J0, H0, finite0, pr0, du0 = self.data_function(w_, p_, lx_, lg_)
        regular = ca.fabs(finite0) < np.inf          # False for NaN and ±Inf
        converged = ca.logic_and(pr0 < tolerance, du0 < tolerance)
        go = ca.logic_and(regular, ca.logic_not(converged))
        branch = ca.Function.if_else("rti_branch", step, stay)(go, w_, p_, H0, grad0, g0_, J0, lx_, lg_)
        self.iteration = _fresh_call(ca.Function("rti_iteration", [w_, p_, lx_, lg_], [regular, converged, *branch],
                                                 names, ["regular", "converged", *step.name_out()]))


class RealTimeIteration:
    """sqpmethod's real-time iteration of one NLP (see the module docstring), built on first use.

    w, p, f, g : the NLP (CasADi SX: variables, parameters, objective, constraints)
    lbx, ubx, lbg, ubg : its bounds;  qpsol, qpsol_options : the QP solver and the options sqpmethod
    passes it;  tolerance : sqpmethod's ``tol_pr`` = ``tol_du``
    """

    def __init__(self, w: ca.SX, p: ca.SX, f: ca.SX, g: ca.SX, lbx, ubx, lbg, ubg, qpsol: str,
                 qpsol_options: dict[str, Any], tolerance: float):
        self._nlp = (w, p, f, g)
        self._bounds = tuple(np.asarray(b, dtype=float).ravel() for b in (lbx, ubx, lbg, ubg))
        self.qpsol = qpsol
        self._qpsol_options = dict(qpsol_options)
        self.tolerance = float(tolerance)
        self._built: _Compiled | None = None
        self._lock = threading.Lock()

    def build(self) -> None:
        """Build the functions and the QP solver now (else on the first :meth:`solve`)."""
        self._c  # noqa: B018

    @property
    def _c(self) -> _Compiled:
        if self._built is None:
            with self._lock:
                if self._built is None:
                    self._built = _Compiled(*self._nlp, self._bounds, self.qpsol, self._qpsol_options, self.tolerance)
        return self._built

    def solve(self, w0: np.ndarray, lam_x0: np.ndarray, lam_g0: np.ndarray, p: np.ndarray) -> RTIStep:
        """One SQP iteration from w₀ with multipliers (λ_x, λ_g) for parameters ``p`` (numpy, scaled)."""
        tol = self.tolerance
        regular, converged, w1, lam_x, lam_g, finite, pr, du = self._c.iteration(w0, p, lam_x0, lam_g0)
        if not regular[0]:
            return RTIStep(w0, lam_x0, lam_g0, NON_REGULAR, False, 0)
        if converged[0]:
            return RTIStep(w0, lam_x0, lam_g0, SUCCEEDED, True, 0)
        if not math.isfinite(finite[0]):
            return RTIStep(w1, lam_x, lam_g, NON_REGULAR, False, 1)
        if pr[0] < tol and du[0] < tol:
            return RTIStep(w1, lam_x, lam_g, SUCCEEDED, True, 1)
        return RTIStep(w1, lam_x, lam_g, BUDGET, False, 1)
