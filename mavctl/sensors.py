"""Sensor models: an IMU (gyro, optional accelerometer) and motion capture, sampled per controller sample.

A sensor file holds one ``[sensors]`` table (``mavctl/data/default_sensors.toml`` is the
documented default set).  :func:`load_sensors` validates it once into a frozen
:class:`SensorSet`; :func:`measurement_model` turns a set into the linear measurement model
on a plant at the controller's sample time (:class:`MeasurementModel`: y = C x + D u_prev +
v, noise covariance R, each sensor's sampling interval, latency and dropout); a
:class:`SensorSampler` draws the seeded measurements of the true state in the closed loop.

Conventions (one place):

- a sensor of rate f_s samples every ``max(1, round(f_c / f_s))`` controller samples (f_c the
  controller's sample rate); a faster sensor delivers its latest sample (no averaging);
- a white-noise density σ_d gives a per-sample standard deviation σ_d · sqrt(f_s / 2) (the
  noise band-limited to the sensor's Nyquist frequency);
- a bias starts N(0, bias²) and walks by N(0, walk² · dt) per sample (dt [s]);
- the accelerometer measures the specific force (the aerodynamic force over the mass) in the
  body frame: the plant's velocity rows without their gravity (attitude) columns, with the input
  of the previous sample (the sample is taken just before the new command);
- motion capture measures x, y, z and φ_b, θ_b, ψ_b; a latency of d samples reports the state
  d samples ago (none in the first d samples); a latency in ms is rounded to whole samples;
  each sample is lost with the dropout probability.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from . import _files
from ._schema import Number, Quantity, String, Table, Validator, identifier, in_range, nonnegative, positive
from .errors import SpecFileError
from .plant import Plant
from .signals import STATE_INDEX, STATES

__all__ = ["Accelerometer", "DEFAULT_SENSORS", "Gyro", "MeasurementModel", "MotionCapture", "SensorSampler",
           "SensorSet", "load_sensors", "measurement_model", "parse_sensors"]

DEFAULT_SENSORS = "default_sensors.toml"

_RATES = ("p", "q", "r")
_VELOCITIES = ("u", "v", "w")
_POSITIONS = ("x", "y", "z")
_ATTITUDES = ("phi_b", "theta_b", "psi_b")


@dataclass(frozen=True)
class Gyro:
    """noise_density [rad/s/√Hz]; bias : initial bias std [rad/s]; bias_random_walk [rad/s/√s]; rate [Hz]"""

    noise_density: float
    bias: float
    bias_random_walk: float
    rate: float


@dataclass(frozen=True)
class Accelerometer:
    """noise_density [m/s²/√Hz]; bias : initial bias std [m/s²]; bias_random_walk [m/s²/√s]; rate [Hz]"""

    noise_density: float
    bias: float
    bias_random_walk: float
    rate: float


@dataclass(frozen=True)
class MotionCapture:
    """position_noise [m], attitude_noise [rad] (per-sample std); rate [Hz];
    latency : ``latency_beats`` whole wingbeats, or ``latency_time`` [s] (exactly one is set);
    dropout : probability that a sample is lost [-]"""

    position_noise: float
    attitude_noise: float
    rate: float
    latency_beats: int | None
    latency_time: float | None
    dropout: float


@dataclass(frozen=True)
class SensorSet:
    """A validated ``[sensors]`` table.  process_noise : the estimator's process-noise std per sample, as a
    fraction of each state's noise scale (:func:`mavctl.scales.noise_scales`) [-]; wind_noise : the std of
    the estimator's random-walk wind per sample, as a fraction of U (the mean flapping speed) [-] (0: no wind
    states)."""

    name: str
    gyro: Gyro | None
    accelerometer: Accelerometer | None
    motion_capture: MotionCapture | None
    process_noise: float
    wind_noise: float = 0.0
    source: str = ""

    def to_dict(self) -> dict[str, Any]:
        def d(x: Any) -> Any:
            return None if x is None else dict(vars(x))
        return {"name": self.name, "gyro": d(self.gyro), "accelerometer": d(self.accelerometer),
                "motion_capture": d(self.motion_capture), "process_noise": self.process_noise,
                "wind_noise": self.wind_noise,
                "source": self.source, "units": {"gyro": "rad/s, rad/s/sqrt(Hz), Hz", "accelerometer":
                                                 "m/s^2, m/s^2/sqrt(Hz), Hz", "motion_capture": "m, rad, Hz, s"}}


_rate = Quantity("frequency", check=positive, doc="sample rate")
_IMU = {
    "gyro": {"noise_density": Quantity("rate_noise_density", check=nonnegative),
             "bias": Quantity("angular_rate", required=False, default=0.0, check=nonnegative),
             "bias_random_walk": Quantity("rate_random_walk", required=False, default=0.0, check=nonnegative),
             "rate": _rate},
    "accelerometer": {"noise_density": Quantity("acceleration_noise_density", check=nonnegative),
                      "bias": Quantity("acceleration", required=False, default=0.0, check=nonnegative),
                      "bias_random_walk": Quantity("acceleration_random_walk", required=False, default=0.0,
                                                   check=nonnegative),
                      "rate": _rate},
}
_MOCAP = {
    "position_noise": Quantity("length", check=nonnegative),
    "attitude_noise": Quantity("angle", check=nonnegative),
    "rate": _rate,
    "latency_beats": Number(required=False, integer=True, check=in_range(0, 100)),
    "latency_time": Quantity("time", required=False, check=in_range(0.0, 1.0, unit="s")),
    "dropout": Number(required=False, default=0.0, check=in_range(0.0, 1.0, hi_open=True)),
}


def _schema() -> dict[str, Any]:
    return {
        "schema": Number(integer=True, check=in_range(1, 1)),
        "sensors": Table({
            "name": String(check=identifier),
            "description": String(required=False, default=""),
            "source": String(required=False, default=""),
            "process_noise": Number(required=False, default=0.01, check=positive),
            "wind_noise": Number(required=False, default=0.0, check=nonnegative),
            "gyro": Table(_IMU["gyro"], required=False),
            "accelerometer": Table(_IMU["accelerometer"], required=False),
            "motion_capture": Table(_MOCAP, required=False),
        }),
    }


def parse_sensors(data: dict, path: str | Path = "<sensors>") -> SensorSet:
    """Validate a parsed sensor file; one :class:`~mavctl.errors.SpecFileError` naming the key if it is bad."""
    v = Validator(path, SpecFileError)
    d = v.table(data, _schema())["sensors"]
    raw = data["sensors"]
    mocap = None
    if "motion_capture" in raw:
        m = d["motion_capture"]
        if (m["latency_beats"] is None) == (m["latency_time"] is None):
            v.fail("sensors.motion_capture", "give exactly one of latency_beats (whole wingbeats) and "
                   "latency_time (e.g. { value = 4, unit = \"ms\" })")
        mocap = MotionCapture(**m)
    gyro = Gyro(**d["gyro"]) if "gyro" in raw else None
    acc = Accelerometer(**d["accelerometer"]) if "accelerometer" in raw else None
    if gyro is None and mocap is None:
        v.fail("sensors", "needs a gyro or a motion_capture table (an accelerometer alone cannot see attitude "
               "or position)")
    return SensorSet(name=d["name"], gyro=gyro, accelerometer=acc, motion_capture=mocap,
                     process_noise=d["process_noise"], wind_noise=d["wind_noise"], source=d["source"])


def load_sensors(path: str | Path | None = None) -> SensorSet:
    """The sensor set of a file, or (None) the default set shipped in the package."""
    data, label = _files.read_toml_or_packaged(path, DEFAULT_SENSORS, "<default sensors>", SpecFileError)
    return parse_sensors(data, label)


# -- the measurement model on a plant -------------------------------------------------------

@dataclass(frozen=True)
class MeasurementModel:
    """The linear measurement model of a sensor set on a plant, per controller sample.

    y_k = C x_{k - latency_j} + D u_{k-1} + bias + v_k, for the rows of sensor group j.
    outputs : names of the p measured signals ("gyro_p", …, "mocap_x", …)
    C : (p, 12); D : (p, m); noise_std : (p,) per-sample standard deviations [SI]
    groups : sensor name -> the row slice of its outputs
    every : sensor name -> samples between its samples; latency : sensor name -> samples
    dropout : sensor name -> loss probability [-]
    bias_std, bias_walk_std : (p,) initial bias std and per-sample bias walk std [SI]
    dt : the sample time [s]
    """

    outputs: tuple[str, ...]
    C: np.ndarray
    D: np.ndarray
    noise_std: np.ndarray
    groups: dict[str, slice]
    every: dict[str, int]
    latency: dict[str, int]
    dropout: dict[str, float]
    bias_std: np.ndarray
    bias_walk_std: np.ndarray
    dt: float

    @property
    def R(self) -> np.ndarray:
        """(p, p) the measurement-noise covariance [SI²]."""
        return np.diag(self.noise_std ** 2)


def _rows(names: tuple[str, ...]) -> np.ndarray:
    C = np.zeros((len(names), len(STATES)))
    for i, s in enumerate(names):
        C[i, STATE_INDEX[s]] = 1.0
    return C


def _every(rate: float, dt: float) -> int:
    return max(1, int(round(1.0 / (rate * dt))))


def measurement_model(sensors: SensorSet, plant: Plant, dt: float | None = None) -> MeasurementModel:
    """The measurement model of ``sensors`` on ``plant`` at sample time ``dt`` [s] (None: one wingbeat)."""
    dt = plant.dt if dt is None else dt
    m = len(plant.inputs)
    names: list[str] = []
    blocks: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []
    groups, every, latency, dropout = {}, {}, {}, {}

    def add(group: str, outputs: tuple[str, ...], C, D, std, bias, walk, rate, lag=0, drop=0.0) -> None:
        start = len(names)
        names.extend(f"{group}_{o}" for o in outputs)
        k = len(outputs)
        blocks.append((C, D, np.full(k, std), np.full(k, bias), np.full(k, walk * math.sqrt(dt))))
        groups[group] = slice(start, start + k)
        every[group], latency[group], dropout[group] = _every(rate, dt), lag, drop

    g = sensors.gyro
    if g is not None:
        add("gyro", _RATES, _rows(_RATES), np.zeros((3, m)), g.noise_density * math.sqrt(g.rate / 2), g.bias,
            g.bias_random_walk, g.rate)
    a = sensors.accelerometer
    if a is not None:
        C = np.array(plant.A, dtype=float)[[STATE_INDEX[s] for s in _VELOCITIES]].copy()
        C[:, [STATE_INDEX["phi_b"], STATE_INDEX["theta_b"]]] = 0.0   # gravity is not a specific force
        D = np.array(plant.B, dtype=float)[[STATE_INDEX[s] for s in _VELOCITIES]]
        add("accel", _VELOCITIES, C, D, a.noise_density * math.sqrt(a.rate / 2), a.bias, a.bias_random_walk, a.rate)
    mc = sensors.motion_capture
    if mc is not None:
        lag = (mc.latency_beats * plant.dt if mc.latency_beats is not None else mc.latency_time)
        samples = int(round(lag / dt))
        std = np.array([mc.position_noise] * 3 + [mc.attitude_noise] * 3)
        add("mocap", _POSITIONS + _ATTITUDES, _rows(_POSITIONS + _ATTITUDES), np.zeros((6, m)), 0.0, 0.0, 0.0,
            mc.rate, samples, mc.dropout)
        blocks[-1] = (blocks[-1][0], blocks[-1][1], std, blocks[-1][3], blocks[-1][4])
    C, D, std, bias, walk = (np.vstack([b[i] for b in blocks]) if i < 2 else np.concatenate([b[i] for b in blocks])
                             for i in range(5))
    return MeasurementModel(outputs=tuple(names), C=C, D=D, noise_std=std, groups=groups, every=every,
                            latency=latency, dropout=dropout, bias_std=bias, bias_walk_std=walk, dt=dt)


class SensorSampler:
    """Seeded measurements of the true state, one call per controller sample (:meth:`measure`)."""

    def __init__(self, model: MeasurementModel, seed: int = 0):
        self.model = model
        self.seed = seed
        self.reset()

    def reset(self) -> None:
        """Restart the noise (same seed), draw the initial biases, empty the latency buffers."""
        self._rng = np.random.default_rng(self.seed)
        self._bias = self.model.bias_std * self._rng.standard_normal(len(self.model.outputs))
        self._history: deque[np.ndarray] = deque(maxlen=max(self.model.latency.values(), default=0) + 1)
        self._k = 0

    def measure(self, x: np.ndarray, u_previous: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(y, available): the p measurements [SI] of the true state ``x`` (the input ``u_previous`` of
        the previous sample for the accelerometer) and which are new this sample (bool, (p,))."""
        mm, k = self.model, self._k
        clean = mm.C @ np.asarray(x, dtype=float) + mm.D @ np.asarray(u_previous, dtype=float)
        self._history.append(clean)
        y = np.full(len(mm.outputs), np.nan)
        available = np.zeros(len(mm.outputs), dtype=bool)
        noise = mm.noise_std * self._rng.standard_normal(len(mm.outputs))
        for group, rows in mm.groups.items():
            lag = mm.latency[group]
            lost = mm.dropout[group] > 0 and self._rng.random() < mm.dropout[group]
            if k % mm.every[group] or k < lag or lost:
                continue
            y[rows] = self._history[-1 - lag][rows] + self._bias[rows] + noise[rows]
            available[rows] = True
        self._bias = self._bias + mm.bias_walk_std * self._rng.standard_normal(len(mm.outputs))
        self._k += 1
        return y, available
