"""Output feedback: a control law that sees the sensors, not the state.

:class:`OutputFeedback` wraps any :class:`~mavctl.controllers.base.ControlLaw`: at each of its
samples it measures the true state through the sensor model (:class:`~mavctl.sensors.SensorSampler`,
seeded), runs the steady-state Kalman filter (:class:`~mavctl.estimator.Estimator`) and passes
the estimate to the wrapped law.  It is itself a ControlLaw, so it runs at every fidelity of
:func:`mavctl.closed_loop.simulate` without any change to the closed loop.  An LQR wrapped this
way is the LQG controller (``mavctl verify … --sensors FILE``).

The filter's predict step uses the wrapped law's command (the closed loop's saturation is not
seen); the design attributes (plant, K, spec, …) are the wrapped law's, so the loop margins of
``verify`` are those of the state-feedback law.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .estimator import Estimator, KalmanDesign, design_kalman
from .sensors import SensorSampler, SensorSet

__all__ = ["OutputFeedback", "output_feedback"]


class OutputFeedback:
    """``law`` run on the Kalman estimate from ``sensors`` (see the module docstring).

    kalman : the filter's design (on ``law.plant`` at the law's sample time)
    measurements : the (y, available) of every sample since the last reset
    """

    def __init__(self, law: Any, sensors: SensorSet, seed: int = 0, kalman: KalmanDesign | None = None):
        plant = law.plant
        self.law = law
        self.sensors = sensors
        self.kalman = kalman if kalman is not None else design_kalman(sensors, plant, law.dt)
        self.inputs, self.dt = tuple(law.inputs), law.dt
        self.name = f"{getattr(law, 'name', type(law).__name__)}+{sensors.name}"
        self._sampler = SensorSampler(self.kalman.measurement, seed)
        self._estimator = Estimator(self.kalman)
        self.measurements: list[tuple[np.ndarray, np.ndarray]] = []
        self._u = np.zeros(len(self.inputs))

    def __getattr__(self, name: str) -> Any:
        if name.startswith("_") or name in ("law", "kalman"):
            raise AttributeError(name)
        return getattr(self.law, name)   # the design: plant, K, spec, fallback_counts, …

    def reset(self) -> None:
        self.law.reset()
        self._sampler.reset()
        self._estimator.reset()
        self.measurements = []
        self._u = np.zeros(len(self.inputs))

    def step(self, x: np.ndarray, reference: np.ndarray | None = None) -> np.ndarray:
        """The wrapped law's input for the estimate of the true state ``x`` [SI] from this sample's measurements."""
        y, available = self._sampler.measure(x, self._u)
        self.measurements.append((y, available))
        estimate = self._estimator.update(y, available)
        u = np.asarray(self.law.step(estimate, reference), dtype=float)
        self._estimator.predict(u)
        self._u = u
        return u


def output_feedback(law: Any, sensors: SensorSet, seed: int = 0) -> OutputFeedback:
    """``law`` on the Kalman estimate from ``sensors`` (an LQR law: LQG)."""
    return OutputFeedback(law, sensors, seed)
