"""A steady-state Kalman filter on the once-per-sample discrete plant, for a sensor set.

:func:`design_kalman` builds the estimator's model — the ZOH-discrete plant at the
controller's sample time, augmented with the random-walk biases of the sensors that have one
and with one delay line per sensor latency (d samples: d copies of that sensor's outputs) —
and with a random-walk wind (world x, y, z; it enters as the linear fidelity's does) so that a
steady wind does not bias the estimate, and solves the filter Riccati equation with
python-control's ``dlqe``.  The result is a frozen :class:`KalmanDesign`:

- ``L`` the predictor gain of ``dlqe`` (ẑ⁺ = A ẑ + B u + L (y − C ẑ − D u_prev)) and ``P`` the
  a-priori error covariance, the solution of P = A P Aᵀ − A P Cᵀ (C P Cᵀ + R)⁻¹ C P Aᵀ + Q;
- ``M`` = P Cᵀ (C P Cᵀ + R)⁻¹ the measurement-update gain (L = A M) and ``P_filtered`` =
  (I − M C) P the covariance after the update, which the controller's estimate has.

:class:`Estimator` runs it: :meth:`~Estimator.update` corrects the prior with a sample's
measurements (the rows not new this sample — slower sensors, dropouts, the first samples of a
latency — are skipped: with the steady-state gain its other columns are used, a documented
simplification; with an initial covariance the time-varying recursion uses exactly the rows
measured) and returns the 12-state estimate; :meth:`~Estimator.predict` advances with the
input applied.
"""

from __future__ import annotations

from dataclasses import dataclass

import control
import numpy as np
import scipy.linalg

from .controllers.lqr import SYNTHESIS_ERRORS
from .errors import ArgumentError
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


def _discrete_with_wind(plant: Plant, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A, B, E) of the plant ZOH-discrete over ``dt`` [s], E for a wind [m/s] held over the sample (the
    aerodynamics sees the velocity less the wind, at zero attitude as the linear fidelity has it)."""
    A = np.asarray(plant.A, dtype=float)
    n, m = A.shape[0], np.asarray(plant.B).shape[1]
    E = np.zeros((n, 3))
    E[0:6] = -A[0:6, 0:3]
    big = np.zeros((n + m + 3, n + m + 3))
    big[:n, :n], big[:n, n:n + m], big[:n, n + m:] = A, plant.B, E
    phi = scipy.linalg.expm(big * dt)
    return phi[:n, :n], phi[:n, n:n + m], phi[:n, n + m:]


def _augmented(plant: Plant, mm: MeasurementModel, dt: float, q_x: np.ndarray, wind_std: float):
    """(states, A, B, C, Q) of the plant augmented with a random-walk wind (``wind_std`` [m/s] per sample;
    0: none), the sensors' bias random walks and their latency delay lines."""
    Ad, Bd, Ed = _discrete_with_wind(plant, dt)
    n, m, p = Ad.shape[0], Bd.shape[1], len(mm.outputs)
    nw = 3 if wind_std > 0 else 0
    biased = [i for i in range(p) if mm.bias_walk_std[i] > 0]
    delayed = [(g, rows, mm.latency[g]) for g, rows in mm.groups.items() if mm.latency[g] > 0]
    N = n + nw + len(biased) + sum((r.stop - r.start) * d for _, r, d in delayed)
    A, B, C, Q = np.zeros((N, N)), np.zeros((N, m)), np.zeros((p, N)), np.zeros((N, N))
    A[:n, :n], B[:n], Q[:n, :n] = Ad, Bd, np.diag(q_x ** 2)
    C[:, :n] = mm.C
    names = list(STATES)
    if nw:
        A[:n, n:n + 3], A[n:n + 3, n:n + 3], Q[n:n + 3, n:n + 3] = Ed, np.eye(3), wind_std ** 2 * np.eye(3)
        names += ["wind_x", "wind_y", "wind_z"]
    for j, i in enumerate(biased):
        at = n + nw + j
        A[at, at], Q[at, at], C[i, at] = 1.0, mm.bias_walk_std[i] ** 2, 1.0
        names.append(f"bias_{mm.outputs[i]}")
    at = n + nw + len(biased)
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
    wind_std = sensors.wind_noise * plant.vehicle.mean_flapping_speed
    states, A, B, C, Q = _augmented(plant, mm, dt, q_x, wind_std)
    R = mm.R
    try:
        L, P, _ = control.dlqe(A, np.eye(len(states)), C, Q, R)
    except SYNTHESIS_ERRORS as exc:
        raise ArgumentError(f"sensor set {sensors.name!r}: no Kalman filter on {plant.vehicle.name} ({' '.join(str(exc).split())}); the "
                            "sensors must see every state that does not decay by itself (a gyro alone does not see "
                            "position or attitude: add motion capture)") from None
    L, P = np.asarray(L), np.asarray(P)
    P = 0.5 * (P + P.T)
    M = P @ C.T @ np.linalg.inv(C @ P @ C.T + R)
    P_filtered = (np.eye(len(states)) - M @ C) @ P
    return KalmanDesign(states=states, A=A, B=B, C=C, D=mm.D, Q=Q, R=R, L=L, M=M, P=P,
                        P_filtered=0.5 * (P_filtered + P_filtered.T), measurement=mm, dt=dt)


class Estimator:
    """The runtime filter of a :class:`KalmanDesign`: :meth:`reset`, :meth:`update`, :meth:`predict`.

    initial_covariance : None — the steady-state gain M from the first sample on (the design);
        else (N, N) the covariance of the initial estimate [SI²]: the filter then runs the
        time-varying Kalman recursion from it (gain from the rows actually measured each sample),
        which converges to the steady-state design, so a large initial error decays at once
    """

    def __init__(self, design: KalmanDesign, initial_covariance: np.ndarray | None = None):
        self.design = design
        self.initial_covariance = None if initial_covariance is None else np.asarray(initial_covariance, dtype=float)
        self.reset()

    def reset(self) -> None:
        """Start from the trim (zero perturbation, zero biases) and no input."""
        self._prior = np.zeros(len(self.design.states))
        self._posterior = self._prior.copy()
        self._u = np.zeros(self.design.B.shape[1])
        self._P = None if self.initial_covariance is None else self.initial_covariance.copy()

    @property
    def state(self) -> np.ndarray:
        """The augmented state estimate after the last update [SI] (names: ``design.states``)."""
        return self._posterior.copy()

    def update(self, y: np.ndarray, available: np.ndarray | None = None) -> np.ndarray:
        """Correct the prior with the measurements ``y`` [SI] (rows not ``available`` skipped); return the
        12-state estimate [SI]."""
        d = self.design
        y = np.asarray(y, dtype=float)
        ok = np.ones(len(y), dtype=bool) if available is None else np.asarray(available, dtype=bool)
        innovation = np.where(ok, y - d.C @ self._prior - d.D @ self._u, 0.0)
        if self._P is None:
            self._posterior = self._prior + d.M @ innovation
        else:
            C, P = d.C[ok], self._P
            M = np.linalg.solve(C @ P @ C.T + d.R[np.ix_(ok, ok)], C @ P).T
            self._posterior = self._prior + M @ innovation[ok]
            J = np.eye(len(P)) - M @ C                       # Joseph form: stays symmetric positive definite
            self._P = J @ P @ J.T + M @ d.R[np.ix_(ok, ok)] @ M.T
        return self._posterior[:len(STATES)].copy()

    def predict(self, u: np.ndarray) -> None:
        """Advance the estimate one sample with the input ``u`` [SI] held over it."""
        self._u = np.asarray(u, dtype=float)
        self._prior = self.design.A @ self._posterior + self.design.B @ self._u
        if self._P is not None:
            P = self.design.A @ self._P @ self.design.A.T + self.design.Q
            self._P = 0.5 * (P + P.T)
