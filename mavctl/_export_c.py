"""What the exported C laws share (:mod:`mavctl.export_mpc`, :mod:`mavctl.export_nmpc`): the API
header, C array literals, the precision, and the data ``mavctl/data/export_error.h`` needs."""

from __future__ import annotations

import math
from importlib import resources
from typing import Any

import numpy as np

from .controllers.base import STATE_LIMIT
from .errors import ArgumentError
from .scales import state_scales
from .signals import STATES

PRECISIONS: tuple[str, ...] = ("double", "single")


def check_export(controller: Any, kind: str, precision: str) -> None:
    """ArgumentError unless ``controller`` is of ``kind`` and ``precision`` one of :data:`PRECISIONS`."""
    got = getattr(controller, "kind", None)
    if got != kind:
        raise ArgumentError(f"this exporter takes a controller of kind {kind!r}; got kind {got!r}")
    if precision not in PRECISIONS:
        raise ArgumentError(f"precision must be one of {', '.join(PRECISIONS)}; got {precision!r}")


def controller_header(n_inputs: int, precision: str) -> str:
    """``mavctl_controller.h``, the C API of every exported law (issue 15)."""
    real = "double" if precision == "double" else "float"
    return f"""/* mavctl exported controller: the C API */
#ifndef MAVCTL_CONTROLLER_H
#define MAVCTL_CONTROLLER_H
#define MAVCTL_NX 12          /* states, mavctl.signals.STATES order, SI perturbations */
#define MAVCTL_NU {n_inputs}           /* inputs, the plant's input order, SI perturbations */
typedef {real} mavctl_real;
int mavctl_init(void);
void mavctl_reset(void);
int mavctl_step(const mavctl_real state[MAVCTL_NX], const mavctl_real reference[MAVCTL_NX],
                mavctl_real inputs[MAVCTL_NU]);
const char *mavctl_spec_hash(void);
#endif
"""


#: ``mavctl_spec_hash.h``: empty here; :mod:`mavctl.export` writes the hash into it
SPEC_HASH_PLACEHOLDER = '#ifndef MAVCTL_SPEC_HASH\n#define MAVCTL_SPEC_HASH ""\n#endif\n'


def c_array(name: str, ctype: str, values: Any) -> str:
    """``static const ctype name[n] = {…};`` (doubles written to round-trip, ±inf as ±INFINITY)."""
    flat = np.asarray(values).ravel()
    if ctype == "int":
        body = ", ".join(str(int(v)) for v in flat)
    else:
        body = ", ".join(_literal(float(v)) for v in flat)
    return f"static const {ctype} {name}[{max(len(flat), 1)}] = {{{body or '0'}}};\n"


def _literal(value: float) -> str:
    if math.isinf(value):
        return "INFINITY" if value > 0 else "-INFINITY"
    if math.isnan(value):
        raise ArgumentError("an exported array holds NaN")
    return repr(value)


def real(value: float) -> str:
    return f"((mavctl_real){float(value)!r})"


def law_defines(controller: Any, precision: str) -> str:
    """The defines and ``STATE_BOUND`` of ``export_error.h`` for ``controller``."""
    f = "f" if precision == "single" else ""
    defines = {"LAW_IX": STATES.index("x"), "LAW_IY": STATES.index("y"), "LAW_IPSI": STATES.index("psi_b"),
               "LAW_INTEGRAL": int(controller.integral), "LAW_PI": real(math.pi), "LAW_TWO_PI": real(2 * math.pi),
               "LAW_FMOD": f"fmod{f}", "LAW_SIN": f"sin{f}", "LAW_COS": f"cos{f}", "LAW_FABS": f"fabs{f}"}
    scales = state_scales(controller.plant.vehicle, controller.plant.flap_frequency)
    return "".join(f"#define {k} {v}\n" for k, v in defines.items()) + c_array("STATE_BOUND", "mavctl_real",
                                                                                STATE_LIMIT * scales)


def template(name: str) -> str:
    """A C file shipped in ``mavctl/data``."""
    return resources.files("mavctl.data").joinpath(name).read_text()
