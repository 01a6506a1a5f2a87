"""The condensed QP of the linear MPC (see :mod:`mavctl.controllers.mpc`), built once per design."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ...errors import ArgumentError

#: States bounded by ``[mpc] attitude_bound``.
BOUNDED: tuple[str, ...] = ("phi_b", "theta_b")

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
    model_A : (nx, nx) — the design model's A (the preview's reference offsets use its plant block)
    preview_G : (N m + 2N + m, N nx) — what the stacked reference offsets D = (d_0 … d_{N-1}) add to
        ``G @ ẽ₀`` (the predicted errors are Φ ẽ₀ + Γ U + Λ D, see :func:`preview_matrix`)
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
    model_A: np.ndarray
    preview_G: np.ndarray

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


def preview_matrix(A: np.ndarray, horizon: int) -> np.ndarray:
    """Λ (N nx, N nx) with (ẽ_1 … ẽ_N) = Φ ẽ₀ + Γ U + Λ (d_0 … d_{N-1}): block (k, j) = A^{k−j} for j ≤ k.

    d_k is what the reference adds to the error model ẽ_{k+1} = A ẽ_k + B u_k + d_k when it moves:
    for x_{k+1} = A x_k + B u_k and ẽ_k = x_k − r_k, d_k = A r_k − r_{k+1} (0 for a reference at rest
    at an equilibrium: a position or heading command)."""
    nx = A.shape[0]
    powers = [np.eye(nx)]
    for _ in range(horizon - 1):
        powers.append(A @ powers[-1])
    Lam = np.zeros((horizon * nx, horizon * nx))
    for k in range(horizon):
        for j in range(k + 1):
            Lam[k * nx:(k + 1) * nx, j * nx:(j + 1) * nx] = powers[k - j]
    return Lam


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
    """Build the condensed QP (see :mod:`mavctl.controllers.mpc`) of the discrete model (A, B).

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
    rate_inputs, Rt, rate_bound = _rate_rows(rate, scale, N)
    n_rate_rows = Rt.shape[0]

    Hs = np.zeros((nv + ns, nv + ns))
    Hs[:nv, :nv] = _drop_roundoff(H)
    if soft:
        Hs[nv:, nv:] = float(soft_penalty) * np.eye(ns)
    Acon = np.zeros((nv + n_rate_rows + na, nv + ns))
    Acon[:nv, :nv] = np.eye(nv)
    Acon[nv:nv + n_rate_rows, :nv] = Rt
    Acon[nv + n_rate_rows:, :nv] = Ga
    if soft:
        Acon[nv + n_rate_rows:, nv:] = -np.eye(na)
    lower = np.concatenate([np.tile(lo / scale, N), -rate_bound, -np.ones(na)])
    upper = np.concatenate([np.tile(hi / scale, N), rate_bound, np.ones(na)])

    lqr_sequence = _lqr_sequence(A, B, K, N) / D[:, None]
    tail = -(K @ np.hstack([Phi[-nx:], Gam[-nx:] * D[None, :]])) / scale[:, None]
    per_att = len(attitude_index)
    primal_shift, primal_keep = _one_step_on([(0, nv, m)] + ([(nv, nv + ns, per_att)] if soft else []), nv + ns)
    dual_shift, dual_keep = _one_step_on([(0, nv, m), (nv, nv + n_rate_rows, len(rate_inputs)),
                                          (nv + n_rate_rows, nv + n_rate_rows + na, per_att)], Acon.shape[0])
    G = np.vstack([_drop_roundoff(F), Pa, tail[:, :nx]])
    Lam = preview_matrix(A, N)
    preview_G = np.vstack([D[:, None] * (Gam.T @ Qbar @ Lam), Lam[rows] / attitude_bound,
                           -(K @ Lam[-nx:]) / scale[:, None]])
    return CondensedQP(horizon=N, n_states=nx, n_inputs=m, P=sp.csc_matrix(np.triu(Hs)),
                       A=sp.csc_matrix(Acon), lower=lower, upper=upper, G=G,
                       input_scale=scale, input_lower=lo, input_upper=hi, rate=rate, v_lower=lo / scale,
                       v_upper=hi / scale, v_rate=rate / scale, rate_inputs=rate_inputs,
                       attitude_bound=float(attitude_bound), soft=bool(soft), lqr_sequence=lqr_sequence,
                       tail_e=tail[:, :nx].copy(), tail_v=tail[:, nx:].copy(), attitude_index=tuple(attitude_index),
                       n_v=nv, n_variables=nv + ns, n_rows=Acon.shape[0],
                       attitude_rows=slice(nv + n_rate_rows, Acon.shape[0]), n_tail=nv + na,
                       primal_shift=primal_shift, primal_keep=primal_keep, dual_shift=dual_shift, dual_keep=dual_keep,
                       model_A=np.array(A, dtype=float), preview_G=preview_G)


def _rate_rows(rate: np.ndarray, scale: np.ndarray, N: int) -> tuple[tuple[int, ...], np.ndarray, np.ndarray]:
    """Rate rows for k = 1 … N−1, only for inputs with a finite rate: v_k − v_{k−1} ∈ ±r/scale.

    Returns (the rate-limited inputs, rows ((N−1)·nr, N·m), their bound)."""
    m = len(scale)
    rate_inputs = tuple(j for j in range(m) if math.isfinite(rate[j]))
    nr = len(rate_inputs)
    Rt = np.zeros(((N - 1) * nr, N * m))
    rate_bound = np.zeros((N - 1) * nr)
    for k in range(1, N):
        for i, j in enumerate(rate_inputs):
            row = (k - 1) * nr + i
            Rt[row, k * m + j] = 1.0
            Rt[row, (k - 1) * m + j] = -1.0
            rate_bound[row] = rate[j] / scale[j]
    return rate_inputs, Rt, rate_bound


def _lqr_sequence(A: np.ndarray, B: np.ndarray, K: np.ndarray, N: int) -> np.ndarray:
    """The unconstrained optimum (N m, nx): u_k = −K (A − BK)^k ẽ₀."""
    Acl = A - B @ K
    seq, M = [], np.eye(A.shape[0])
    for _ in range(N):
        seq.append(-K @ M)
        M = Acl @ M
    return np.vstack(seq)


def _one_step_on(blocks: list[tuple[int, int, int]], size: int) -> tuple[np.ndarray, np.ndarray]:
    """Index map and mask moving every block (start, stop, entries per step) one step on."""
    idx, keep = np.arange(size), np.ones(size)
    for a, b, per in blocks:
        idx[a:b - per] = np.arange(a + per, b)
        keep[b - per:b] = 0.0
    return idx, keep
