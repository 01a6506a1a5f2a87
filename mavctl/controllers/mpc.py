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
against 420 variables and 576 rows for the sparse (states kept) form; an OSQP iteration
costs ~5 µs here against ~14 µs there on the development machine.  The hover plant's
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
"solved" or "solved inaccurate" (counted in ``info["inaccurate"]``) and it is finite.
Otherwise the controller falls back, counts it in ``info["fallbacks"]`` and reports it
in :attr:`MPCController.last` (``fallback``, ``status``; ``last_status``):

- hard attitude bounds that are infeasible (``primal infeasible``) or a hard QP that
  did not converge: the same QP with soft bounds is solved (``fallback = "relaxed"``);
- otherwise (maximum iterations reached, non-finite result, or the relaxed QP failing
  too): the LQR law, saturated to the input and rate limits (``"saturated LQR"``).
  This fallback is weak: it plans nothing over the rate limits and the integrators wind
  up under it, and from large perturbations that the MPC recovers from it can diverge.

The returned input is always finite and projected onto the input and rate limits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import osqp
import scipy.sparse as sp

from ..errors import ArgumentError
from ..plant import Plant
from ..signals import STATES
from .base import Controller, bryson_weights, design_matrices
from .lqr import lqr_gain
from .spec import ControllerSpec

#: States bounded by ``[mpc] attitude_bound``.
BOUNDED: tuple[str, ...] = ("phi_b", "theta_b")

#: OSQP statuses whose solution is used; every other status triggers the fallback.
ACCEPTED: frozenset[int] = frozenset({int(osqp.SolverStatus.OSQP_SOLVED),
                                      int(osqp.SolverStatus.OSQP_SOLVED_INACCURATE)})
_INACCURATE = int(osqp.SolverStatus.OSQP_SOLVED_INACCURATE)

#: ``MPCStep.fallback`` values.
_RELAXED, _SATURATED = "relaxed", "saturated LQR"

#: Relative size below which a condensed matrix entry counts as round-off of an exact zero.
SPARSITY_TOLERANCE = 1e-12


@dataclass(frozen=True)
class CondensedQP:
    """The condensed QP of the MPC in scaled inputs v = u / ``input_scale``, built once.

    Variables z = (v_0 … v_{N-1}, ε_1 … ε_N); per sample ``q[:N m] = F ẽ₀`` and the bounds
    of the first input and of the attitude rows change.

    horizon : int — N
    n_states, n_inputs : int — of the design model (nx, m)
    P : sparse (n_z, n_z), upper triangle — Hessian of ½ J
    A : sparse (n_rows, n_z) — constraint rows: input boxes, rate rows, attitude rows
    lower, upper : (n_rows,) — bounds at ẽ₀ = 0, u_prev = 0
    G : (N m + 2N + m, nx) — stacked: ``F`` (linear cost), the free attitude response / b,
        ``tail_e`` (see below)
    input_scale : (m,) — half ranges [input unit]
    input_lower, input_upper, rate : (m,) — limits about trim and per sample (inf: none)
    v_lower, v_upper, v_rate : (m,) — the same divided by ``input_scale``
    rate_inputs : tuple[int] — inputs that have rate rows
    attitude_bound : float — b [rad]
    soft : bool — slack variables on the attitude rows
    lqr_sequence : (N m, nx) — the unconstrained optimum v = L ẽ₀ (cold start)
    tail_e, tail_v : (m, nx), (m, N m) — the scaled LQR input −K ẽ_N / scale of the predicted
        terminal state is ``tail_e @ ẽ₀ + tail_v @ v``: the input appended when a solution is shifted
    attitude_index : indices of the bounded states in the design state
    n_v, n_variables, n_rows : int — input variables (N m), all variables, constraint rows
    attitude_rows : slice — the attitude rows
    n_tail : int — where ``tail_e @ ẽ₀`` starts in ``G @ ẽ₀``
    primal_shift, primal_keep, dual_shift, dual_keep : ``z[primal_shift] * primal_keep`` is the
        solution one step on with the vacated last step zeroed, likewise for the duals (rows
        per step: m box, one per rate-limited input, 2 attitude)
    """

    horizon: int
    n_states: int
    n_inputs: int
    P: sp.csc_matrix
    A: sp.csc_matrix
    lower: np.ndarray
    upper: np.ndarray
    G: np.ndarray
    input_scale: np.ndarray
    input_lower: np.ndarray
    input_upper: np.ndarray
    rate: np.ndarray
    v_lower: np.ndarray
    v_upper: np.ndarray
    v_rate: np.ndarray
    rate_inputs: tuple[int, ...]
    attitude_bound: float
    soft: bool
    lqr_sequence: np.ndarray
    tail_e: np.ndarray
    tail_v: np.ndarray
    attitude_index: tuple[int, ...]
    n_v: int
    n_variables: int
    n_rows: int
    attitude_rows: slice
    n_tail: int
    primal_shift: np.ndarray
    primal_keep: np.ndarray
    dual_shift: np.ndarray
    dual_keep: np.ndarray

    @property
    def n_slack(self) -> int:
        return self.n_variables - self.n_v


def prediction_matrices(A: np.ndarray, B: np.ndarray, horizon: int) -> tuple[np.ndarray, np.ndarray]:
    """Φ (N nx, nx) and Γ (N nx, N m) with (ẽ_1 … ẽ_N) = Φ ẽ₀ + Γ (u_0 … u_{N-1})."""
    nx, m = B.shape
    powers = [np.eye(nx)]
    for _ in range(horizon):
        powers.append(A @ powers[-1])
    Phi = np.vstack(powers[1:])
    Gam = np.zeros((horizon * nx, horizon * m))
    AB = [p @ B for p in powers[:horizon]]
    for k in range(horizon):          # block row of ẽ_{k+1}
        for j in range(k + 1):        # u_j acts through A^{k-j} B
            Gam[k * nx:(k + 1) * nx, j * m:(j + 1) * m] = AB[k - j]
    return Phi, Gam


def _drop_roundoff(M: np.ndarray) -> np.ndarray:
    """A copy of M with entries ≤ SPARSITY_TOLERANCE × max|M| set to exact zeros."""
    M = np.array(M, dtype=float)
    scale = np.abs(M).max(initial=0.0)
    M[np.abs(M) <= SPARSITY_TOLERANCE * scale] = 0.0
    return M


def condensed_qp(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, P: np.ndarray, K: np.ndarray,
                 horizon: int, input_lower: np.ndarray, input_upper: np.ndarray, rate: np.ndarray,
                 attitude_index: tuple[int, ...], attitude_bound: float, soft: bool,
                 soft_penalty: float) -> CondensedQP:
    """Build the condensed QP (see the module docstring) of the discrete model (A, B).

    Parameters
    ----------
    A, B : design model (nx, nx), (nx, m) — discrete
    Q, R, P : state, input and terminal weights; K : (m, nx) — the LQR gain of (A, B, Q, R)
    horizon : int — N
    input_lower, input_upper : (m,) — input perturbation limits about trim [input unit]
    rate : (m,) — largest change per sample [input unit]; ``inf`` for none
    attitude_index : indices of the bounded states in the design state
    attitude_bound : float — b [rad]
    soft : bool — slack the attitude rows (quadratic penalty ``soft_penalty``)
    """
    nx, m = B.shape
    N = int(horizon)
    lo = np.asarray(input_lower, dtype=float)
    hi = np.asarray(input_upper, dtype=float)
    rate = np.asarray(rate, dtype=float)
    if not (np.all(lo < 0) and np.all(hi > 0)):
        raise ArgumentError(f"input limits must bracket the trim (lower < 0 < upper); got {lo} and {hi}")
    if not attitude_bound > 0:
        raise ArgumentError(f"attitude bound must be > 0 rad, got {attitude_bound!r}")
    scale = 0.5 * (hi - lo)
    D = np.tile(scale, N)
    Phi, Gam = prediction_matrices(A, B, N)
    Qbar = np.kron(np.eye(N), Q)
    Qbar[-nx:, -nx:] = P
    H = D[:, None] * (Gam.T @ Qbar @ Gam + np.kron(np.eye(N), R)) * D[None, :]
    H = 0.5 * (H + H.T)
    F = D[:, None] * (Gam.T @ Qbar @ Phi)
    nv = N * m

    # attitude rows: (Γ_a D / b) v − ε ∈ [−1, 1] − (Φ_a ẽ₀ + ref_a) / b
    rows = [k * nx + a for k in range(N) for a in attitude_index]
    Ga = _drop_roundoff(Gam[rows] * D[None, :] / attitude_bound)
    Pa = Phi[rows] / attitude_bound
    na = len(rows)
    ns = na if soft else 0

    # rate rows for k = 1 … N-1, only for inputs with a finite rate: v_k − v_{k-1} ∈ ±r/scale
    rate_inputs = tuple(j for j in range(m) if math.isfinite(rate[j]))
    nr = len(rate_inputs)
    Rt = np.zeros(((N - 1) * nr, nv))
    rate_bound = np.zeros((N - 1) * nr)
    for k in range(1, N):
        for i, j in enumerate(rate_inputs):
            row = (k - 1) * nr + i
            Rt[row, k * m + j] = 1.0
            Rt[row, (k - 1) * m + j] = -1.0
            rate_bound[row] = rate[j] / scale[j]

    Hs = np.zeros((nv + ns, nv + ns))
    Hs[:nv, :nv] = _drop_roundoff(H)
    if soft:
        Hs[nv:, nv:] = float(soft_penalty) * np.eye(ns)
    Acon = np.zeros((nv + Rt.shape[0] + na, nv + ns))
    Acon[:nv, :nv] = np.eye(nv)
    Acon[nv:nv + Rt.shape[0], :nv] = Rt
    Acon[nv + Rt.shape[0]:, :nv] = Ga
    if soft:
        Acon[nv + Rt.shape[0]:, nv:] = -np.eye(na)
    lower = np.concatenate([np.tile(lo / scale, N), -rate_bound, -np.ones(na)])
    upper = np.concatenate([np.tile(hi / scale, N), rate_bound, np.ones(na)])

    # unconstrained optimum: u_k = −K (A − BK)^k ẽ₀
    Acl = A - B @ K
    seq, M = [], np.eye(nx)
    for _ in range(N):
        seq.append(-K @ M)
        M = Acl @ M
    lqr_sequence = np.vstack(seq) / D[:, None]
    tail = -(K @ np.hstack([Phi[-nx:], Gam[-nx:] * D[None, :]])) / scale[:, None]

    def one_step_on(blocks, size):
        """Index map and mask moving every block (start, stop, entries per step) one step on."""
        idx, keep = np.arange(size), np.ones(size)
        for a, b, per in blocks:
            idx[a:b - per] = np.arange(a + per, b)
            keep[b - per:b] = 0.0
        return idx, keep

    n_rate_rows = (N - 1) * nr
    primal_shift, primal_keep = one_step_on([(0, nv, m)] + ([(nv, nv + ns, len(attitude_index))] if soft else []),
                                            nv + ns)
    dual_shift, dual_keep = one_step_on([(0, nv, m), (nv, nv + n_rate_rows, nr),
                                         (nv + n_rate_rows, nv + n_rate_rows + na, len(attitude_index))],
                                        Acon.shape[0])
    G = np.vstack([_drop_roundoff(F), Pa, tail[:, :nx]])
    return CondensedQP(horizon=N, n_states=nx, n_inputs=m, P=sp.csc_matrix(np.triu(Hs)),
                       A=sp.csc_matrix(Acon), lower=lower, upper=upper, G=G,
                       input_scale=scale, input_lower=lo, input_upper=hi, rate=rate, v_lower=lo / scale,
                       v_upper=hi / scale, v_rate=rate / scale, rate_inputs=rate_inputs,
                       attitude_bound=float(attitude_bound), soft=bool(soft), lqr_sequence=lqr_sequence,
                       tail_e=tail[:, :nx].copy(), tail_v=tail[:, nx:].copy(), attitude_index=tuple(attitude_index),
                       n_v=nv, n_variables=nv + ns, n_rows=Acon.shape[0],
                       attitude_rows=slice(nv + n_rate_rows, Acon.shape[0]), n_tail=nv + na,
                       primal_shift=primal_shift, primal_keep=primal_keep, dual_shift=dual_shift, dual_keep=dual_keep)


@dataclass(frozen=True)
class MPCStep:
    """What one sample of the MPC did.

    status : str — OSQP's status of the QP ("solved", "primal infeasible", "maximum iterations
        reached", …)
    status_val : int — its :class:`osqp.SolverStatus` value
    iterations : int — ADMM iterations (of every QP solved this sample)
    solve_time : float — OSQP's own solve time (of every QP solved this sample) [s]
    fallback : str | None — None when the QP's solution was used; "relaxed" when the hard
        attitude bounds were infeasible (or the hard QP did not converge) and the soft QP's
        solution was used; "saturated LQR" when no QP solution could be used
    max_slack : float — largest predicted attitude-bound violation of the solution used [rad]
        (0 for a hard solution, nan for the saturated LQR law)
    u : (m,) array — the input returned [SI]
    """

    status: str
    status_val: int
    iterations: int
    solve_time: float
    fallback: str | None
    max_slack: float
    u: np.ndarray


class _Solver:
    """One OSQP instance for one CondensedQP: set up once, vectors and warm start per solve."""

    def __init__(self, qp: CondensedQP, settings: dict[str, Any], warm_start: bool):
        self.qp = qp
        self.warm_start = warm_start
        self.q = np.zeros(qp.n_variables)
        self.lower = qp.lower.copy()
        self.upper = qp.upper.copy()
        self.osqp = osqp.OSQP()
        self.osqp.setup(qp.P, self.q, qp.A, self.lower, self.upper, **{**settings, "warm_starting": warm_start})
        self.x_warm: np.ndarray | None = None
        self.y_warm: np.ndarray | None = None
        # views of the vectors that change
        m, att = qp.n_inputs, qp.attitude_rows
        self._q_v = self.q[:qp.n_v]
        self._l_att, self._u_att = self.lower[att], self.upper[att]
        self._lo0, self._hi0 = self.lower[:m], self.upper[:m]

    def solve(self, e: np.ndarray, g: np.ndarray, c: np.ndarray, v_prev: np.ndarray):
        """Solve at error ẽ₀ = ``e`` (``g = G e``, ``c`` the free attitude response / b with
        the reference) from the previous scaled input ``v_prev``; returns (OSQP results, v_0 bounds)."""
        qp = self.qp
        self._q_v[:] = g[:qp.n_v]
        np.subtract(-1.0, c, out=self._l_att)
        np.subtract(1.0, c, out=self._u_att)
        lo0, hi0 = self._lo0, self._hi0     # scaled u_0 bounds: input box ∩ rate limit from u_prev
        np.maximum(qp.v_lower, v_prev - qp.v_rate, out=lo0)
        np.minimum(qp.v_upper, v_prev + qp.v_rate, out=hi0)
        solver = self.osqp
        solver.update(q=self.q, l=self.lower, u=self.upper)
        if self.warm_start:
            if self.x_warm is None:
                self.cold_start(e, c)
            solver.warm_start(x=self.x_warm, y=self.y_warm)
        return solver.solve(raise_error=False), lo0, hi0

    def cold_start(self, e: np.ndarray, c: np.ndarray) -> None:
        """Start from the unconstrained optimum (the LQR sequence) with zero duals."""
        qp = self.qp
        x = np.zeros(qp.n_variables)
        v = qp.lqr_sequence @ e
        x[:qp.n_v] = v
        if qp.soft:
            pred = (qp.A[qp.attitude_rows, :qp.n_v] @ v) + c  # predicted attitude / b
            x[qp.n_v:] = pred - np.clip(pred, -1.0, 1.0)
        self.x_warm = x
        self.y_warm = np.zeros(qp.n_rows)

    def shift(self, g: np.ndarray, z: np.ndarray, y: np.ndarray) -> None:
        """Warm start for the next sample (``g = G ẽ₀``): this solution one step on, the LQR
        input of its predicted terminal state appended, duals shifted."""
        qp = self.qp
        xw = z.take(qp.primal_shift)
        xw *= qp.primal_keep
        tail = xw[qp.n_v - qp.n_inputs:qp.n_v]
        np.dot(qp.tail_v, z[:qp.n_v], out=tail)
        tail += g[qp.n_tail:]
        yw = y.take(qp.dual_shift)
        yw *= qp.dual_keep
        self.x_warm, self.y_warm = xw, yw

    def forget(self) -> None:
        self.x_warm = self.y_warm = None


@dataclass
class MPCController(Controller):
    """Linear MPC (see the module docstring); ``step(x, reference) -> u`` like every controller.

    Extra attributes
    ----------------
    qp : CondensedQP — problem matrices, built once
    relaxed : CondensedQP | None — with hard attitude bounds: the soft QP used when they are infeasible
    settings : dict — OSQP settings
    warm_start : bool — shifted warm starts (False: OSQP starts every solve from zero)
    last : MPCStep | None — what the last sample did; ``last_status`` its OSQP status
    info : dict — design data, and the counters ``solves``, ``fallbacks``, ``inaccurate`` and
        ``last_status`` (cleared by :meth:`reset`)
    """

    qp: CondensedQP | None = field(default=None, repr=False)
    relaxed: CondensedQP | None = field(default=None, repr=False)
    settings: dict[str, Any] = field(default_factory=dict, repr=False)
    warm_start: bool = True
    _last: tuple | None = field(default=None, init=False, repr=False)
    _primary: _Solver | None = field(default=None, init=False, repr=False)
    _backup: _Solver | None = field(default=None, init=False, repr=False)
    _v_prev: np.ndarray = field(default=None, init=False, repr=False)

    @property
    def last(self) -> MPCStep | None:
        """What the last sample did (None before the first)."""
        if self._last is None:
            return None
        status, value, iterations, solve_time, fallback, z, qp, u = self._last
        if fallback == _SATURATED:
            slack = math.nan
        else:
            slack = float(np.abs(z[qp.n_v:]).max(initial=0.0)) * qp.attitude_bound
        return MPCStep(status=status, status_val=int(value), iterations=int(iterations), solve_time=float(solve_time),
                       fallback=fallback, max_slack=slack, u=u.copy())

    @property
    def last_status(self) -> str | None:
        """OSQP's status of the last sample's QP (None before the first)."""
        return None if self._last is None else self._last[0]

    @property
    def previous_input(self) -> np.ndarray:
        """The input of the last sample (the rate limits act from it); 0 (trim) after :meth:`reset`."""
        return self._v_prev * self.qp.input_scale

    def reset(self) -> None:
        """Clear integrators, the previous input (back to trim), warm starts and the solve counters."""
        super().reset()
        if self.qp is None:
            raise ArgumentError("MPCController needs its QP (build it with design_mpc)")
        self._v_prev = np.zeros(self.qp.n_inputs)
        # new OSQP instances: ρ adapted during earlier solves is forgotten too (determinism)
        self._primary = _Solver(self.qp, self.settings, self.warm_start)
        self._backup = None if self.relaxed is None else _Solver(self.relaxed, self.settings, self.warm_start)
        self._last = None
        self.info.update(solves=0, fallbacks=0, inaccurate=0, last_status=None)

    def step(self, x: np.ndarray, reference: np.ndarray | None = None) -> np.ndarray:
        """Input perturbations [SI] for state perturbation ``x`` (and reference state).

        One QP per call (two when hard attitude bounds fail); :attr:`last` says what happened.
        """
        e = self._augmented_error(x, reference)
        if not math.isfinite(e.sum()) and not np.isfinite(e).all():
            raise ArgumentError(f"state and reference must be finite, got error {e.tolist()}")
        u = self._solve(e, reference)
        self._advance_integrators(e)
        return u

    def _solve(self, e: np.ndarray, reference: np.ndarray | None) -> np.ndarray:
        qp = self.qp
        m, nv = qp.n_inputs, qp.n_v
        g = qp.G @ e                         # (F ẽ₀, free attitude response / b, tail_e ẽ₀)
        c = g[nv:qp.n_tail]
        if reference is not None:
            ref = np.asarray(reference, dtype=float)[list(qp.attitude_index)]
            c = c + np.tile(ref, qp.horizon) / qp.attitude_bound
        solver = self._primary
        res, lo0, hi0 = solver.solve(e, g, c, self._v_prev)
        info, z = res.info, res.x
        status, iterations, solve_time = info.status_val, info.iter, info.solve_time
        fallback, used = None, status        # used: the status of the solution taken
        if status in ACCEPTED and math.isfinite(z[:m].sum()):
            if self.warm_start:
                solver.shift(g, z, res.y)
        else:
            solver.forget()
            fallback = _SATURATED
            if self._backup is not None:     # hard bounds failed: the soft QP
                solver = self._backup
                res_b, _, _ = solver.solve(e, g, c, self._v_prev)
                iterations += res_b.info.iter
                solve_time += res_b.info.solve_time
                if res_b.info.status_val in ACCEPTED and math.isfinite(res_b.x[:m].sum()):
                    fallback, z, used = _RELAXED, res_b.x, res_b.info.status_val
                    if self.warm_start:
                        solver.shift(g, z, res_b.y)
                else:
                    solver.forget()
        if fallback == _SATURATED:           # the LQR law, saturated to the input and rate limits
            v = np.minimum(np.maximum((self.K @ e) / -qp.input_scale, lo0), hi0)
        else:
            v = np.minimum(np.maximum(z[:m], lo0), hi0)
            if used == _INACCURATE:
                self.info["inaccurate"] += 1
        if fallback is not None:
            self.info["fallbacks"] += 1
        self._v_prev = v
        u = v * qp.input_scale
        self.info["solves"] += 1
        self.info["last_status"] = info.status
        self._last = (info.status, status, iterations, solve_time, fallback, z, solver.qp, u)
        return u



def osqp_settings(spec: ControllerSpec) -> dict[str, Any]:
    """OSQP settings from the spec's ``[mpc]`` table (deterministic: fixed ρ-update interval)."""
    mpc = spec.mpc
    return {"eps_abs": mpc["tolerance"], "eps_rel": mpc["tolerance"], "max_iter": int(mpc["max_iterations"]),
            "polishing": False, "verbose": False,
            "check_termination": 1,       # a warm start at the optimum stops after one iteration
            "adaptive_rho": True, "adaptive_rho_interval": 50}


def design_mpc(plant: Plant, spec: ControllerSpec, *, warm_start: bool = True) -> MPCController:
    """Linear MPC from the spec on the discrete design plant (see the module docstring).

    ``warm_start = False`` makes OSQP start every solve from zero (for comparisons).
    """
    if not spec.discrete:
        raise ArgumentError(f"{spec.path}: MPC works on the discrete plant; the spec asks for {spec.time!r}")
    plant.require_stabilizable()
    A, B, dt = design_matrices(plant, spec)
    Q, R = bryson_weights(plant, spec)
    lqr = lqr_gain(A, B, Q, R, dt)
    mpc = spec.mpc
    m = B.shape[1]
    rate = plant.limits.per_beat(dt) if mpc["rate_limits"] else np.full(m, math.inf)
    attitude_index = tuple(STATES.index(s) for s in BOUNDED)

    def build(soft: bool) -> CondensedQP:
        return condensed_qp(A, B, Q, R, lqr.S, lqr.K, mpc["horizon"], plant.limits.lower, plant.limits.upper, rate,
                            attitude_index, mpc["attitude_bound"], soft, mpc["soft_penalty"])

    qp = build(mpc["soft_constraints"])
    info = {"riccati_residual": lqr.riccati_residual(), "horizon": qp.horizon, "formulation": "condensed",
            "qp_variables": qp.n_variables, "qp_rows": qp.n_rows, "attitude_bound": qp.attitude_bound,
            "soft_constraints": qp.soft, "soft_penalty": float(mpc["soft_penalty"]),
            "rate_limits": bool(mpc["rate_limits"]), "solver": f"osqp {osqp.__version__}"}
    return MPCController(name=spec.name, kind="mpc", plant=plant, spec=spec, dt=dt, K=lqr.K,
                         closed_loop_eigenvalues=lqr.eigenvalues, integral=spec.integral_action, info=info,
                         qp=qp, relaxed=None if qp.soft else build(True), settings=osqp_settings(spec),
                         warm_start=warm_start)
