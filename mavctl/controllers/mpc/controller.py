"""The linear MPC law: OSQP on the condensed QP, warm starts and fallbacks (see :mod:`mavctl.controllers.mpc`)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any, Mapping

import control
import numpy as np
import osqp

from ...errors import SpecFileError
from ...frames import to_heading_frame
from ...plant import Plant
from ...signals import STATES
from ..base import INTEGRATED, Controller, Design, bryson_weights, design_matrices
from ..lqr import lqr_gain
from ..spec import ControllerSpec, MPCOptions
from .qp import BOUNDED, CondensedQP, condensed_qp

#: OSQP statuses whose solution is used; every other status triggers the fallback.
ACCEPTED: frozenset[int] = frozenset({int(osqp.SolverStatus.OSQP_SOLVED),
                                      int(osqp.SolverStatus.OSQP_SOLVED_INACCURATE)})
_INACCURATE = int(osqp.SolverStatus.OSQP_SOLVED_INACCURATE)

_IX, _IY, _IPSI = STATES.index("x"), STATES.index("y"), STATES.index("psi_b")

#: ``MPCStep.fallback`` values.
_RELAXED, _SATURATED = "relaxed", "saturated LQR"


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

    def __init__(self, qp: CondensedQP, settings: Mapping[str, Any], warm_start: bool):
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


@dataclass(frozen=True, eq=False)
class MPCDesign(Design):
    """A linear MPC design: the :class:`~.base.Design` fields (K, eigenvalues: the discrete LQR of the
    same Q, R, the law while no constraint is active) and

    Q, R, P : arrays — stage, input and terminal (Riccati) weights, SI, with the integrators
    qp : CondensedQP — the problem, built once
    relaxed : CondensedQP | None — with hard attitude bounds the soft QP used when they are
        infeasible; None when ``qp`` is soft already
    settings : mapping — OSQP settings (:func:`osqp_settings`)
    options : MPCOptions — the spec's ``[mpc]``
    riccati_residual : float — of the LQR [-]
    solver : str — "osqp <version>"
    """

    Q: np.ndarray
    R: np.ndarray
    P: np.ndarray
    qp: CondensedQP
    relaxed: CondensedQP | None
    settings: Mapping[str, Any]
    options: MPCOptions
    riccati_residual: float
    solver: str

    def extras(self) -> dict[str, Any]:
        return {"riccati_residual": self.riccati_residual, "horizon": self.qp.horizon, "formulation": "condensed",
                "qp_variables": self.qp.n_variables, "qp_rows": self.qp.n_rows,
                "attitude_bound": self.qp.attitude_bound, "soft_constraints": self.qp.soft,
                "soft_penalty": float(self.options.soft_penalty), "rate_limits": bool(self.options.rate_limits),
                "solver": self.solver}


@dataclass(init=False, eq=False)
class MPCController(Controller):
    """Linear MPC (see :mod:`mavctl.controllers.mpc`); ``step(x, reference) -> u`` like every controller.

    design : MPCDesign — qp, relaxed, settings are also attributes of the controller
    warm_start : bool — shifted warm starts (False: OSQP starts every solve from zero)
    preview : bool — use the future reference over the horizon (True: :attr:`preview_samples` is
        the horizon, so the closed loop passes ``step(…, preview=…)``; False: the current point only)
    last : MPCStep | None — what the last sample did; ``last_status`` its OSQP status
    solves, fallbacks, inaccurate : int — counters since :meth:`reset` (also in ``info``)
    """

    design: MPCDesign
    warm_start: bool = True
    preview: bool = True
    design_type = MPCDesign

    @property
    def preview_samples(self) -> int:
        """How many future reference samples :meth:`step` takes (the horizon N; 0 without preview)."""
        return self.qp.horizon if self.preview else 0

    qp = property(lambda self: self.design.qp, doc="the condensed QP")
    relaxed = property(lambda self: self.design.relaxed, doc="the soft QP behind hard bounds (or None)")
    settings = property(lambda self: self.design.settings, doc="OSQP settings")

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

    def diagnostics(self) -> dict[str, Any]:
        return {"solves": self.solves, "fallbacks": self.fallbacks, "inaccurate": self.inaccurate,
                "last_status": self.last_status}

    def _solvers(self, warm_start: bool) -> tuple[_Solver, _Solver | None]:
        """New OSQP instances for the QP and the relaxed QP (if any)."""
        backup = None if self.relaxed is None else _Solver(self.relaxed, self.settings, warm_start)
        return _Solver(self.qp, self.settings, warm_start), backup

    def reset(self) -> None:
        """Clear integrators, the previous input (back to trim), warm starts and the solve counters."""
        super().reset()
        self._v_prev = np.zeros(self.qp.n_inputs)
        # new OSQP instances: ρ adapted during earlier solves is forgotten too (determinism)
        self._primary, self._backup = self._solvers(self.warm_start)
        self._last = None
        self.solves = self.fallbacks = self.inaccurate = 0

    def step(self, x: np.ndarray, reference: np.ndarray | None = None, *,
             preview: np.ndarray | None = None) -> np.ndarray:
        """Input perturbations [SI] for state perturbation ``x`` (and reference state).

        preview : (N', 12) — the reference at the next N' samples [SI] (the closed loop passes
            :attr:`preview_samples` of them); the cost then tracks r_1 … r_N instead of holding
            ``reference`` (fewer than N: the last is held; ignored when ``preview`` is off)
        One QP per call (two when hard attitude bounds fail); :attr:`last` says what happened.
        """
        e = self._augmented_error(x, reference, self._xi)
        future = self._future(x, reference, preview) if preview is not None and self.preview else None
        v, fallback, used, record = self._law(e, reference, self._v_prev, self._primary, self._backup, future)
        if fallback != _SATURATED and used == _INACCURATE:
            self.inaccurate += 1
        if fallback is not None:
            self.fallbacks += 1
            self._count_fallback(f"{fallback} ({record[0]})")
        self._v_prev = v
        u = v * self.qp.input_scale
        self.solves += 1
        self._last = (*record, u)
        self._advance_integrators(e)
        return u

    def _future(self, x: np.ndarray, reference: np.ndarray | None, preview: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
        """(the stacked reference offsets D = (d_0 … d_{N-1}) of :func:`~.qp.preview_matrix`, the
        reference attitudes r_1 … r_N of the bounded angles ÷ b) for the previewed references.

        Positions are turned into the heading frame of the current ψ_b (as the error is), headings
        unwrapped along the preview; d_k = A r_k − r_{k+1} with A the design model's plant block."""
        qp = self.qp
        N, nx = qp.horizon, qp.n_states
        r0 = np.zeros(len(STATES)) if reference is None else self._checked("reference", reference)
        ahead = self._checked_rows("preview", preview, "preview reference")
        ahead = ahead[np.minimum(np.arange(N), len(ahead) - 1)]
        r = np.vstack([r0, ahead])
        x = np.asarray(x, dtype=float)
        r[:, _IX], r[:, _IY] = to_heading_frame(r[:, _IX], r[:, _IY], x[_IPSI])
        r[:, _IPSI] = np.unwrap(r[:, _IPSI])
        n = len(STATES)
        d = np.zeros((N, nx))
        d[:, :n] = r[:-1] @ qp.model_A[:n, :n].T - r[1:]
        return d.ravel(), r[1:, list(qp.attitude_index)].ravel() / qp.attitude_bound

    def _law(self, e: np.ndarray, reference: np.ndarray | None, v_prev: np.ndarray, primary: _Solver,
             backup: _Solver | None, future: tuple[np.ndarray, np.ndarray] | None = None
             ) -> tuple[np.ndarray, str | None, int, tuple]:
        """One sample on the given solvers (they keep the warm start; nothing else changes);
        ``future``: :meth:`_future` of a preview, else the reference is held over the horizon.

        Returns (scaled input v, fallback, status of the solution used, (status, status value,
        iterations, solve time, fallback, solution, its QP))."""
        qp = self.qp
        m, nv = qp.n_inputs, qp.n_v
        g = qp.G @ e                         # (F ẽ₀, free attitude response / b, tail_e ẽ₀)
        if future is not None:
            g = g + qp.preview_G @ future[0]
        c = g[nv:qp.n_tail]
        if future is not None:
            c = c + future[1]
        elif reference is not None:
            ref = np.asarray(reference, dtype=float)[list(qp.attitude_index)]
            c = c + np.tile(ref, qp.horizon) / qp.attitude_bound
        solver = primary
        res, lo0, hi0 = solver.solve(e, g, c, v_prev)
        info, z = res.info, res.x
        status, iterations, solve_time = info.status_val, info.iter, info.solve_time
        fallback, used = None, status        # used: the status of the solution taken
        if status in ACCEPTED and math.isfinite(z[:m].sum()):
            if solver.warm_start:
                solver.shift(g, z, res.y)
        else:
            solver.forget()
            fallback = _SATURATED
            if backup is not None:           # hard bounds failed: the soft QP
                solver = backup
                res_b, _, _ = solver.solve(e, g, c, v_prev)
                iterations += res_b.info.iter
                solve_time += res_b.info.solve_time
                if res_b.info.status_val in ACCEPTED and math.isfinite(res_b.x[:m].sum()):
                    fallback, z, used = _RELAXED, res_b.x, res_b.info.status_val
                    if solver.warm_start:
                        solver.shift(g, z, res_b.y)
                else:
                    solver.forget()
        if fallback == _SATURATED:           # the LQR law, saturated to the input and rate limits
            v = np.minimum(np.maximum((self.K @ e) / -qp.input_scale, lo0), hi0)
        else:
            v = np.minimum(np.maximum(z[:m], lo0), hi0)
        return v, fallback, used, (info.status, status, iterations, solve_time, fallback, z, solver.qp)

    def as_iosystem(self) -> control.NonlinearIOSystem:
        """The law as a discrete python-control ``nlsys`` at dt: inputs the plant's states
        (:data:`STATES`), outputs the plant's inputs; states the x, y, z integrators (under
        integral action) and, with rate-limited inputs, the previous input (``<input>_previous``).
        The output solves the QP afresh (new OSQP instances, cold start, no reference) on every
        evaluation: a pure function of the state and input, so it equals :meth:`step` from the
        same integrators and previous input (warm starts change only the iterations)."""
        k = len(INTEGRATED) if self.integral else 0
        m = self.qp.n_inputs
        carry = bool(self.qp.rate_inputs)

        def law(s, x):
            s = np.asarray(s, dtype=float)
            v_prev = s[k:k + m] / self.qp.input_scale if carry else np.zeros(m)
            e = self._augmented_error(x, None, s[:k] if k else np.zeros(len(INTEGRATED)))
            v = self._law(e, None, v_prev, *self._solvers(False))[0]
            return e, v * self.qp.input_scale

        def update(t, s, x, params=None):
            e, u = law(s, x)
            xi = np.asarray(s[:k]) + self.sample_time * e[[STATES.index(i) for i in INTEGRATED]][:k]
            return np.concatenate([xi] + ([u] if carry else []))

        states = [f"integral_{s}" for s in INTEGRATED][:k] + ([f"{u}_previous" for u in self.inputs] if carry else [])
        return control.nlsys(update, lambda t, s, x, params=None: law(s, x)[1], inputs=list(STATES),
                             outputs=list(self.inputs), states=states, dt=self.dt, name=f"{self.name}[law]")


def osqp_settings(options: MPCOptions) -> dict[str, Any]:
    """OSQP settings from a spec's ``[mpc]`` (deterministic: fixed ρ-update interval)."""
    return {"eps_abs": options.tolerance, "eps_rel": options.tolerance, "max_iter": int(options.max_iterations),
            "polishing": False, "verbose": False,
            "check_termination": 1,       # a warm start at the optimum stops after one iteration
            "adaptive_rho": True, "adaptive_rho_interval": 50}


def design_mpc(plant: Plant, spec: ControllerSpec, *, warm_start: bool = True) -> MPCController:
    """Linear MPC from the spec on the discrete design plant (see :mod:`mavctl.controllers.mpc`).

    ``warm_start = False`` makes OSQP start every solve from zero (for comparisons).
    """
    if not spec.discrete:
        raise SpecFileError(f"{spec.path}: time: mpc works on the discrete plant; got {spec.time!r}")
    plant.require_stabilizable()
    A, B, dt = design_matrices(plant, spec)
    Q, R = bryson_weights(plant, spec)
    lqr = lqr_gain(A, B, Q, R, dt)
    opts = spec.mpc
    m = B.shape[1]
    rate = plant.limits.per_beat(dt) if opts.rate_limits else np.full(m, math.inf)
    attitude_index = tuple(STATES.index(s) for s in BOUNDED)

    def build(soft: bool) -> CondensedQP:
        return condensed_qp(A, B, Q, R, lqr.S, lqr.K, opts.horizon, plant.limits.lower, plant.limits.upper, rate,
                            attitude_index, opts.attitude_bound, soft, opts.soft_penalty)

    qp = build(opts.soft_constraints)
    design = MPCDesign(name=spec.name, kind="mpc", plant=plant, spec=spec, dt=dt, K=lqr.K,
                       closed_loop_eigenvalues=lqr.eigenvalues, integral=spec.integral_action, Q=Q, R=R, P=lqr.S,
                       qp=qp, relaxed=None if qp.soft else build(True),
                       settings=MappingProxyType(osqp_settings(opts)), options=opts,
                       riccati_residual=lqr.riccati_residual(), solver=f"osqp {osqp.__version__}")
    return MPCController(design, warm_start=warm_start)
