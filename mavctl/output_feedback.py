"""Output feedback: a control law that sees the sensors, not the state.

:class:`OutputFeedback` wraps any :class:`~mavctl.controllers.base.ControlLaw`: at each of its
samples it measures the true state through the sensor model (:class:`~mavctl.sensors.SensorSampler`,
seeded), runs the Kalman filter (:class:`~mavctl.estimator.Estimator`: from a wide initial covariance,
:func:`initial_covariance`, converging to the steady-state design; or, with ``estimator="ekf"``, the
extended Kalman filter on the averaged nonlinear model, :class:`~mavctl.ekf.ExtendedKalman`) and passes
the estimate to the wrapped law.  It is itself a ControlLaw, so it runs at every fidelity of
:func:`mavctl.closed_loop.simulate` without any change to the closed loop.  An LQR wrapped this
way is the LQG controller (``mavctl verify … --sensors FILE``).

The filter's predict step uses the input the vehicle gets: the command within the plant's range and
rate limits (the onboard software knows its actuators' limits); the design attributes (plant, K,
spec, …) are the wrapped law's, so the loop margins of ``verify`` are those of the state-feedback law.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .controllers.spec import ESTIMATORS
from .ekf import ExtendedKalman
from .errors import ArgumentError
from .estimator import Estimator, KalmanDesign, design_kalman
from .scales import noise_scales
from .sensors import SensorSampler, SensorSet
from .signals import STATES

__all__ = ["ESTIMATORS", "OutputFeedback", "initial_covariance", "output_feedback"]



class OutputFeedback:
    """``law`` run on the Kalman estimate from ``sensors`` (see the module docstring).

    kalman : the filter's design (on ``law.plant`` at the law's sample time)
    estimator : "kalman" or "ekf" (:data:`ESTIMATORS`)
    name : the law's name (default: the wrapped law's name + the sensor set's)
    measurements, estimates : the (y, available) and the 12-state estimate [SI] of every sample since the
        last reset
    """

    def __init__(self, law: Any, sensors: SensorSet, seed: int = 0, kalman: KalmanDesign | None = None,
                 estimator: str = "kalman", name: str | None = None):
        if estimator not in ESTIMATORS:
            raise ArgumentError(f"estimator {estimator!r} is not known (allowed: {', '.join(ESTIMATORS)})")
        plant = law.plant
        self.law = law
        self.sensors = sensors
        self.estimator = estimator
        self.kalman = kalman if kalman is not None else design_kalman(sensors, plant, law.dt)
        self.inputs, self.dt = tuple(law.inputs), law.dt
        self.name = name or f"{getattr(law, 'name', type(law).__name__)}+{sensors.name}"
        self._sampler = SensorSampler(self.kalman.measurement, seed)
        P0 = initial_covariance(self.kalman, plant)
        self._estimator = (Estimator(self.kalman, P0) if estimator == "kalman" else
                           ExtendedKalman(self.kalman, plant, P0, round(self.kalman.dt / plant.dt)))
        self.measurements: list[tuple[np.ndarray, np.ndarray]] = []
        self.estimates: list[np.ndarray] = []
        self._u = np.zeros(len(self.inputs))

    @property
    def filter(self) -> Estimator:
        """The running filter (an :class:`~mavctl.estimator.Estimator`, or the
        :class:`~mavctl.ekf.ExtendedKalman` with ``estimator="ekf"``)."""
        return self._estimator

    def __getattr__(self, name: str) -> Any:
        if name.startswith("_") or name in ("law", "kalman", "estimator", "sensors"):
            raise AttributeError(name)
        return getattr(self.law, name)   # the design: plant, K, spec, fallback_counts, …

    def reset(self) -> None:
        self.law.reset()
        self._sampler.reset()
        self._estimator.reset()
        self.measurements = []
        self.estimates = []
        self._u = np.zeros(len(self.inputs))

    def step(self, x: np.ndarray, reference: np.ndarray | None = None, **preview) -> np.ndarray:
        """The wrapped law's input for the estimate of the true state ``x`` [SI] from this sample's measurements
        (``preview``: the future reference, passed on to a law that takes it, :mod:`mavctl.closed_loop`)."""
        y, available = self._sampler.measure(x, self._u)
        self.measurements.append((y, available))
        estimate = self._estimator.update(y, available)
        self.estimates.append(estimate)
        u = np.asarray(self.law.step(estimate, reference, **preview), dtype=float)
        self._u = self._applied(u)
        self._estimator.predict(self._u)
        return u

    def _applied(self, u: np.ndarray) -> np.ndarray:
        """The input the vehicle gets for the command ``u``: the plant's range and rate limits, as the
        closed loop applies them (:func:`mavctl.closed_loop.simulate`, without its input-delay option)."""
        lim = self.plant.limits
        rate = lim.per_beat(self.plant.dt) * (1 if self.dt is None else round(self.dt / self.plant.dt))
        u = np.clip(u, lim.lower, lim.upper)
        return np.clip(u, self._u - rate, self._u + rate)


def initial_covariance(kalman: KalmanDesign, plant: Any) -> np.ndarray:
    """The covariance of the estimator's initial estimate (the trim): the steady-state P plus one noise
    scale (:func:`mavctl.scales.noise_scales`: 0.1 U, 0.05 n, 10°, 1 R) on each plant state [SI²] — a run
    may start that far from hover, and the filter does not know it."""
    P0 = np.array(kalman.P, dtype=float)
    n = len(STATES)
    P0[:n, :n] += np.diag(noise_scales(plant.vehicle, plant.flap_frequency) ** 2)
    return P0


def output_feedback(law: Any, sensors: SensorSet, seed: int = 0, estimator: str = "kalman",
                    name: str | None = None) -> OutputFeedback:
    """``law`` on the estimate from ``sensors`` (an LQR law: LQG) by the ``estimator`` ("kalman" or "ekf")."""
    return OutputFeedback(law, sensors, seed, estimator=estimator, name=name)
