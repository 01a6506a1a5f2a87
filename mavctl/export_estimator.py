"""C99 of the Kalman filter an output-feedback law runs on, exported with the law (issue 16).

An :class:`~mavctl.output_feedback.OutputFeedback` around an exportable law (LQR, pole placement,
``from_gain``, MPC, NMPC; an ``lqg`` spec is such a law) exports as the law's C plus this module's:

- ``mavctl_estimator.h`` — the measurement vector (order, units, each sensor's samples between
  deliveries, latency, dropout, noise) and the API::

      void mavctl_estimator_reset(void);    /* estimate = trim, P = P0, previous input = 0 */
      int  mavctl_estimator_update(const mavctl_real y[MAVCTL_NY], const int available[MAVCTL_NY],
                                   mavctl_real estimate[MAVCTL_NX]);  /* -1: an available y not finite */
      void mavctl_estimator_predict(const mavctl_real u[MAVCTL_NU]);  /* the input applied */
      void mavctl_estimator_applied(const mavctl_real command[MAVCTL_NU], mavctl_real applied[MAVCTL_NU]);
      void mavctl_estimator_input(mavctl_real u[MAVCTL_NU]);  /* the input of the last prediction */
      void mavctl_measured_reset(void);     /* mavctl_reset and mavctl_estimator_reset */
      int  mavctl_step_measured(const mavctl_real y[MAVCTL_NY], const int available[MAVCTL_NY],
                                const mavctl_real reference[MAVCTL_NX], mavctl_real inputs[MAVCTL_NU]);

- ``mavctl_estimator_data.h`` — the filter's matrices (A, B, C, D, Q, R, the steady-state update
  gain M and, for the time-varying recursion OutputFeedback runs, the initial covariance P0) and
  the input limits of the prediction, in the export's precision;
- ``mavctl_estimator.c`` — ``mavctl/data/estimator_step.c``: ``OutputFeedback.step`` step for step
  (update → law on the estimate → the command within the range and rate limits → predict).

OutputFeedback runs the time-varying recursion from :func:`~mavctl.output_feedback.initial_covariance`
(the estimator's ``initial_covariance``); the C runs the same recursion (covariance in C, Cholesky
for the innovation covariance); an estimator without one uses the steady-state gain M, as Python.
What cannot be exported is refused (:class:`~mavctl.errors.ExportError`): another estimator than
:class:`mavctl.estimator.Estimator` (the EKF), a wrapped law that is not an exportable controller
(e.g. behind ``WithActuators``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from . import __version__
from .controllers.base import Controller
from .errors import ExportError
from .estimator import Estimator, KalmanDesign
from .export_c import HEADER_FILE, CSources, c_array, template
from .output_feedback import OutputFeedback
from .signals import STATE_UNITS

__all__ = ["ESTIMATOR_HEADER", "RELATIVE_TOLERANCE", "estimator_json", "estimator_sources", "exportable_estimator",
           "is_output_feedback", "measured_main_text", "measurement_units", "step_limit"]

ESTIMATOR_HEADER, DATA_HEADER, SOURCE_FILE = "mavctl_estimator.h", "mavctl_estimator_data.h", "mavctl_estimator.c"
#: the largest input difference of the C from Python that counts as equal (mavctl.sil.tolerance), as a
#: fraction of each input's half range: 1e-9 in double; in single 2e-4 (float32 round-off in the
#: filter's covariance recursion and in the law, the gain's terms partly cancelling; measured ≤ 8.2e-5,
#: fruit fly turbulence at the averaged fidelity: the bound is 2.4 × the worst seen)
RELATIVE_TOLERANCE = {"double": 1e-9, "single": 2e-4}
#: the unit of a measured signal by its sensor group
_GROUP_UNITS = {"accel": "m/s^2"}


def is_output_feedback(controller: Any) -> bool:
    """Whether ``controller`` is a law run on an estimate (exported with its estimator)."""
    return isinstance(controller, OutputFeedback)


def exportable_estimator(controller: OutputFeedback) -> tuple[Controller, KalmanDesign, np.ndarray | None]:
    """(the wrapped law, the Kalman design, the initial covariance or None) of an exportable output-feedback
    law; :class:`~mavctl.errors.ExportError` for an estimator or a wrapped law that cannot be exported."""
    estimator = controller.filter
    if type(estimator) is not Estimator or not isinstance(controller.kalman, KalmanDesign):
        raise ExportError(f"controller {controller.name!r}: its estimator ({type(estimator).__name__}) cannot be "
                          "exported: only the linear Kalman filter (mavctl.estimator.Estimator) has a C export "
                          "(the EKF has not)")
    law = controller.law
    if not isinstance(law, Controller):
        raise ExportError(f"controller {controller.name!r}: the law it runs on the estimate "
                          f"({type(law).__name__}) cannot be exported: export a mavctl controller (LQR, pole "
                          "placement, from_gain, MPC, NMPC) on the estimate, without --actuators")
    return law, controller.kalman, estimator.initial_covariance


def step_limit(controller: OutputFeedback) -> np.ndarray:
    """(m,) the largest change of the applied input per sample [input unit] (inf: none), as
    ``OutputFeedback._applied``."""
    plant = controller.plant
    samples = 1 if controller.dt is None else round(controller.dt / plant.dt)
    return plant.limits.per_beat(plant.dt) * samples


def measurement_units(kalman: KalmanDesign) -> list[str]:
    """The SI unit of each measured signal (``gyro_p`` → rad/s, ``mocap_x`` → m, ``accel_u`` → m/s^2)."""
    out = []
    for group, rows in kalman.measurement.groups.items():
        for name in kalman.measurement.outputs[rows]:
            out.append(_GROUP_UNITS.get(group) or STATE_UNITS[name[len(group) + 1:]])
    return out


def _measurement_rows(kalman: KalmanDesign) -> list[dict[str, Any]]:
    mm, units = kalman.measurement, measurement_units(kalman)
    group_of = {i: g for g, rows in mm.groups.items() for i in range(rows.start, rows.stop)}
    return [{"index": i, "name": n, "unit": units[i], "sensor": group_of[i], "every_samples": mm.every[group_of[i]],
             "latency_samples": mm.latency[group_of[i]], "dropout": mm.dropout[group_of[i]],
             "noise_std": float(mm.noise_std[i])} for i, n in enumerate(mm.outputs)]


def estimator_json(controller: OutputFeedback, precision: str = "double") -> dict[str, Any]:
    """The estimator's part of ``controller.json``: the measurement vector, the filter's matrices, the rule;
    and ``input_tolerance`` (:data:`RELATIVE_TOLERANCE` × each input's half range)."""
    _law, k, P0 = exportable_estimator(controller)
    limit, lim = step_limit(controller), controller.plant.limits
    tolerance = RELATIVE_TOLERANCE[precision] * 0.5 * (np.asarray(lim.upper) - np.asarray(lim.lower))
    return {"input_tolerance": tolerance.tolist(), "estimator": {
        "kind": "kalman", "sensors": controller.sensors.to_dict(), "states": list(k.states),
        "measurements": _measurement_rows(k),
        "sample": "y, available -> update (rows not available skipped) -> the law on the 12-state estimate -> "
                  "the applied input (the command within [min, max], then within step_limit of the previous "
                  "applied input) -> predict with it",
        "update": ("time-varying: M = P C_ok' (C_ok P C_ok' + R_ok)^-1, z += M (y - C z - D u_prev)_ok, "
                   "P = (I - M C_ok) P (I - M C_ok)' + M R_ok M'; predict z = A z + B u, P = A P A' + Q"
                   if P0 is not None else "steady-state: z += M (y - C z - D u_prev), unavailable rows 0; "
                   "predict z = A z + B u"),
        "A": k.A.tolist(), "B": k.B.tolist(), "C": k.C.tolist(), "D": k.D.tolist(), "Q": k.Q.tolist(),
        "R": k.R.tolist(), "M": k.M.tolist(), "L": k.L.tolist(), "P": k.P.tolist(),
        "initial_covariance": None if P0 is None else np.asarray(P0).tolist(),
        "step_limit": [None if not np.isfinite(v) else float(v) for v in limit]}}


def _header(controller: OutputFeedback, kalman: KalmanDesign) -> str:
    rows = "\n".join(f" *   {r['index']:2d} {r['name']:<16} [{r['unit']}]  {r['sensor']}: every {r['every_samples']} "
                     f"sample(s), latency {r['latency_samples']} sample(s), dropout {r['dropout']:g}, "
                     f"noise std {r['noise_std']:.3g}" for r in _measurement_rows(kalman))
    return f"""/* mavctl_estimator.h -- generated by mavctl {__version__}: the Kalman filter of controller
 * "{controller.name}" (sensors "{controller.sensors.name}"), run with its law by mavctl_step_measured.
 * One sample every {float(controller.sample_time)!r} s.  The measurement vector y (SI), with available[i] != 0
 * when row i is new this sample (a slower sensor, a dropout, the first samples of a latency: 0):
{rows}
 * The estimator's {len(kalman.states)} states: the 12 plant states, then {' '.join(kalman.states[12:]) or 'none'}. */
#ifndef MAVCTL_ESTIMATOR_H
#define MAVCTL_ESTIMATOR_H
#include "{HEADER_FILE}"

#define MAVCTL_NY {len(kalman.measurement.outputs)}

#ifdef __cplusplus
extern "C" {{
#endif

/* the estimate at the trim, the covariance at its initial value, the previous input 0 */
void mavctl_estimator_reset(void);
/* mavctl_reset and mavctl_estimator_reset: call after mavctl_init, before the first sample */
void mavctl_measured_reset(void);
/* correct with the available rows of y; the 12-state estimate.  MAVCTL_STEP_REFUSED (nothing
 * changed) when an available y is not finite */
int mavctl_estimator_update(const mavctl_real y[MAVCTL_NY], const int available[MAVCTL_NY],
                            mavctl_real estimate[MAVCTL_NX]);
/* advance one sample with the input u applied over it */
void mavctl_estimator_predict(const mavctl_real u[MAVCTL_NU]);
/* the input the vehicle gets for a command: within the range, then the rate from the last applied input */
void mavctl_estimator_applied(const mavctl_real command[MAVCTL_NU], mavctl_real applied[MAVCTL_NU]);
/* the input of the last prediction (the applied input of the last sample; 0 after a reset) */
void mavctl_estimator_input(mavctl_real u[MAVCTL_NU]);
/* one sample: update, mavctl_step on the estimate (its status returned), predict with the applied input */
int mavctl_step_measured(const mavctl_real y[MAVCTL_NY], const int available[MAVCTL_NY],
                         const mavctl_real reference[MAVCTL_NX], mavctl_real inputs[MAVCTL_NU]);

#ifdef __cplusplus
}}
#endif

#endif /* MAVCTL_ESTIMATOR_H */
"""


def _array(name: str, values: Any, precision: str) -> str:
    flat = np.asarray(values, dtype=float).ravel()
    return f"static const mavctl_real {name}[{max(flat.size, 1)}] = {c_array(flat if flat.size else [0.0], precision)};\n"


def _data(controller: OutputFeedback, kalman: KalmanDesign, P0: np.ndarray | None, precision: str) -> str:
    lim, limit = controller.plant.limits, step_limit(controller)
    finite = np.isfinite(limit)
    own = [("EST_M", kalman.M)] if P0 is None else [("EST_Q", kalman.Q), ("EST_R", kalman.R), ("EST_P0", P0)]
    arrays = [("EST_A", kalman.A), ("EST_B", kalman.B), ("EST_C", kalman.C), ("EST_D", kalman.D), *own,
              ("EST_LOWER", lim.lower), ("EST_UPPER", lim.upper), ("EST_STEP_LIMIT", np.where(finite, limit, 0.0))]
    sqrt = "sqrt" if precision == "double" else "sqrtf"
    return (f"/* generated by mavctl {__version__}: the data of mavctl_estimator.c, row-major, SI */\n"
            f"#define EST_N {len(kalman.states)}\n#define EST_TIME_VARYING {int(P0 is not None)}\n"
            f"#define EST_SQRT {sqrt}\n"
            + "".join(_array(n, v, precision) for n, v in arrays)
            + f"static const int EST_HAS_STEP_LIMIT[MAVCTL_NU] = {{{', '.join(str(int(f)) for f in finite)}}};\n")


def measured_main_text(controller: OutputFeedback) -> str:
    """``main.c`` of a package with an estimator: three samples of ``mavctl_step_measured`` from a rolled
    hover as the sensors report it (every row available; on the robot, the rows a sensor delivered)."""
    mm = controller.kalman.measurement
    roll = [k for k, n in enumerate(mm.outputs) if n.endswith("_phi_b")]
    set_roll = "".join(f"    y[{k}] = (mavctl_real)0.1;   /* {mm.outputs[k]} [rad] */\n" for k in roll)
    return f"""/* main.c -- generated by mavctl {__version__}: the exported law on its estimator, three samples. */
#include <stdio.h>
#include "{HEADER_FILE}"
#include "{ESTIMATOR_HEADER}"

int main(void)
{{
    mavctl_real y[MAVCTL_NY] = {{0}};
    mavctl_real inputs[MAVCTL_NU];
    int available[MAVCTL_NY];
    int k, sample, status = 0;
    if (mavctl_init() != 0) return 1;
    mavctl_measured_reset();
{set_roll}    for (k = 0; k < MAVCTL_NY; ++k) available[k] = 1;
    for (sample = 0; sample < 3; ++sample) {{
        status = mavctl_step_measured(y, available, NULL, inputs);
        printf("sample %d, status %d:", sample, status);
        for (k = 0; k < MAVCTL_NU; ++k) printf(" %.9g", (double)inputs[k]);
        printf("\\n");
    }}
    printf("spec %s\\n", mavctl_spec_hash());
    return status < 0;
}}
"""


def estimator_sources(controller: OutputFeedback, precision: str = "double") -> CSources:
    """The estimator's C files (see the module docstring), to add to the law's."""
    _law, kalman, P0 = exportable_estimator(controller)
    files = {ESTIMATOR_HEADER: _header(controller, kalman), DATA_HEADER: _data(controller, kalman, P0, precision),
             SOURCE_FILE: template("estimator_step.c")}
    return CSources(files=files, sources=(SOURCE_FILE,), include_dirs=())
