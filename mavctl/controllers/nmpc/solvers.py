"""The NMPC's NLP solver: the options of sqpmethod (and its QP solver), ipopt and fatrop, the
Gauss–Newton Hessian, JIT compilation, which plugins the installed CasADi has, and which
problems the direct real-time iteration solves (see :mod:`mavctl.controllers.nmpc`)."""

from __future__ import annotations

import hashlib
import warnings
from typing import TYPE_CHECKING, Any

import casadi as ca

from ...errors import SpecFileError
from ..spec import NMPCOptions

if TYPE_CHECKING:  # the problem's types, for the annotations only (ocp imports this module)
    from .ocp import _Scaled, _Transcription

_JIT_CACHE: dict[str, ca.Function] = {}


def direct_rti(opts: NMPCOptions) -> bool:
    """Whether ``opts`` ask for what :class:`~.rti.RealTimeIteration` computes: sqpmethod, one
    iteration, the Gauss–Newton Hessian, no JIT (the compiled sqpmethod is kept as asked)."""
    return (opts.solver == "sqpmethod" and int(opts.max_iterations) == 1 and opts.hessian == "gauss-newton"
            and not opts.jit)


def check_solver(opts: NMPCOptions, path: str | None) -> None:
    """SpecFileError unless the installed CasADi has the solver (and QP solver) ``opts`` asks for."""
    name = opts.solver
    if not ca.has_nlpsol(name):
        raise SpecFileError(f"{path}: nmpc.solver: the installed CasADi {ca.__version__} has no {name!r} plugin")
    if name == "sqpmethod" and not ca.has_conic(opts.qpsol):
        raise SpecFileError(f"{path}: nmpc.qpsol: the installed CasADi {ca.__version__} has no "
                            f"{opts.qpsol!r} QP plugin")


def _quiet_options(name: str, opts: NMPCOptions, horizon: int, layout: dict, hess: ca.Function | None,
                   hess_triu: ca.Function | None) -> dict[str, Any]:
    it = int(opts.max_iterations)
    tol = float(opts.tolerance)
    out: dict[str, Any] = {"print_time": False, "error_on_fail": False, "show_eval_warnings": False}
    if name == "sqpmethod":
        qp = opts.qpsol
        if qp == "qrqp":
            qopts: dict[str, Any] = {"print_iter": False, "print_header": False, "print_info": False}
        elif qp == "hpipm":
            qopts = {"N": horizon, "nx": layout["nx"], "nu": layout["nu"] + [0], "ng": layout["ng"],
                     "hpipm": {"mode": "speed_abs", "iter_max": 100}}
        else:  # osqp
            qopts = {"osqp": {"verbose": False, "eps_abs": 1e-9, "eps_rel": 1e-9, "max_iter": 20000, "polish": True},
                     "warm_start_primal": True, "warm_start_dual": True}
        qopts["error_on_fail"] = False
        out.update(qpsol=qp, qpsol_options=qopts, max_iter=it, print_header=False, print_iteration=False,
                   print_status=False, tol_pr=tol, tol_du=tol)
        if it == 1:
            out["max_iter_ls"] = 0   # real-time iteration: the full step
        if hess is not None:
            out["hess_lag"] = hess
        else:
            out["convexify_strategy"] = "regularize"
    elif name == "ipopt":
        out["ipopt"] = {"print_level": 0, "sb": "yes", "max_iter": it, "tol": tol, "acceptable_tol": 1e3 * tol,
                        "warm_start_init_point": "yes", "warm_start_bound_push": 1e-9,
                        "warm_start_mult_bound_push": 1e-9, "mu_init": 1e-4}
        if hess_triu is not None:
            out["hess_lag"] = hess_triu
    else:  # fatrop
        out.update(structure_detection="manual", N=horizon, nx=layout["nx"], nu=layout["nu"] + [0], ng=layout["ng"],
                   fatrop={"print_level": 0, "max_iter": it, "tol": tol})
    return out


def solver_options(sc: _Scaled, opts: NMPCOptions, t: _Transcription, wv, p) -> dict[str, Any]:
    """The solver's options, with the Gauss–Newton Hessian of the objective unless exact is asked for."""
    name = opts.solver
    layout = {"nx": [0] + [sc.nx] * sc.N, "nu": [sc.m] + [sc.m + len(sc.att)] * (sc.N - 1),
              "ng": [sc.n_rate] + [len(sc.att) + sc.n_rate] * (sc.N - 1) + [0]}
    hess = hess_triu = None
    if opts.hessian == "gauss-newton" and name != "fatrop":
        lam_f = ca.SX.sym("lam_f")
        lam_g = ca.SX.sym("lam_g", t.n_g)
        Hf = ca.hessian(t.f, wv)[0]
        hess = ca.Function("nlp_hess_l", [wv, p, lam_f, lam_g], [lam_f * Hf],
                           ["x", "p", "lam_f", "lam_g"], ["hess_gamma_x_x"])
        hess_triu = ca.Function("nlp_hess_l", [wv, p, lam_f, lam_g], [lam_f * ca.triu(Hf)],
                                ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"])
    return _quiet_options(name, opts, sc.N, layout, hess, hess_triu)


def nlp_solver(opts: NMPCOptions, nlp: dict, solver_opts: dict) -> tuple[ca.Function, bool, str | None]:
    """(solver, compiled, why compiling failed): JIT-compiled and cached per process when ``jit``."""
    name = opts.solver
    if opts.jit:
        key = hashlib.sha1((ca.Function("nlp", [nlp["x"], nlp["p"]], [nlp["f"], nlp["g"]]).serialize() + name
                            + repr(sorted(vars(opts).items()))).encode()).hexdigest()
        solver = _JIT_CACHE.get(key)
        if solver is not None:
            return solver, True, None
        jopts = dict(solver_opts, jit=True, compiler="shell", jit_temp_suffix=True,
                     jit_options={"flags": ["-O1"], "verbose": False})
        try:
            solver = ca.nlpsol("nmpc", name, nlp, jopts)
            _JIT_CACHE[key] = solver
            return solver, True, None
        except RuntimeError as exc:  # no compiler, compile error: fall back to the virtual machine
            jit_error = str(exc).strip().splitlines()[-1][:300]
            warnings.warn(f"NMPC: JIT compilation failed ({jit_error}); using CasADi's virtual machine",
                          RuntimeWarning, stacklevel=4)
            return ca.nlpsol("nmpc", name, nlp, solver_opts), False, jit_error
    return ca.nlpsol("nmpc", name, nlp, solver_opts), False, None
