"""Nonlinear MPC → C: CasADi's code generation of the sqpmethod step and mavctl's glue (issue 15).

:func:`nmpc_sources` turns an :class:`~mavctl.controllers.nmpc.NMPCController` into the C
sources of ``mavctl_controller.h`` (see :mod:`mavctl.export`):

- ``casadi/mavctl_nmpc_casadi.c``: CasADi's ``CodeGenerator`` output of three functions of the
  design's OCP — the NLP solver (``sqpmethod`` with its options: iteration budget, the full
  step of the real-time iteration, the Gauss–Newton Hessian), the cold start (the LQR rollout
  of the prediction model) and the warm-start shift.  Generated code: it is compiled with
  ``-std=c99 -O2`` and warnings allowed (it has unused variables and parameters); mavctl's own
  files keep ``-Wall -Wextra -Werror``.
- ``mavctl_nmpc.c`` (the template ``mavctl/data/nmpc_step.c``): the per-sample law of
  :meth:`NMPCController.step` (error, parameters, start, solve, acceptance, LQR fallback
  ``mavctl_step`` returning 1, clipping, rate limit, conditional integration); ``mavctl_step``
  returns −1, changing nothing, for a state or reference Python refuses.
- ``mavctl_nmpc_data.h``: bounds, scales, the LQR gain, limits.

**The QP solver exported is qrqp** (CasADi's own active-set QP solver): its C is generated with
the rest and is self-contained — no library, no allocation.  HPIPM (the bundled spec's
``qpsol``) is generated as calls into the external BLASFEO/HPIPM libraries, which would have to
be built for the target, and OSQP through CasADi likewise.  A design with another ``qpsol`` is
exported with the same OCP solved by qrqp (:func:`exported_ocp`): both QP solvers solve the same
convex QP per SQP iteration, so the C law equals the Python law with qrqp to round-off and the
Python law with HPIPM to HPIPM's tolerance.  ``ipopt`` and ``fatrop`` designs are refused (their
C would be the solver libraries).

``precision = "single"`` generates CasADi's code with ``casadi_real`` float and the glue in float.
"""

from __future__ import annotations

import dataclasses
import math
import tempfile
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from .export_c import SPEC_HASH_PLACEHOLDER, check_export, controller_header, law_defines, real, template
from .export_c import static_array
from .controllers.base import _INTEGRATED_INDEX, Controller
from .controllers.nmpc import OCP, build_ocp
from .errors import ArgumentError
from .export import CSources

#: the QP solver of the exported sqpmethod
EXPORTED_QPSOL = "qrqp"
_CASADI_DIR = "casadi"
_NAMES = ("mavctl_nmpc_solver", "mavctl_nmpc_cold_start", "mavctl_nmpc_shift")


def exported_ocp(controller: Controller) -> OCP:
    """The OCP the C solves: the controller's own when its QP solver is qrqp, else the same problem
    rebuilt with qrqp (no JIT)."""
    d = controller.design
    opts = d.options
    if opts.solver != "sqpmethod":
        raise ArgumentError(f"NMPC export needs solver = \"sqpmethod\" (its step is generated as C with qrqp); "
                            f"got {opts.solver!r}, whose C would be the solver's library")
    if opts.qpsol == EXPORTED_QPSOL and not d.ocp.jit:
        return d.ocp
    qrqp = dataclasses.replace(opts, qpsol=EXPORTED_QPSOL, jit=False)
    return build_ocp(controller.plant, qrqp, d.prediction, d.Q, d.R, d.P, d.K, getattr(d.spec, "path", None))


def _renamed(name: str, f: ca.Function) -> ca.Function:
    ins = f.mx_in()
    return ca.Function(name, ins, f.call(ins), f.name_in(), f.name_out())


def _casadi_files(ocp: OCP, precision: str) -> tuple[dict[str, str], tuple[int, int, int, int]]:
    """The generated C (``casadi/…``) and the largest work sizes (arg, res, iw, w) of its functions."""
    functions = [_renamed(n, f) for n, f in zip(_NAMES, (ocp.solver, ocp.cold_start, ocp.shift))]
    real_type = "double" if precision == "double" else "float"
    cg = ca.CodeGenerator("mavctl_nmpc_casadi.c", {"with_header": True, "casadi_real": real_type})
    for f in functions:
        cg.add(f)
    with tempfile.TemporaryDirectory() as tmp:
        cg.generate(str(Path(tmp)) + "/")
        files = {f"{_CASADI_DIR}/{p.name}": p.read_text() for p in sorted(Path(tmp).iterdir())}
    sizes = tuple(max(int(getattr(f, s)()) for f in functions) for s in ("sz_arg", "sz_res", "sz_iw", "sz_w"))
    return files, sizes


def _data_header(controller: Controller, ocp: OCP, precision: str, sizes: tuple[int, int, int, int]) -> str:
    lim = controller.plant.limits
    m = len(controller.inputs)
    nxa = len(ocp.x_scale)
    nq = nxa - (m if ocp.rate_limits else 0)
    defines = {"NMPC_NE": np.asarray(controller.K).shape[1], "NMPC_NQ": nq, "NMPC_NXA": nxa, "NMPC_NP": nxa + 12,
               "NMPC_NW": ocp.n_w, "NMPC_NG": ocp.n_g, "NMPC_U0": ocp.u0.start,
               "NMPC_RATE_LIMITS": int(ocp.rate_limits), "NMPC_WARM_START": int(controller.warm_start),
               "NMPC_DT": real(controller.sample_time),
               **dict(zip(("NMPC_SZ_ARG", "NMPC_SZ_RES", "NMPC_SZ_IW", "NMPC_SZ_W"), (max(s, 1) for s in sizes)))}
    text = ["/* generated by mavctl.export_nmpc: the OCP's bounds and the law's data */\n"
            "#ifndef MAVCTL_NMPC_DATA_H\n#define MAVCTL_NMPC_DATA_H\n"]
    text += [f"#define {k} {v}\n" for k, v in defines.items()] + [law_defines(controller, precision)]
    vectors = {"LBX": ocp.lbx, "UBX": ocp.ubx, "LBG": ocp.lbg, "UBG": ocp.ubg}
    text += [static_array(k, "mavctl_real", np.array(v).ravel()) for k, v in vectors.items()]
    text += [static_array("X_SCALE", "mavctl_real", ocp.x_scale), static_array("U_SCALE", "mavctl_real", ocp.u_scale),
             static_array("K_GAIN", "mavctl_real", controller.K), static_array("LOWER", "mavctl_real", lim.lower),
             static_array("UPPER", "mavctl_real", lim.upper), static_array("BOUND_SLACK", "mavctl_real", 1e-6 * (lim.upper - lim.lower)),
             static_array("RATE_STEP", "mavctl_real", lim.per_beat(controller.sample_time)),
             static_array("INTEGRATED_INDEX", "int", _INTEGRATED_INDEX)]
    return "".join(text) + "#endif\n"


def nmpc_sources(controller: Controller, precision: str = "double") -> CSources:
    """The C sources of an NMPC (see the module docstring); ``precision`` "double" or "single"."""
    check_export(controller, "nmpc", precision)
    ocp = exported_ocp(controller)
    files, sizes = _casadi_files(ocp, precision)
    files["mavctl_controller.h"] = controller_header(len(controller.inputs), precision)
    files["export_error.h"] = template("export_error.h")
    files["mavctl_nmpc_data.h"] = _data_header(controller, ocp, precision, sizes)
    files["mavctl_spec_hash.h"] = SPEC_HASH_PLACEHOLDER
    files["mavctl_nmpc.c"] = template("nmpc_step.c")
    vendor = tuple(p for p in files if p.startswith(f"{_CASADI_DIR}/") and p.endswith(".c"))
    return CSources(files=files, sources=("mavctl_nmpc.c", *vendor), include_dirs=(".", _CASADI_DIR))


def nmpc_json(controller: Controller) -> dict[str, Any]:
    """The NMPC's problem for ``controller.json``: horizon, sizes, bounds, scales, solver and its options."""
    check_export(controller, "nmpc", "double")
    d = controller.design
    o = d.options
    ocp = d.ocp

    def finite(v):
        return [float(x) if math.isfinite(x) else None for x in np.array(v).ravel()]

    # what mavctl.sil counts as equal to Python [× half range]: round-off against the same qrqp
    # (1e-9), else 100 × HPIPM's 1e-8 residual (tests/test_export_nmpc.py)
    bound = 1e-9 if o.qpsol == EXPORTED_QPSOL else 1e-6
    half = 0.5 * (controller.plant.limits.upper - controller.plant.limits.lower)
    return {
        "formulation": "multiple shooting, scaled variables", "horizon": d.horizon,
        "input_tolerance": (bound * half).tolist(),
        "prediction_model": d.prediction.description, "n_variables": ocp.n_w, "n_constraints": ocp.n_g,
        "parameters": "p = (x, integrators, previous input) / x_scale ++ reference (nearest heading) / x_scale[:12]",
        "lbx": finite(ocp.lbx), "ubx": finite(ocp.ubx), "lbg": finite(ocp.lbg), "ubg": finite(ocp.ubg),
        "x_scale": ocp.x_scale.tolist(), "u_scale": ocp.u_scale.tolist(), "u0": [ocp.u0.start, ocp.u0.stop],
        "K": np.asarray(d.K).tolist(), "Q": np.asarray(d.Q).tolist(), "R": np.asarray(d.R).tolist(),
        "P": np.asarray(d.P).tolist(),
        "solver": {"nlp": o.solver, "qpsol_design": o.qpsol, "qpsol_exported": EXPORTED_QPSOL,
                   "hessian": o.hessian, "max_iterations": int(o.max_iterations), "tolerance": float(o.tolerance),
                   "casadi": ca.__version__, "warm_start": bool(controller.warm_start)},
        "fallback": "solver failure, non-finite iterate or first input outside the limits (1e-6 of the range): "
                    "u = −K e, then clipped to the limits and the rate limit",
    }


