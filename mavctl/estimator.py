"""A steady-state Kalman filter on the once-per-sample discrete plant, for a sensor set.

:func:`design_kalman` builds the estimator's model — the ZOH-discrete plant at the
controller's sample time, augmented with the random-walk biases of the sensors that have one
and with one delay line per sensor latency (d samples: d copies of that sensor's outputs) —
and solves the filter Riccati equation with python-control's ``dlqe``.  The result is a
frozen :class:`KalmanDesign`:

- ``L`` the predictor gain of ``dlqe`` (ẑ⁺ = A ẑ + B u + L (y − C ẑ − D u_prev)) and ``P`` the
  a-priori error covariance, the solution of P = A P Aᵀ − A P Cᵀ (C P Cᵀ + R)⁻¹ C P Aᵀ + Q;
- ``M`` = P Cᵀ (C P Cᵀ + R)⁻¹ the measurement-update gain (L = A M) and ``P_filtered`` =
  (I − M C) P the covariance after the update, which the controller's estimate has.

:class:`Estimator` runs it: :meth:`~Estimator.update` corrects the prior with a sample's
measurements (the rows not new this sample — slower sensors, dropouts, the first samples of a
latency — are skipped: the steady-state gain's other columns are used, a documented
simplification) and returns the 12-state estimate; :meth:`~Estimator.predict` advances with the
input applied.
"""

from __future__ import annotations

from dataclasses import dataclass

import control
import numpy as np

from .plant import Plant
from .scales import noise_scales
from .sensors import MeasurementModel, SensorSet, measurement_model
from .signals import STATES

__all__ = ["Estimator", "KalmanDesign", "design_kalman"]


@dataclass(frozen=True)
class KalmanDesign:
    """A steady-state Kalman filter (see the module docstring); matrices on the augmented state.

    states : names of the N augmented states (the 12 plant states first)
    A (N, N), B (N, m) : the estimator's model per sample; C (p, N), D (p, m) : its measurement model
    Q (N, N), R (p, p) : process and measurement noise covariances per sample [SI²]
    L (N, p), M (N, p) : predictor and update gains; P, P_filtered (N, N) : error covariances [SI²]
    measurement : the sensors' MeasurementModel; dt : the sample time [s]
    """

    states: tuple[str, ...]
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    L: np.ndarray
    M: np.ndarray
    P: np.ndarray
    P_filtered: np.ndarray
    measurement: MeasurementModel
    dt: float

    @property
    def estimate_std(self) -> np.ndarray:
        """(12,) the predicted std of each plant state's estimate after an update [SI]."""
        return np.sqrt(np.diag(self.P_filtered)[:len(STATES)])


def _augmented(plant: Plant, mm: MeasurementModel, dt: float, q_x: np.ndarray):
    """(states, A, B, C, Q) of the plant augmented with bias random walks and latency delay lines."""
    sysd = plant.discrete(dt=dt)
    Ad, Bd = np.asarray(sysd.A), np.asarray(sysd.B)
    n, m, p = Ad.shape[0], Bd.shape[1], len(mm.outputs)
    biased = [i for i in range(p) if mm.bias_walk_std[i] > 0]
    delayed = [(g, rows, mm.latency[g]) for g, rows in mm.groups.items() if mm.latency[g] > 0]
    N = n + len(biased) + sum((r.stop - r.start) * d for _, r, d in delayed)
    A, B, C, Q = np.zeros((N, N)), np.zeros((N, m)), np.zeros((p, N)), np.zeros((N, N))
    A[:n, :n], B[:n], Q[:n, :n] = Ad, Bd, np.diag(q_x ** 2)
    C[:, :n] = mm.C
    names = list(STATES)
    for j, i in enumerate(biased):
        A[n + j, n + j], Q[n + j, n + j], C[i, n + j] = 1.0, mm.bias_walk_std[i] ** 2, 1.0
        names.append(f"bias_{mm.outputs[i]}")
    at = n + len(biased)
    for group, rows, d in delayed:
        k = rows.stop - rows.start
        A[at:at + k, :n] = mm.C[rows]                      # the first copy takes this sample's output
        for j in range(1, d):
            A[at + j * k:at + (j + 1) * k, at + (j - 1) * k:at + j * k] = np.eye(k)
        C[rows, :n] = 0.0
        C[rows, at + (d - 1) * k:at + d * k] = np.eye(k)   # the sensor reports the last copy
        names += [f"{mm.outputs[rows.start + i]}_lag{j + 1}" for j in range(d) for i in range(k)]
        at += k * d
    return tuple(names), A, B, C, Q


def design_kalman(sensors: SensorSet, plant: Plant, dt: float | None = None) -> KalmanDesign:
    """The steady-state Kalman filter of ``sensors`` on ``plant`` at sample time ``dt`` [s] (None: one beat)."""
    dt = plant.dt if dt is None else dt
    mm = measurement_model(sensors, plant, dt)
    q_x = sensors.process_noise * noise_scales(plant.vehicle, plant.flap_frequency)
    states, A, B, C, Q = _augmented(plant, mm, dt, q_x)
    R = mm.R
    L, P, _ = control.dlqe(A, np.eye(len(states)), C, Q, R)
    L, P = np.asarray(L), np.asarray(P)
    P = 0.5 * (P + P.T)
    M = P @ C.T @ np.linalg.inv(C @ P @ C.T + R)
    P_filtered = (np.eye(len(states)) - M @ C) @ P
    return KalmanDesign(states=states, A=A, B=B, C=C, D=mm.D, Q=Q, R=R, L=L, M=M, P=P,
                        P_filtered=0.5 * (P_filtered + P_filtered.T), measurement=mm, dt=dt)


class Estimator:
    """The runtime filter of a :class:`KalmanDesign`: :meth:`reset`, :meth:`update`, :meth:`predict`."""

    def __init__(self, design: KalmanDesign):
        self.design = design
        self.reset()

    def reset(self) -> None:
        """Start from the trim (zero perturbation, zero biases) and no input."""
        self._prior = np.zeros(len(self.design.states))
        self._posterior = self._prior.copy()
        self._u = np.zeros(self.design.B.shape[1])

    def update(self, y: np.ndarray, available: np.ndarray | None = None) -> np.ndarray:
        """Correct the prior with the measurements ``y`` [SI] (rows not ``available`` skipped); return the
        12-state estimate [SI]."""
        d = self.design
        y = np.asarray(y, dtype=float)
        ok = np.ones(len(y), dtype=bool) if available is None else np.asarray(available, dtype=bool)
        innovation = np.where(ok, y - d.C @ self._prior - d.D @ self._u, 0.0)
        self._posterior = self._prior + d.M @ innovation
        return self._posterior[:len(STATES)].copy()

    def predict(self, u: np.ndarray) -> None:
        """Advance the estimate one sample with the input ``u`` [SI] held over it."""
        self._u = np.asarray(u, dtype=float)
        self._prior = self.design.A @ self._posterior + self.design.B @ self._u
