"""The NMPC's optimal-control problem: multiple shooting in scaled variables, its NLP solver,
cold start and warm-start shift (see :mod:`mavctl.controllers.nmpc`)."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Any

import casadi as ca
import numpy as np

from ...frames import to_heading_frame
from ...plant import Plant
from ...signals import STATES
from ...simulators import numeric
from ..base import INTEGRATED
from ..spec import NMPCOptions
from .prediction import BOUNDED, N_STATES, PredictionModel
from .rti import RealTimeIteration
from .solvers import check_solver, direct_rti, nlp_solver, solver_options

SOLVERS: tuple[str, ...] = ("sqpmethod", "ipopt", "fatrop")
QP_SOLVERS: tuple[str, ...] = ("qrqp", "hpipm", "osqp")

#: sqpmethod statuses whose iterate is used although ``success`` is false: the iteration
#: budget (each SQP iterate solves the linearized problem; max_iterations = 1 is the
#: real-time iteration) and a step below ``min_step_size`` (the QP returns no step: a KKT
#: point to the QP solver's accuracy, which an interior-point QP reaches before tol_pr, tol_du).
SQP_BUDGET: frozenset[str] = frozenset({"Maximum_Iterations_Exceeded", "Search_Direction_Becomes_Too_Small"})

_IX, _IY, _IPSI = STATES.index("x"), STATES.index("y"), STATES.index("psi_b")


@dataclass(frozen=True, eq=False)
class OCP:
    """The NLP, its solver and the bookkeeping for warm starts (all in scaled variables).

    solver : the CasADi ``nlpsol``;  solver_name : one of :data:`SOLVERS`
    lbx, ubx, lbg, ubg : bounds of the variables and constraints
    x_scale : Bryson scales of the prediction's state (12 + 3 integrators + m previous inputs) [SI]
    u_scale : (m,) input scales [input unit];  u0 : where u_0 sits in the decision vector
    cold_start : p -> w, the LQR closed-loop rollout of the prediction model
    shift : (w, lam_x, lam_g, p) -> the same, one sample on, the LQR input appended
    n_w, n_g : numbers of variables and constraints;  rate_limits : previous input carried
    jit : compiled;  jit_error : why compiling failed (None: it did not, or was not asked for)
    references : how many reference states p carries: 1 (held over the horizon) or N + 1 (preview)
    rti : the direct real-time iteration (:class:`~.rti.RealTimeIteration`: sqpmethod's one
        iteration without sqpmethod) when the options are the real-time iteration with the
        Gauss–Newton Hessian (:func:`direct_rti`), else None;  ``solver`` is sqpmethod in any case
    """

    solver: ca.Function
    solver_name: str
    lbx: ca.DM
    ubx: ca.DM
    lbg: ca.DM
    ubg: ca.DM
    x_scale: np.ndarray
    u_scale: np.ndarray
    u0: slice
    cold_start: ca.Function
    shift: ca.Function
    n_w: int
    n_g: int
    rate_limits: bool
    jit: bool
    jit_error: str | None = None
    references: int = 1
    rti: RealTimeIteration | None = None

    @cached_property
    def numeric_cold_start(self):
        """:attr:`cold_start` on numpy arrays (:func:`mavctl.simulators.numeric`): ``(p) -> [w]``."""
        return numeric(self.cold_start)

    @cached_property
    def numeric_shift(self):
        """:attr:`shift` on numpy arrays: ``(w, lam_x, lam_g, p) -> [w, lam_x, lam_g]``."""
        return numeric(self.shift)


@dataclass(frozen=True, eq=False)
class _Scaled:
    """Sizes and scaled data of the problem: state ``nx = nq + n_rate`` (12 [+3 integrators] [+ m
    previous inputs]), every state and input divided by its Bryson scale (sx, su)."""

    N: int
    m: int
    nq: int
    n_int: int
    n_rate: int
    nx: int
    sx: np.ndarray
    su: np.ndarray
    Qs: np.ndarray
    Rs: np.ndarray
    Ps: np.ndarray
    Ks: np.ndarray
    att: list[int]
    bs: np.ndarray
    rho: float
    ulo: np.ndarray
    uhi: np.ndarray
    rate: np.ndarray
    dt: float


def _scaled(plant: Plant, opts: NMPCOptions, pm: PredictionModel, Q, R, P, K) -> _Scaled:
    m = pm.n_inputs
    nq = Q.shape[0]                              # the LQR's states: 12, or 15 with integrators
    n_rate = m if opts.rate_limits else 0        # the previous input, for the rate limits
    su = 1.0 / np.sqrt(np.diag(R))
    sq = 1.0 / np.sqrt(np.diag(Q))
    sx = np.concatenate([sq, su[:n_rate]])       # scales of the prediction's state
    att = [STATES.index(s) for s in BOUNDED]
    return _Scaled(N=int(opts.horizon), m=m, nq=nq, n_int=nq - N_STATES, n_rate=n_rate, nx=nq + n_rate, sx=sx, su=su,
                   Qs=Q * sq[:, None] * sq[None, :], Rs=R * su[:, None] * su[None, :], Ps=P * sq[:, None] * sq[None, :],
                   Ks=K * sq[None, :] / su[:, None],                  # ũ = −K̃ x̃
                   att=att, bs=float(opts.attitude_bound) / sx[att],  # the bound in scaled units, per angle
                   rho=float(opts.soft_penalty), ulo=plant.limits.lower / su, uhi=plant.limits.upper / su,
                   rate=plant.limits.per_beat(pm.dt) / su, dt=pm.dt)  # largest change per sample, scaled


def _scaled_error(sc: _Scaled, xk, ref_aug, psi):
    """ẽ as the base class forms it (scaled): the horizontal position error in the frame of the
    heading ``psi`` [rad] (P, from the linearization at ψ_b = 0, is not isotropic)."""
    e = xk[:sc.nq] - ref_aug
    ex, ey = to_heading_frame(e[_IX] * sc.sx[_IX], e[_IY] * sc.sx[_IY], psi)
    e[_IX] = ex / sc.sx[_IX]
    e[_IY] = ey / sc.sx[_IY]
    return e


def _scaled_step(sc: _Scaled, pm: PredictionModel) -> ca.Function:
    """The scaled one-sample map ``(x̃, ũ, r̃) -> x̃⁺`` of the augmented state."""
    sx = sc.sx
    xa = ca.SX.sym("x", sc.nx)
    ua = ca.SX.sym("u", sc.m)
    ra = ca.SX.sym("ref", N_STATES)
    x_si = xa[:N_STATES] * sx[:N_STATES]
    nxt = pm.step(x_si, ua * sc.su) / sx[:N_STATES]
    if sc.n_int:
        # the base class's integrators: the position error in the heading frame, Rz(−ψ_b)
        err = [x_si[i] - ra[i] * sx[i] for i in (STATES.index(s) for s in INTEGRATED)]
        hx, hy = to_heading_frame(err[0], err[1], x_si[_IPSI])
        nxt = ca.vertcat(nxt, xa[N_STATES:sc.nq] + sc.dt * ca.vertcat(hx, hy, err[2]) / sx[N_STATES:sc.nq])
    if sc.n_rate:
        nxt = ca.vertcat(nxt, ua)                # the previous input of the next sample
    return ca.Function("scaled_step", [xa, ua, ra], [nxt])


@dataclass
class _Transcription:
    """The multiple-shooting NLP as it is built: variables, constraints and where each stage sits."""

    w: list
    lbx: list
    ubx: list
    g: list
    lbg: list
    ubg: list
    idx_u: dict
    idx_x: dict
    idx_s: dict
    g_rows: dict
    f: Any = 0
    n_w: int = 0
    n_g: int = 0

    def add(self, var, lo, hi) -> slice:
        self.w.append(var)
        self.lbx.extend(lo)
        self.ubx.extend(hi)
        sl = slice(self.n_w, self.n_w + var.numel())
        self.n_w += var.numel()
        return sl

    def add_g(self, expr, lo, hi, key) -> None:
        self.g.append(expr)
        self.lbg.extend(lo)
        self.ubg.extend(hi)
        self.g_rows[key] = slice(self.n_g, self.n_g + expr.numel())
        self.n_g += expr.numel()


def _transcribe(sc: _Scaled, Fs: ca.Function, x0, refs, refs_aug, psi0) -> _Transcription:
    """Stage-wise variables [u₀, x₁, u₁ ε₁, …, x_N] and constraints [gap₀, path₀, gap₁, …];
    ``refs[k]`` (``refs_aug[k]``: with the integrators' zeros) the reference of stage k = 0 … N."""
    N, nx, att, bs = sc.N, sc.nx, sc.att, sc.bs
    t = _Transcription([], [], [], [], [], [], {}, {}, {}, {})
    X = {0: x0}
    X.update({k: ca.SX.sym(f"x{k}", nx) for k in range(1, N + 1)})
    for k in range(N):
        if k > 0:
            t.idx_x[k] = t.add(X[k], [-np.inf] * nx, [np.inf] * nx)
        U = ca.SX.sym(f"u{k}", sc.m)
        t.idx_u[k] = t.add(U, sc.ulo, sc.uhi)
        if k > 0:
            S = ca.SX.sym(f"eps{k}", len(att))
            t.idx_s[k] = t.add(S, [-np.inf] * len(att), [np.inf] * len(att))
        # gap-closing constraint x_{k+1} − F(x_k, u_k) = 0 (fatrop wants this sign)
        t.add_g(X[k + 1] - Fs(X[k], U, refs[k]), [0.0] * nx, [0.0] * nx, ("gap", k))
        rows, lo, hi = [], [], []
        if k > 0:
            rows.append(ca.vertcat(*[X[k][a] for a in att]) - bs * S)
            lo += list(-bs)
            hi += list(bs)
        if sc.n_rate:
            rows.append(U - X[k][sc.nq:])
            lo += list(-sc.rate)
            hi += list(sc.rate)
        if rows:
            t.add_g(ca.vertcat(*rows), lo, hi, ("path", k))
        if k > 0:
            e = _scaled_error(sc, X[k], refs_aug[k], psi0)
            t.f += ca.bilin(ca.DM(sc.Qs), e, e) + sc.rho * ca.sumsqr(S)
        t.f += ca.bilin(ca.DM(sc.Rs), U, U)
    t.idx_x[N] = t.add(X[N], [-np.inf] * nx, [np.inf] * nx)
    eN = _scaled_error(sc, X[N], refs_aug[N], psi0)
    t.f += ca.bilin(ca.DM(sc.Ps), eN, eN)
    return t


def _shift_maps(sc: _Scaled, t: _Transcription) -> tuple[np.ndarray, np.ndarray]:
    """Warm-start index maps of the variables and constraints: stage k <- stage k+1, the last repeated."""
    N = sc.N
    shift = np.arange(t.n_w)
    for k in range(N - 1):
        shift[t.idx_u[k]] = np.arange(t.n_w)[t.idx_u[k + 1]]
    for k in range(1, N):
        shift[t.idx_x[k]] = np.arange(t.n_w)[t.idx_x[k + 1]]
    for k in range(1, N - 1):
        shift[t.idx_s[k]] = np.arange(t.n_w)[t.idx_s[k + 1]]
    gshift = np.arange(t.n_g)
    for k in range(N - 1):
        gshift[t.g_rows[("gap", k)]] = np.arange(t.n_g)[t.g_rows[("gap", k + 1)]]
    for k in range(N - 1):
        if ("path", k) not in t.g_rows:
            continue
        source = np.arange(t.n_g)[t.g_rows[("path", k + 1)]]
        # stage 0 holds the rate rows only; the later stages the attitude rows, then the rate rows
        gshift[t.g_rows[("path", k)]] = source if k > 0 else source[len(sc.att):]
    return shift, gshift


def _lqr_input(sc: _Scaled, x, ref_aug):
    """The base class's law −K ẽ in scaled variables (position error in the heading frame), clipped."""
    e = _scaled_error(sc, x, ref_aug, x[_IPSI] * sc.sx[_IPSI])
    u = ca.fmin(ca.fmax(-ca.mtimes(ca.DM(sc.Ks), e), sc.ulo), sc.uhi)
    if sc.n_rate:
        u = ca.fmin(ca.fmax(u, x[sc.nq:] - sc.rate), x[sc.nq:] + sc.rate)
    return u


def _warm_start_functions(sc: _Scaled, t: _Transcription, Fs, p, x0, refs, refs_aug) -> tuple[ca.Function, ca.Function]:
    """(cold start: the LQR closed loop of the prediction model, inputs clipped to the bounds;
    shift: stage k <- stage k+1, the last input the LQR input of the predicted terminal state
    and the terminal state its successor, the last duals repeated)."""
    N, bs, att = sc.N, sc.bs, sc.att
    wg = ca.SX.zeros(t.n_w)
    xk = x0
    for k in range(N):
        uk = _lqr_input(sc, xk, refs_aug[k])
        wg[t.idx_u[k]] = uk
        if k > 0:
            wg[t.idx_x[k]] = xk
            angles = ca.vertcat(*[xk[a] for a in att])
            wg[t.idx_s[k]] = (angles - ca.fmin(ca.fmax(angles, -bs), bs)) / bs
        xk = Fs(xk, uk, refs[k])
    wg[t.idx_x[N]] = xk
    cold = ca.Function("cold_start", [p], [wg])
    shift, gshift = _shift_maps(sc, t)
    ws = ca.SX.sym("w", t.n_w)
    lxs = ca.SX.sym("lam_x", t.n_w)
    lgs = ca.SX.sym("lam_g", t.n_g)
    wn = ca.vertcat(*[ws[int(i)] for i in shift])
    xN = ws[t.idx_x[N]]
    uN = _lqr_input(sc, xN, refs_aug[N])
    wn[t.idx_u[N - 1]] = uN
    wn[t.idx_x[N]] = Fs(xN, uN, refs[N])
    lxn = ca.vertcat(*[lxs[int(i)] for i in shift])
    lgn = ca.vertcat(*[lgs[int(i)] for i in gshift])
    shifter = ca.Function("shift", [ws, lxs, lgs, p], [wn, lxn, lgn], ["w", "lam_x", "lam_g", "p"],
                          ["w_next", "lam_x_next", "lam_g_next"])
    return cold, shifter


def build_ocp(plant: Plant, opts: NMPCOptions, pm: PredictionModel, Q: np.ndarray, R: np.ndarray,
              P: np.ndarray, K: np.ndarray, path: str | None = None, preview: bool = False) -> OCP:
    """The OCP (see :mod:`mavctl.controllers.nmpc`) for weights Q, R, terminal P and LQR gain K (SI,
    with the integrators when Q is 15 × 15); ``path`` names the spec in errors.

    preview : False — p = [x̃₀, r̃], one reference held over the horizon (the layout the C export
        fills); True — p = [x̃₀, r̃₀, r̃₁, …, r̃_N], a reference per stage (:attr:`OCP.references`)."""
    check_solver(opts, path)
    sc = _scaled(plant, opts, pm, Q, R, P, K)
    Fs = _scaled_step(sc, pm)
    n_refs = sc.N + 1 if preview else 1
    p = ca.SX.sym("p", sc.nx + N_STATES * n_refs)   # [x̃₀ (with ξ̃₀ and the previous input), r̃ (per stage)]
    x0 = p[:sc.nx]
    refs = [p[sc.nx + N_STATES * min(k, n_refs - 1):sc.nx + N_STATES * (min(k, n_refs - 1) + 1)]
            for k in range(sc.N + 1)]
    refs_aug = [ca.vertcat(r, ca.DM.zeros(sc.n_int)) for r in refs]
    t = _transcribe(sc, Fs, x0, refs, refs_aug, x0[_IPSI] * sc.sx[_IPSI])
    wv = ca.vertcat(*t.w)
    gv = ca.vertcat(*t.g)
    nlp = {"x": wv, "p": p, "f": t.f, "g": gv}
    solver_opts = solver_options(sc, opts, t, wv, p)
    solver, jit, jit_error = nlp_solver(opts, nlp, solver_opts)
    cold, shifter = _warm_start_functions(sc, t, Fs, p, x0, refs, refs_aug)
    rti = (RealTimeIteration(wv, p, t.f, gv, t.lbx, t.ubx, t.lbg, t.ubg, opts.qpsol, solver_opts["qpsol_options"],
                             float(opts.tolerance)) if direct_rti(opts) else None)
    return OCP(solver=solver, solver_name=opts.solver, lbx=ca.DM(t.lbx), ubx=ca.DM(t.ubx), lbg=ca.DM(t.lbg),
               ubg=ca.DM(t.ubg), x_scale=sc.sx, u_scale=sc.su, u0=t.idx_u[0], cold_start=cold, shift=shifter,
               n_w=t.n_w, n_g=t.n_g, rate_limits=bool(sc.n_rate), jit=jit, jit_error=jit_error, references=n_refs,
               rti=rti)
