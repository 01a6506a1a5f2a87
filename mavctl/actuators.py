"""Actuator dynamics: each input follows its command through a first- or second-order response.

An actuator file holds one ``[actuators]`` table with a sub-table per input (any of the plant's
inputs; an input without one follows its command exactly):

    [actuators.stroke_amplitude]
    order = 1                                   # or 2
    bandwidth = { value = 40, unit = "Hz" }     # or bandwidth_per_beat = 0.2 (cycles per wingbeat)
    damping = 0.7                               # order 2 only
    rate_limit = 50.0                           # optional, [input unit]/s
    deadband = 0.001                            # optional, [input unit]

:class:`WithActuators` wraps a :class:`~mavctl.controllers.base.ControlLaw`: per sample, the
command passes the deadband (a change smaller than it is ignored), then the response
(the ZOH-discrete filter at the law's sample time; the position at the end of the sample is
applied over it, so an infinite bandwidth passes the command unchanged), then the rate limit.
The closed loop's range and rate limits still apply after it.

A vehicle file's ``[actuators.<input>]`` table may give the same dynamics keys (:data:`DYNAMICS`:
order, bandwidth or bandwidth_per_beat, damping, deadband) beside its range and ``rate``; they are
validated here (:func:`vehicle_dynamics`) into ``Vehicle.actuator_dynamics``.  Such a response has
no rate limit of its own: the vehicle's ``rate`` limits its output in the closed loop, as for any
vehicle.  :func:`mavctl.closed_loop.simulate` always puts a law behind its vehicle's dynamics
(:func:`behind_vehicle_actuators`), unless the law is already behind :class:`WithActuators` — an
actuator file given explicitly replaces the vehicle's model.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import scipy.linalg

from . import _files
from ._schema import Number, Quantity, Table, Validator, in_range, nonnegative, positive
from .errors import ArgumentError, SpecFileError
from .signals import INPUTS

__all__ = ["DYNAMICS", "Actuator", "ActuatorSet", "WithActuators", "behind_actuators", "behind_vehicle_actuators",
           "load_actuators", "parse_actuators", "response", "vehicle_dynamics"]


@dataclass(frozen=True)
class Actuator:
    """order : 1 or 2; bandwidth [Hz] or bandwidth_per_beat [cycles per wingbeat] (exactly one set);
    damping [-] (order 2); rate_limit [input unit/s] (None: none); deadband [input unit]"""

    input: str
    order: int
    bandwidth: float | None
    bandwidth_per_beat: float | None
    damping: float
    rate_limit: float | None
    deadband: float

    def bandwidth_hz(self, flap_frequency: float) -> float:
        return self.bandwidth if self.bandwidth is not None else self.bandwidth_per_beat * flap_frequency


@dataclass(frozen=True)
class ActuatorSet:
    """The validated ``[actuators]`` table: one :class:`Actuator` per input named; ``source``: where
    the model comes from (``"actuator file PATH"`` or ``"vehicle file PATH"``)."""

    actuators: tuple[Actuator, ...]
    source: str = ""

    @property
    def origin(self) -> str:
        """``"vehicle file"``, ``"actuator file"`` or ``""``: the kind of :attr:`source`."""
        return next((k for k in ("vehicle file", "actuator file") if self.source.startswith(k)), "")

    def restricted(self, inputs: tuple[str, ...]) -> "ActuatorSet | None":
        """The actuators of ``inputs`` only (None: none of them has one)."""
        kept = tuple(a for a in self.actuators if a.input in inputs)
        return ActuatorSet(kept, self.source) if kept else None

    def to_dict(self) -> dict[str, Any]:
        return {"source": self.source, "actuators": [dict(vars(a)) for a in self.actuators],
                "units": {"bandwidth": "Hz", "bandwidth_per_beat": "1/wingbeat", "rate_limit": "input unit/s"}}


#: The dynamics keys of one input's actuator, in an actuator file and in a vehicle file.
DYNAMICS = {
    "order": Number(required=False, default=1, integer=True, check=in_range(1, 2)),
    "bandwidth": Quantity("frequency", required=False, check=positive),
    "bandwidth_per_beat": Number(required=False, check=positive),
    "damping": Number(required=False, default=0.7, check=in_range(0.0, 10.0, lo_open=True)),
    "deadband": Number(required=False, default=0.0, check=nonnegative),
}
_ACTUATOR = {**DYNAMICS, "rate_limit": Number(required=False, check=positive)}


def _actuator(v: Validator, name: str, a: dict, rate_limit: float | None) -> Actuator:
    """The :class:`Actuator` of input ``name`` from its validated table ``a`` (the :data:`DYNAMICS` keys)."""
    if (a["bandwidth"] is None) == (a["bandwidth_per_beat"] is None):
        v.fail(f"actuators.{name}", "give exactly one of bandwidth (e.g. { value = 40, unit = \"Hz\" }) and "
               "bandwidth_per_beat (cycles per wingbeat)")
    return Actuator(input=name, rate_limit=rate_limit, **{k: a[k] for k in DYNAMICS})


def parse_actuators(data: dict, path: str | Path = "<actuators>") -> ActuatorSet:
    """Validate a parsed actuator file; one :class:`~mavctl.errors.SpecFileError` naming the key if it is bad."""
    v = Validator(path, SpecFileError)
    d = v.table(data, {"schema": Number(integer=True, check=in_range(1, 1)),
                       "actuators": Table({k: Table(_ACTUATOR, required=False) for k in INPUTS})})
    out = []
    for name in INPUTS:
        if name not in data["actuators"]:
            continue
        a = d["actuators"][name]
        out.append(_actuator(v, name, a, a["rate_limit"]))
    if not out:
        v.fail("actuators", f"names no input (allowed: {', '.join(INPUTS)})")
    return ActuatorSet(tuple(out), f"actuator file {path}")


def vehicle_dynamics(raw: dict, validated: dict, inputs: tuple[str, ...], v: Validator) -> ActuatorSet | None:
    """The actuator dynamics of a vehicle file: ``raw`` and ``validated`` its ``[actuators]`` table as
    read and as validated (with the :data:`DYNAMICS` keys in each input's table), ``inputs`` the
    vehicle's inputs.  An input's table gives dynamics when it has any :data:`DYNAMICS` key; its
    rate limit is the vehicle's ``rate`` (applied by the closed loop), so the response has none.
    None: no input has dynamics (ideal actuators)."""
    out = []
    for name, table in raw.items():
        if not isinstance(table, dict) or not any(k in table for k in DYNAMICS):
            continue
        if name not in inputs:
            v.fail(f"actuators.{name}", f"has actuator dynamics but is not one of the vehicle's inputs "
                   f"({', '.join(inputs)})")
        out.append(_actuator(v, name, validated[name], None))
    return ActuatorSet(tuple(out), f"vehicle file {v.path}") if out else None


def load_actuators(path: str | Path) -> ActuatorSet:
    """The actuator set of a file."""
    p = Path(path)
    if not p.is_file():
        raise SpecFileError(f"{p}: no such file")
    return parse_actuators(_files.read_toml(p, SpecFileError), p)


def response(a: Actuator, flap_frequency: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """(Φ, Γ) of the actuator's ZOH-discrete response over ``dt`` [s]; state (position[, rate])."""
    w = 2 * math.pi * a.bandwidth_hz(flap_frequency)
    if a.order == 1:
        decay = math.exp(-w * dt)
        return np.array([[decay]]), np.array([1.0 - decay])
    Ac = np.array([[0.0, 1.0], [-w * w, -2 * a.damping * w]])
    Bc = np.array([[0.0], [w * w]])
    big = scipy.linalg.expm(np.block([[Ac, Bc], [np.zeros((1, 3))]]) * dt)
    return big[:2, :2], big[:2, 2]


class WithActuators:
    """``law`` whose commands pass through the actuators of ``actuators`` (see the module docstring)."""

    def __init__(self, law: Any, actuators: ActuatorSet, plant: Any = None):
        self.law, self.actuators = law, actuators
        self.inputs, self.dt = tuple(law.inputs), law.dt
        unknown = [a.input for a in actuators.actuators if a.input not in self.inputs]
        if unknown:
            raise ArgumentError(f"actuator for {unknown[0]!r}: not an input of the controller "
                                f"(inputs: {', '.join(self.inputs)})")
        self.name = getattr(law, "name", type(law).__name__)
        plant = law.plant if plant is None else plant
        dt = plant.dt if law.dt is None else law.dt
        self._dt = dt
        self._models = {self.inputs.index(a.input): (a, *response(a, plant.flap_frequency, dt))
                        for a in actuators.actuators}
        self.reset()

    def __getattr__(self, name: str) -> Any:
        if name.startswith("_") or name in ("law", "actuators"):
            raise AttributeError(name)
        return getattr(self.law, name)

    def reset(self) -> None:
        self.law.reset()
        self._state = {j: np.zeros(len(phi)) for j, (_, phi, _) in self._models.items()}
        self._passed = np.zeros(len(self.inputs))   # the command after the deadband
        self._out = np.zeros(len(self.inputs))

    def step(self, x: np.ndarray, reference: np.ndarray | None = None, **preview) -> np.ndarray:
        """The actuators' outputs [SI] for the wrapped law's command at ``x`` (and reference; ``preview``:
        the future reference, passed on to a law that takes it, :mod:`mavctl.closed_loop`)."""
        command = np.asarray(self.law.step(x, reference, **preview), dtype=float)
        out = command.copy()
        for j, (a, phi, gamma) in self._models.items():
            if abs(command[j] - self._passed[j]) > a.deadband:
                self._passed[j] = command[j]
            s = phi @ self._state[j] + gamma * self._passed[j]
            self._state[j] = s
            y = s[0]
            if a.rate_limit is not None:
                step = a.rate_limit * self._dt
                y = min(max(y, self._out[j] - step), self._out[j] + step)
            out[j] = y
        self._out = out
        return out


def behind_actuators(law: Any) -> bool:
    """True when ``law``, or a law it wraps (its ``law`` attribute, e.g. an OutputFeedback's), is a
    :class:`WithActuators`."""
    while law is not None:
        if isinstance(law, WithActuators):
            return True
        law = vars(law).get("law") if hasattr(law, "__dict__") else None
    return False


def behind_vehicle_actuators(law: Any, plant: Any) -> Any:
    """``law`` behind ``plant``'s vehicle's actuator dynamics (those of ``plant``'s inputs), or ``law``
    itself when the vehicle has none or ``law`` is already behind actuators (an explicit model
    replaces the vehicle's)."""
    dynamics = getattr(plant.vehicle, "actuator_dynamics", None)
    dynamics = None if dynamics is None else dynamics.restricted(tuple(plant.inputs))
    if dynamics is None or behind_actuators(law):
        return law
    return WithActuators(law, dynamics, plant)
