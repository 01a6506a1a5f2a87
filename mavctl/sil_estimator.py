"""Software in the loop for a law exported with its estimator (:mod:`mavctl.export_estimator`).

:func:`load` opens such a package as a :class:`CMeasuredController`: a
:class:`~mavctl.controllers.base.ControlLaw` on the true state that measures it through the same
seeded sensor model as the Python :class:`~mavctl.output_feedback.OutputFeedback`
(:class:`~mavctl.sensors.SensorSampler`) and runs the compiled ``mavctl_step_measured`` (estimator
and law in C).  :func:`compare` runs the C in the loop with the Python OutputFeedback stepped beside
it: each sample the measurements the Python law drew (its ``measurements``) are replayed into the C,
so both see the same y and available, and the C filter predicts with the input the Python filter
predicts with (the Python command within the limits); the largest input difference per run is
reported.  Why the same input: the compensator of a law on an estimate (the filter with the law in
its loop, the measurements held) may itself be unstable — for the fruit fly's LQG its spectral radius
is 1.11 per beat — so two implementations fed only the same measurements drift apart by their
round-off, ×1.11 per sample (1e-16 → 1e-5 in 250 beats); fed the same input too, each sample's
arithmetic is compared (the covariance recursion, which does not depend on the input, runs free).  A
package without an estimator goes to :func:`mavctl.sil.load` / :func:`mavctl.sil.compare`.
"""

from __future__ import annotations

import ctypes
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from ._schema import shown_text
from .closed_loop import SimulationOptions
from .errors import ArgumentError, ExportError
from .export_estimator import is_output_feedback
from .scenarios import Scenario
from .sensors import SensorSampler
from .sil import CController, ImplementationDifference, SideBySide, read_package, side_by_side
from .signals import STATES
from .sil import compare as compare_law
from .sil import load as load_law

__all__ = ["CMeasuredController", "compare", "has_estimator", "load"]


def has_estimator(directory: str | Path) -> bool:
    """Whether the package in ``directory`` holds an estimator (exported from a law on an estimate)."""
    return "estimator" in read_package(directory)


class CMeasuredController:
    """The exported law and estimator (C) in the loop: measure the true state, ``mavctl_step_measured``.

    c : the package's :class:`~mavctl.sil.CController` (its design attributes pass through)
    python : the OutputFeedback it implements (its measurement model; the design)
    seed : the sensors' seed (as ``OutputFeedback``'s)
    measurements : the (y, available) of every sample since the last reset
    """

    #: the exported C laws take the current reference only (README "Trajectories"): no preview
    preview_samples = 0

    def __init__(self, c: CController, python: Any, seed: int = 0):
        self.c, self.python = c, python
        self.inputs, self.dt, self.name, self.package = c.inputs, c.dt, c.name, c.package
        self.precision = c.precision
        lib, real = c._lib, ctypes.POINTER(c._real)
        lib.mavctl_step_measured.argtypes = [real, ctypes.POINTER(ctypes.c_int), real, real]
        lib.mavctl_step_measured.restype = ctypes.c_int
        lib.mavctl_estimator_update.argtypes = [real, ctypes.POINTER(ctypes.c_int), real]
        lib.mavctl_estimator_update.restype = ctypes.c_int
        for name in ("mavctl_estimator_input", "mavctl_estimator_predict"):
            getattr(lib, name).argtypes = [real]
        lib.mavctl_estimator_applied.argtypes = [real, real]
        self._sampler = SensorSampler(python.kalman.measurement, seed)
        self.ny = len(python.kalman.measurement.outputs)
        self.measurements: list[tuple[np.ndarray, np.ndarray]] = []
        self.reset()

    def __getattr__(self, name: str) -> Any:
        if name in ("c", "python"):
            raise AttributeError(name)
        return getattr(self.python, name)   # the design: plant, K, spec, kalman, …

    def reset(self) -> None:
        """Clear the C law and estimator (``mavctl_measured_reset``) and restart the sensors."""
        self.c.reset()
        self.c._lib.mavctl_estimator_reset()
        self._sampler.reset()
        self.measurements = []

    def applied_input(self) -> np.ndarray:
        """The input the C estimator predicted with last (the applied input; 0 after a reset)."""
        out = np.zeros(len(self.inputs), dtype=self.c._numpy)
        self.c._lib.mavctl_estimator_input(self.c._vector(out))
        return out.astype(float)

    def step_measured(self, y: np.ndarray, available: np.ndarray, reference: np.ndarray | None = None,
                      predict_command: np.ndarray | None = None) -> np.ndarray:
        """The C input for the measurements ``y`` [SI] (rows ``available``) and the reference:
        ``mavctl_step_measured``; with ``predict_command`` the same steps one by one (update, law) but the
        prediction made with that command's applied input (:func:`compare`: the Python law's)."""
        y = np.asarray(y, dtype=float)
        if y.shape != (self.ny,):
            raise ArgumentError(f"measurements must have {self.ny} entries, got shape {y.shape}")
        lib, vec, real = self.c._lib, self.c._vector, self.c._numpy
        ys = np.ascontiguousarray(np.where(available, y, 0.0), dtype=real)
        ok = np.ascontiguousarray(np.asarray(available, dtype=bool), dtype=np.intc).ctypes.data_as(
            ctypes.POINTER(ctypes.c_int))
        rs = None if reference is None else vec(np.ascontiguousarray(reference, dtype=real))
        out = np.zeros(len(self.inputs), dtype=real)
        if predict_command is None:
            status = lib.mavctl_step_measured(vec(ys), ok, rs, vec(out))
        else:
            estimate = np.zeros(len(STATES), dtype=real)
            status = lib.mavctl_estimator_update(vec(ys), ok, vec(estimate))
            status = status if status < 0 else lib.mavctl_step(vec(estimate), rs, vec(out))
            if status >= 0:
                applied = np.zeros(len(self.inputs), dtype=real)
                lib.mavctl_estimator_applied(vec(np.ascontiguousarray(predict_command, dtype=real)), vec(applied))
                lib.mavctl_estimator_predict(vec(applied))
        self.c.last_status = status
        if status < 0:
            raise ArgumentError(f"controller {self.name!r}: a measurement or the estimate or reference was refused "
                                "(not finite, or beyond the state limit × its scale)")
        if status == 1:
            self.c._fallbacks["LQR (C fallback)"] = self.c._fallbacks.get("LQR (C fallback)", 0) + 1
        return out.astype(float)

    def step(self, x: np.ndarray, reference: np.ndarray | None = None) -> np.ndarray:
        """Measure the true state ``x`` [SI] (the sensors see the input applied last sample), run the C."""
        y, available = self._sampler.measure(x, self.applied_input())
        self.measurements.append((y, available))
        return self.step_measured(y, available, reference)

    @property
    def fallback_counts(self) -> dict[str, int]:
        return self.c.fallback_counts


def load(directory: str | Path, controller: Any, seed: int = 0) -> CController | CMeasuredController:
    """Open the export in ``directory``: with an estimator, as a :class:`CMeasuredController` of the
    OutputFeedback ``controller`` (sensors seeded by ``seed``); else :func:`mavctl.sil.load`."""
    if has_estimator(directory) and not is_output_feedback(controller):
        raise ExportError(f"export in {shown_text(directory)} holds an estimator: load it with the OutputFeedback "
                          "it implements (the law on the sensors it was exported with)")
    c = load_law(directory, controller)   # refuses an OutputFeedback with a package without an estimator
    return CMeasuredController(c, controller, seed) if "estimator" in c.package else c


class _Replay(SideBySide):
    """The C in the loop; the Python OutputFeedback stepped beside it, its measurements (and the input its
    filter predicts with) replayed into the C."""

    def c_input(self, x: np.ndarray, reference: np.ndarray | None, u_python: np.ndarray) -> np.ndarray:
        y, available = self.python.measurements[-1]
        return self.c.step_measured(y, available, reference, predict_command=u_python)


def compare(controller: Any, c_controller: CController | CMeasuredController,
            scenarios: Sequence[Scenario] | None = None, fidelities: Sequence[str] = ("linear", "averaged"),
            options: SimulationOptions = SimulationOptions()) -> list[ImplementationDifference]:
    """:func:`mavctl.sil.compare`, and for a law with its estimator the same on replayed measurements."""
    if not isinstance(c_controller, CMeasuredController):
        return compare_law(controller, c_controller, scenarios, fidelities, options)
    return side_by_side(_Replay(controller, c_controller), scenarios, fidelities, options)
