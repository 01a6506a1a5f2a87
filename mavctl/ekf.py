"""An extended Kalman filter on the averaged nonlinear model, for large motions.

The filter has the augmented state of the steady-state Kalman filter (:mod:`mavctl.estimator`:
the 12 plant states, the random-walk wind, the sensors' random-walk biases and their latency
delay lines) and the same measurement model, noise covariances and update (the time-varying
Kalman update in Joseph form, :meth:`mavctl.estimator.Estimator.update`); only the prediction of
the 12 plant states differs:

- the state is advanced by the averaged fidelity's one-beat map
  (:func:`mavctl.simulators.averaged_beat`: the cycle-averaged blade-element wrench, RK4), at the
  kinematics of the input applied and at the estimated wind, once per wingbeat of the sample;
- the covariance by the Jacobians of that map in the state and in the wind, taken by CasADi
  (:func:`beat_jacobian`: one Function returning x_next, ∂x_next/∂x and ∂x_next/∂wind); the
  augmented states' rows are the Kalman design's own (they are linear).

At hover the averaged map's Jacobian is the design plant's ZOH matrix up to the RK4 and
quadrature error of the averaged fidelity (``tests/test_ekf.py`` measures it), so on small motions
the EKF is the linear filter's time-varying recursion; on large ones (30° of attitude, 0.5 U) it
keeps the gravity and aerodynamic nonlinearity the linear filter misses.
"""

from __future__ import annotations

import functools

import casadi as ca
import numpy as np

from . import blade_element as be
from .estimator import Estimator, KalmanDesign
from .plant import Plant, kinematic_parameters
from .signals import STATES
from .simulators import stepper

__all__ = ["ExtendedKalman", "beat_jacobian"]

_N = len(STATES)


@functools.lru_cache(maxsize=32)
def beat_jacobian(beat: ca.Function) -> ca.Function:
    """``(x[12], params, wind[3]) -> (x_next, F, G)`` for a one-beat map ``beat(x, params, wind) -> x_next``
    (an SX Function, e.g. :func:`mavctl.simulators.averaged_beat`): F = ∂x_next/∂x (12, 12), G =
    ∂x_next/∂wind (12, 3), exact (CasADi's algorithmic differentiation)."""
    x, params, wind = ca.SX.sym("x", _N), ca.SX.sym("params", len(be.PARAMETERS)), ca.SX.sym("wind", 3)
    x_next = beat(x, params, wind)
    return ca.Function("averaged_beat_jacobian", [x, params, wind],
                       [x_next, ca.jacobian(x_next, x), ca.jacobian(x_next, wind)],
                       ["x", "params", "wind"], ["x_next", "F", "G"])


class ExtendedKalman(Estimator):
    """The EKF of a :class:`~mavctl.estimator.KalmanDesign` on ``plant``'s averaged nonlinear model.

    kalman : the linear design (its augmented states, measurement model, Q and R; its A and B give
        the rows of the non-plant states); plant : the plant whose averaged fidelity predicts
    initial_covariance : (N, N) the covariance of the initial estimate (the trim) [SI²] (required:
        an EKF always runs the time-varying recursion)
    beats : wingbeats per filter sample (the controller's sample time ÷ the plant's beat)
    """

    def __init__(self, kalman: KalmanDesign, plant: Plant, initial_covariance: np.ndarray, beats: int = 1):
        self.plant = plant
        self.beats = int(beats)
        self._wind = slice(_N, _N + 3) if "wind_x" in kalman.states else None
        super().__init__(kalman, initial_covariance)

    @property
    def _map(self) -> ca.Function:
        """The averaged beat and its Jacobians (built once per model, shared; not pickled: a worker rebuilds it)."""
        return beat_jacobian(stepper(self.plant, "averaged").f)

    def propagate(self, z: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(z⁺, F): the augmented state ``z`` advanced one sample with input ``u`` [SI] held over it, and the
        Jacobian ∂z⁺/∂z (N, N) of that step."""
        d = self.design
        params = kinematic_parameters(self.plant.trim_params, self.plant.inputs, u)
        wind = z[self._wind] if self._wind is not None else np.zeros(3)
        x, Fx, Gw = z[:_N], np.eye(_N), np.zeros((_N, 3))
        for _ in range(self.beats):
            x_next, F, G = (np.array(v) for v in self._map(x, params, wind))
            x, Fx, Gw = x_next.ravel(), F @ Fx, F @ Gw + G
        J = d.A.copy()
        J[:_N, :_N] = Fx
        if self._wind is not None:
            J[:_N, self._wind] = Gw
        z_next = d.A @ z + d.B @ u         # the bias, wind and delay-line rows are linear
        z_next[:_N] = x
        return z_next, J

    def predict(self, u: np.ndarray) -> None:
        """Advance the estimate one sample with the input ``u`` [SI] held over it (the averaged model), and
        its covariance by the model's Jacobian."""
        self._u = np.asarray(u, dtype=float)
        self._prior, J = self.propagate(self._posterior, self._u)
        P = J @ self._P @ J.T + self.design.Q
        self._P = 0.5 * (P + P.T)
