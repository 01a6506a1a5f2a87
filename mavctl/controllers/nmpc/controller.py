"""The NMPC design and its runtime law: one NLP solve per sample, warm starts and the LQR
fallback (see :mod:`mavctl.controllers.nmpc`)."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import casadi as ca
import control
import numpy as np

from ...errors import SpecFileError
from ...plant import Plant
from ...signals import STATES
from ..base import INTEGRATED, Controller, Design, augment_with_integrators, bryson_weights
from ..lqr import lqr_gain
from ..spec import ControllerSpec, NMPCOptions
from .ocp import OCP, SQP_BUDGET, build_ocp
from .prediction import N_STATES, PredictionModel, prediction_model

_IPSI = STATES.index("psi_b")


@dataclass(frozen=True, eq=False)
class NMPCDesign(Design):
    """An NMPC design: the :class:`~.base.Design` fields (K, eigenvalues: the discrete LQR of the
    linearized prediction model with the same Q, R — the law near hover, z-plane) and

    prediction : PredictionModel
    A, B : the linearized prediction model (with the integrators) K was designed on; for the
        default quadratic wrench model the ZOH plant of :meth:`Controller.design_model` to round-off
    Q, R, P : stage, input and terminal weights (SI, augmented with the integrators)
    ocp : OCP — the optimal-control problem and its solver (one reference held over the horizon)
    preview_ocp : OCP | None — the same with a reference per stage (``step(…, preview=…)``)
    options : NMPCOptions — the spec's ``[nmpc]``
    riccati_residual : float — of the LQR [-]
    """

    prediction: PredictionModel
    A: np.ndarray
    B: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    P: np.ndarray
    ocp: OCP
    options: NMPCOptions
    riccati_residual: float
    preview_ocp: OCP | None = None

    @property
    def horizon(self) -> int:
        return int(self.options.horizon)

    def extras(self) -> dict[str, Any]:
        o = self.options
        out = {"prediction_model": self.prediction.description, "solver": o.solver,
               "qpsol": o.qpsol if o.solver == "sqpmethod" else None,
               "hessian": "exact" if o.solver == "fatrop" else o.hessian, "horizon": self.horizon,
               "max_iterations": int(o.max_iterations), "jit": self.ocp.jit, "riccati_residual": self.riccati_residual}
        if self.ocp.jit_error:
            out["jit_error"] = self.ocp.jit_error
        return out


@dataclass(frozen=True)
class _Solve:
    """One NLP solve: the input [SI] (clipped), whether the solution was used, status, iterations, and
    the solution (w, λ_x, λ_g): DMs from sqpmethod, numpy arrays from the direct real-time iteration."""

    u: np.ndarray
    ok: bool
    status: str
    iterations: int | None
    solution: tuple | None


@dataclass(init=False, eq=False)
class NMPCController(Controller):
    """Nonlinear MPC (see :mod:`mavctl.controllers.nmpc`); ``step(x, reference) -> u`` like every controller.

    design : NMPCDesign — prediction, Q, R, P, horizon are also attributes of the controller
    warm_start : bool — shift the previous solution (False: cold start every sample)
    preview : bool — use the future reference over the horizon (True: :attr:`preview_samples` is
        the horizon; False: the current point only)
    direct : bool — solve with the OCP's direct real-time iteration where it has one
        (:attr:`OCP.rti`: sqpmethod's one iteration, ~1.4× cheaper per step); False: sqpmethod itself
    solves, fallbacks : int; last_status : str | None; last_iterations : int | None;
    last_solve_time : float [s] — since :meth:`reset` (also in ``info``)
    """

    design: NMPCDesign
    warm_start: bool = True
    preview: bool = True
    direct: bool = True
    design_type = NMPCDesign

    @property
    def preview_samples(self) -> int:
        """How many future reference samples :meth:`step` takes (the horizon N; 0 without preview)."""
        return self.horizon if self.preview and self.design.preview_ocp is not None else 0

    prediction = property(lambda self: self.design.prediction, doc="the prediction model")
    Q = property(lambda self: self.design.Q, doc="stage weight (SI, with the integrators)")
    R = property(lambda self: self.design.R, doc="input weight (SI)")
    P = property(lambda self: self.design.P, doc="terminal weight (SI, with the integrators)")
    horizon = property(lambda self: self.design.horizon, doc="N [samples]")

    def reset(self) -> None:
        """Clear the integrators, the warm start, the previous input and the solve counters."""
        super().reset()
        self._w = self._lam_x = self._lam_g = None
        self._u_prev = np.zeros(len(self.plant.inputs))
        lim = self.plant.limits
        slack = 1e-6 * (lim.upper - lim.lower)      # a solution's first input may pass a limit by this
        self._usable = (lim.lower - slack, lim.upper + slack)
        self.last_solve_time = math.nan
        self.solves = self.fallbacks = 0
        self.last_status: str | None = None
        self.last_iterations: int | None = None

    def diagnostics(self) -> dict[str, Any]:
        return {"solves": self.solves, "fallbacks": self.fallbacks, "last_status": self.last_status,
                "last_iterations": self.last_iterations}

    @property
    def previous_input(self) -> np.ndarray:
        return self._u_prev.copy()

    def _parameters(self, x: np.ndarray, reference: np.ndarray | None, xi: np.ndarray, u_prev: np.ndarray,
                    preview: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(error ẽ, the OCP's parameter vector p, numpy) at state ``x`` with integrators ``xi``;
        with ``preview`` (N', 12) the per-stage references of :attr:`NMPCDesign.preview_ocp`."""
        e = self._augmented_error(x, reference, xi)   # refuses a non-finite or huge state
        x = np.asarray(x, dtype=float)
        ref = np.zeros(N_STATES) if reference is None else np.array(reference, dtype=float)
        ref[_IPSI] = x[_IPSI] - e[_IPSI]      # the reference heading nearest the current one (wrapped error)
        ocp = self.design.ocp
        refs = ref[None, :]
        if preview is not None:
            ahead = self._checked_rows("preview", preview, "preview reference")
            refs = np.vstack([ref, ahead[np.minimum(np.arange(self.horizon), len(ahead) - 1)]])
            refs[:, _IPSI] = ref[_IPSI] + np.unwrap(refs[:, _IPSI]) - np.unwrap(refs[:, _IPSI])[0]
        xa = np.concatenate([x] + ([xi] if self.integral else []) + ([u_prev] if ocp.rate_limits else []))
        return e, np.concatenate([xa / ocp.x_scale, (refs / ocp.x_scale[:N_STATES]).ravel()])

    def step(self, x: np.ndarray, reference: np.ndarray | None = None, *,
             preview: np.ndarray | None = None) -> np.ndarray:
        """Input perturbations [SI] for state perturbation ``x`` (and reference state): one NLP solve.

        preview : (N', 12) — the reference at the next N' samples [SI] (the closed loop passes
            :attr:`preview_samples`); stage k then tracks r_k (fewer than N: the last is held;
            ignored when ``preview`` is off)."""
        use = preview is not None and self.preview_samples > 0
        e, p = self._parameters(x, reference, self._xi, self._u_prev, preview if use else None)
        ocp = self.design.preview_ocp if use else self.design.ocp
        warm = self._w is not None and self.warm_start
        start = (self._w, self._lam_x, self._lam_g) if warm else None
        t0 = time.perf_counter()
        s = self._solve(p, e, start, self._u_prev, ocp)
        self.last_solve_time = time.perf_counter() - t0
        if s.iterations is not None:
            self.last_iterations = s.iterations
        if not s.ok:
            self._w = self._lam_x = self._lam_g = None
            self.fallbacks += 1
            self._count_fallback(f"LQR ({s.status})")
        elif self.warm_start:
            self._w, self._lam_x, self._lam_g = self._shifted(ocp, s.solution, p)
        self._u_prev = s.u
        self.solves += 1
        self.last_status = s.status
        self._advance_integrators(e, s.u)
        return s.u

    def _uses_rti(self, ocp: OCP) -> bool:
        return self.direct and ocp.rti is not None

    def _shifted(self, ocp: OCP, solution: tuple, p: np.ndarray) -> tuple:
        """The warm start of the next sample: ``solution`` shifted by one stage (numpy for the direct
        real-time iteration, DMs for sqpmethod: each path keeps its own kind of arrays)."""
        if self._uses_rti(ocp):
            return tuple(ocp.numeric_shift(*(_array(v) for v in solution), p))
        return ocp.shift(*solution, ca.DM(p))

    def _solve(self, p: np.ndarray, e: np.ndarray, start: tuple | None, u_prev: np.ndarray,
               ocp: OCP | None = None) -> _Solve:
        """One NLP solve of ``ocp`` (default: the design's, without preview) from ``start`` (w, λ_x, λ_g;
        None: the cold start); no state changes.  A failed solve gives the LQR law; the input is
        clipped to the input (and rate) limits.  Both OCPs have the same variables: warm starts carry over."""
        ocp = self.design.ocp if ocp is None else ocp
        status, ok, iterations, sol, u = "exception", False, None, None, None
        direct = self._uses_rti(ocp)
        if direct:
            ocp.rti.build()          # once per OCP; outside the try: a build error is not a failed solve
        try:
            status, ok, iterations, sol = (_rti_solve if direct else _sqpmethod_solve)(ocp, p, start)
            w = _array(sol[0])
            u = w[ocp.u0] * ocp.u_scale
            lo, hi = self._usable
            ok = ok and math.isfinite(float(w.sum())) and bool((u >= lo).all()) and bool((u <= hi).all())
        except RuntimeError as exc:  # a solver plugin raised: treat as a failed solve
            status = f"exception: {str(exc).strip().splitlines()[-1][:200]}"
        if not ok:
            u = -self.K @ e
        u = self.plant.limits.clip(u)
        if ocp.rate_limits:
            step = self.plant.limits.per_beat(self.sample_time)
            u = np.clip(u, u_prev - step, u_prev + step)
        return _Solve(u=u, ok=ok, status=status, iterations=iterations, solution=sol)

    def as_iosystem(self) -> control.NonlinearIOSystem:
        """The law as a discrete python-control ``nlsys`` at dt: inputs the plant's states
        (:data:`STATES`), outputs the plant's inputs; states the x, y, z integrators (under
        integral action) and, with rate limits, the previous input (``<input>_previous``).
        The output solves the OCP from the cold start (no warm start, no reference) on every
        evaluation: a pure function of the state and input."""
        k = len(INTEGRATED) if self.integral else 0
        m = len(self.inputs)
        carry = self.design.ocp.rate_limits

        def law(s, x):
            s = np.asarray(s, dtype=float)
            xi = s[:k] if k else np.zeros(len(INTEGRATED))
            u_prev = s[k:k + m] if carry else np.zeros(m)
            e, p = self._parameters(x, None, xi, u_prev)
            return e, self._solve(p, e, None, u_prev).u

        def update(t, s, x, params=None):
            e, u = law(s, x)
            lim = self.plant.limits
            xi = np.asarray(s[:k], dtype=float)
            if k and not (np.any(u > lim.upper) or np.any(u < lim.lower)):
                xi = xi + self.sample_time * e[[STATES.index(i) for i in INTEGRATED]]
            return np.concatenate([xi] + ([u] if carry else []))

        states = [f"integral_{s}" for s in INTEGRATED][:k] + ([f"{u}_previous" for u in self.inputs] if carry else [])
        return control.nlsys(update, lambda t, s, x, params=None: law(s, x)[1], inputs=list(STATES),
                             outputs=list(self.inputs), states=states, dt=self.dt, name=f"{self.name}[law]")


def design_nmpc(plant: Plant, spec: ControllerSpec, *, warm_start: bool = True, direct: bool = True) -> NMPCController:
    """An NMPC controller on ``plant`` (its vehicle, trim, inputs and limits) from the spec's ``[nmpc]``
    (``warm_start``, ``direct``: see :class:`NMPCController`).

    ``K`` and ``closed_loop_eigenvalues`` are those of the discrete LQR of the linearized
    prediction model (z-plane) with the same Q, R — the NMPC's law near hover.
    """
    if not spec.discrete:
        raise SpecFileError(f"{spec.path}: time: nmpc works on the discrete plant; got {spec.time!r}")
    plant.require_stabilizable()
    pm = prediction_model(plant, spec)
    Ad, Bd = pm.linearize()
    integral = bool(spec.integral_action)
    dt = pm.dt
    A, B = augment_with_integrators(Ad, Bd, dt) if integral else (Ad, Bd)
    Q, R = bryson_weights(plant, spec)
    lq = lqr_gain(A, B, Q, R, dt)
    ocp = build_ocp(plant, spec.nmpc, pm, Q, R, lq.S, lq.K, spec.path)
    preview_ocp = build_ocp(plant, spec.nmpc, pm, Q, R, lq.S, lq.K, spec.path, preview=True)
    design = NMPCDesign(name=spec.name, kind="nmpc", plant=plant, spec=spec, dt=dt, K=lq.K,
                        closed_loop_eigenvalues=lq.eigenvalues, integral=integral, prediction=pm, A=A, B=B,
                        Q=Q, R=R, P=lq.S, ocp=ocp, options=spec.nmpc, riccati_residual=lq.riccati_residual(),
                        preview_ocp=preview_ocp)
    return NMPCController(design, warm_start=warm_start, direct=direct)


def _array(v) -> np.ndarray:
    """A vector as a 1-D numpy array (a DM's nonzeros; a numpy array as it is)."""
    return np.array(v.nonzeros()) if isinstance(v, ca.DM) else np.asarray(v, dtype=float)


def _sqpmethod_solve(ocp: OCP, p: np.ndarray, start: tuple | None) -> tuple[str, bool, int, tuple]:
    """(status, usable, iterations, (w, λ_x, λ_g) as DMs) of the OCP's nlpsol from ``start`` (None: cold).
    Usable: the solver's success, or — sqpmethod — its iteration budget (:data:`SQP_BUDGET`)."""
    p = ca.DM(p)
    if start is None:
        start = (ocp.cold_start(p), ca.DM.zeros(ocp.n_w), ca.DM.zeros(ocp.n_g))
    start = tuple(v if isinstance(v, ca.DM) else ca.DM(v) for v in start)
    sol = ocp.solver.call({"x0": start[0], "p": p, "lbx": ocp.lbx, "ubx": ocp.ubx, "lbg": ocp.lbg,
                           "ubg": ocp.ubg, "lam_x0": start[1], "lam_g0": start[2]})
    stats = ocp.solver.stats()
    status = str(stats.get("return_status"))
    ok = bool(stats.get("success")) or (ocp.solver_name == "sqpmethod" and status in SQP_BUDGET)
    return status, ok, int(stats.get("iter_count", -1)), (sol["x"], sol["lam_x"], sol["lam_g"])


def _rti_solve(ocp: OCP, p: np.ndarray, start: tuple | None) -> tuple[str, bool, int, tuple]:
    """The same from the OCP's direct real-time iteration (numpy arrays)."""
    if start is None:
        start = (ocp.numeric_cold_start(p)[0], np.zeros(ocp.n_w), np.zeros(ocp.n_g))
    r = ocp.rti.solve(*(_array(v) for v in start), p)
    return r.status, r.success or r.status in SQP_BUDGET, r.iterations, (r.w, r.lam_x, r.lam_g)
