"""The closed-loop scenario kinds: one small class each, on a common base.

A scenario owns what it does to a run — its initial state, its reference (command)
signal, its wind signal — and the parts of the metrics that depend on it (the settling
reference, the position deviation, the overshoot).  :class:`Scenario` itself is the
undisturbed hover.  Kinds (the ``kind`` key of a scenario file):

- :class:`InitialScenario` ``initial``: an initial perturbation of one state;
- :class:`ModeScenario` ``mode``: an initial perturbation along a natural mode of the
  design plant (the paper's number 1–6; real part of the eigenvector, scaled so the
  mode's attitude angle — or, for the heave mode, w/U — equals ``amplitude``);
- :class:`PositionStepScenario` ``position_step``: a step of the position command;
- :class:`HeadingStepScenario` ``heading_step``: a step of the heading command;
- :class:`WindStepScenario` ``wind_step``: a wind that steps on at ``start_beat``;
- :class:`GustScenario` ``gust``: a 1-cosine gust of peak ``speed`` along ``direction``;
- :class:`TurbulenceScenario` ``turbulence``: Dryden-form turbulence (:mod:`mavctl.turbulence`),
  frozen over each wingbeat (sampled at the beat's start), which holds while τ spans
  several beats.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from ._schema import Validator, shown
from .errors import ArgumentError
from .linear import submatrix
from .modes import modal_analysis
from .scales import DEG, state_scales
from .signals import STATES, STATE_INDEX
from .turbulence import dryden_turbulence
from .vehicle import Vehicle

if TYPE_CHECKING:  # annotations only: loading a scenario file should not import the plant (CasADi, python-control)
    from .plant import Plant

_POSITION = [STATE_INDEX["x"], STATE_INDEX["y"], STATE_INDEX["z"]]


def position_error(x: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """(K,) distance of the position in states ``x`` (K, 12) from that of ``reference`` [m]."""
    return np.linalg.norm(x[:, _POSITION] - reference[:, _POSITION], axis=1)


def value_and_unit(v: Validator, raw: Any, name: str, allowed: dict[str, Any], what: str) -> tuple[int | float, str]:
    """(value as written, unit) of a scenario file's ``{ value, unit }``: a finite number and a unit
    in ``allowed`` (``what`` names the kind of quantity in the message), else one line."""
    if not isinstance(raw, dict) or set(raw) != {"value", "unit"}:
        v.fail(name, f"expected {{ value = <number>, unit = \"<unit>\" }} with unit one of {', '.join(allowed)}; "
                     f"got {shown(raw)}")
    value, unit = raw["value"], raw["unit"]
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
        v.fail(name, f"value: expected a finite number, got {shown(value)}")
    if unit not in allowed:
        v.fail(name, f"unit {shown(unit)} is not allowed here: {what} (allowed: {', '.join(allowed)})")
    return value, unit


@dataclass(frozen=True)
class Scaled:
    """A value in SI or relative to the vehicle: ``unit`` "SI", "U" (speeds) or "R" (lengths)."""

    value: float
    unit: str = "SI"

    def si(self, vehicle: Vehicle) -> float:
        """The value in SI units (× U [m/s] or × R [m] if relative)."""
        if self.unit == "U":
            return self.value * vehicle.mean_flapping_speed
        if self.unit == "R":
            return self.value * vehicle.wing_length
        return self.value


@dataclass(frozen=True)
class Criteria:
    """Pass/fail criteria of a run; the field names are the keys of a scenario file's
    ``[criteria]`` tables.  None: not checked.  A criterion a scenario kind has no value
    for (the overshoot of a gust) is not checked for that kind.

    attitude_limit : float — |φ_b|, |θ_b| must stay below [rad] (default 30°)
    overshoot_limit : float | None — position and heading steps: overshoot beyond the command
        ÷ the step [-] (0.2 = 20%)
    settle_wingbeats : float | None — settled within this many wingbeats of the disturbance
        onset (None: not required, e.g. for turbulence)
    settle_seconds : float | None — settled within this many seconds of the onset [s]
    settle_tolerance : float — the normalised error (see :mod:`mavctl.metrics`) counts as
        settled below this [-]
    max_final_error : float | None — normalised error at the end of the run [-]
    max_final_position_error : float | None — distance from the commanded position at the end [R]
    max_peak_input : float | None — largest applied input ÷ its limit, worst input [-]
    max_rms_input : float | None — RMS applied input ÷ its limit, worst input [-]
    max_input_rate : float | None — largest change of an applied input in one wingbeat ÷ its
        rate limit per wingbeat (÷ its half range if the vehicle gives no rate limit) [-]
    max_saturation_fraction : float — largest share of beats with any input saturated [-]
    input_excess : float — the commanded input may exceed its limit by at most this share
        of the limit [-] (0: never saturate)
    max_fallback_share : float — largest share of the controller's samples in which an MPC or
        NMPC fell back from its solver's answer (:attr:`mavctl.closed_loop.Run.fallbacks`) [-]
    max_rms_tracking_error : float | None — trajectories: RMS of ‖p − p_ref‖ over the scored window [R]
    max_peak_tracking_error : float | None — trajectories: largest ‖p − p_ref‖ over the scored window [R]
    """

    attitude_limit: float = 30 * DEG
    overshoot_limit: float | None = 0.25
    settle_wingbeats: float | None = 100.0
    settle_seconds: float | None = None
    settle_tolerance: float = 0.1
    max_final_error: float | None = 0.1
    max_final_position_error: float | None = 0.1
    max_peak_input: float | None = 1.0
    max_rms_input: float | None = 0.5
    max_input_rate: float | None = 1.0
    max_saturation_fraction: float = 0.1
    input_excess: float = 1.0
    max_fallback_share: float = 0.05
    max_rms_tracking_error: float | None = 0.5
    max_peak_tracking_error: float | None = 0.75

    def checked(self) -> dict[str, float]:
        """The limits of the criteria that are checked (not None), by key, in :data:`CRITERIA_UNITS`."""
        return {k: v for k, v in vars(self).items() if v is not None and k != "settle_tolerance"}


#: the unit of each :class:`Criteria` field ("-": a fraction of the step, limit, rate limit or beats)
CRITERIA_UNITS: dict[str, str] = {
    "attitude_limit": "rad", "overshoot_limit": "-", "settle_wingbeats": "wingbeats", "settle_seconds": "s",
    "settle_tolerance": "-", "max_final_error": "-", "max_final_position_error": "R", "max_peak_input": "-",
    "max_rms_input": "-", "max_input_rate": "-", "max_saturation_fraction": "-", "input_excess": "-",
    "max_fallback_share": "-", "max_rms_tracking_error": "R", "max_peak_tracking_error": "R"}


#: the criteria that need the run to settle: not checked for a kind that does not settle by
#: default (turbulence) unless its scenario's own ``criteria`` table gives them
SETTLING_CRITERIA = ("settle_wingbeats", "settle_seconds", "max_final_error", "max_final_position_error")


@dataclass(frozen=True, kw_only=True)
class Scenario:
    """The undisturbed hover for ``beats`` wingbeats; the base of every scenario kind.

    name : str; beats : int — run length [wingbeats]; description : str; criteria : Criteria
    """

    #: the ``kind`` of a scenario file
    kind: ClassVar[str] = "hover"
    #: keys a file entry of this kind must give, and keys it may give (else the defaults)
    needs: ClassVar[tuple[str, ...]] = ()
    takes: ClassVar[tuple[str, ...]] = ()
    #: whether settling is a criterion unless the file says otherwise
    settles_by_default: ClassVar[bool] = True

    name: str
    beats: int
    description: str = ""
    criteria: Criteria = field(default_factory=Criteria)

    @classmethod
    def from_table(cls, common: dict[str, Any], values: dict[str, Any]) -> "Scenario":
        """Build from a validated file entry: ``common`` (name, beats, description, criteria)
        and ``values``, every validated key, of which the kind takes its ``needs`` and ``takes``."""
        return cls(**common, **{k: values[k] for k in (*cls.needs, *cls.takes) if values.get(k) is not None})

    @property
    def onset_beat(self) -> int:
        """When the disturbance begins (0 for initial conditions) [wingbeats]."""
        return 0

    # -- what the scenario does -----------------------------------------------------------
    def initial_state(self, plant: Plant) -> np.ndarray:
        """(12,) the initial state perturbation (SI)."""
        return np.zeros(len(STATES))

    def reference(self, vehicle: Vehicle, beat: int) -> np.ndarray:
        """(12,) the reference state at a beat (zero but for position/heading commands)."""
        return np.zeros(len(STATES))

    def wind(self, vehicle: Vehicle) -> np.ndarray:
        """(beats, 3) world-frame wind velocity at each beat [m/s]; seeded."""
        return np.zeros((self.beats, 3))

    # -- its part of the metrics ----------------------------------------------------------
    def settle_reference(self, reference: np.ndarray, x_mean: np.ndarray) -> np.ndarray:
        """(K, 12) what the wingbeat-averaged state ``x_mean`` (K, 12) settles to, given the
        beat-mean ``reference`` (K, 12)."""
        return reference

    def position_deviation(self, x: np.ndarray, reference: np.ndarray) -> np.ndarray:
        """(K+1,) the deviation from the commanded position that the peak-deviation metric
        counts, at each beat start [m]: the distance."""
        return position_error(x, reference)

    def overshoot(self, x_mean: np.ndarray, reference: np.ndarray) -> float | None:
        """Overshoot beyond a command ÷ the command [-]; None where there is no command."""
        return None


@dataclass(frozen=True, kw_only=True)
class InitialScenario(Scenario):
    """An initial perturbation of one state.  state : name in STATES; amplitude : Scaled (SI of that state)."""

    kind: ClassVar[str] = "initial"
    needs: ClassVar[tuple[str, ...]] = ("state", "amplitude")

    state: str
    amplitude: Scaled

    def initial_state(self, plant: Plant) -> np.ndarray:
        x0 = np.zeros(len(STATES))
        x0[STATE_INDEX[self.state]] = self.amplitude.si(plant.vehicle)
        return x0


def mode_perturbation(plant: Plant, number: int, amplitude: float) -> np.ndarray:
    """Real part of mode ``number``'s eigenvector of the design plant's A, with its attitude
    angle (θ_b for 1–2, φ_b for 4–6) [rad] — or w/U [-] for the heave mode 3 — equal to
    ``amplitude``."""
    sub = "longitudinal" if number <= 3 else "lateral"
    for m in modal_analysis(submatrix(plant.A, sub), sub, plant.vehicle):
        if m.number == number:
            break
    else:
        raise ArgumentError(f"{plant.vehicle.name}: the design plant has no mode numbered {number}")
    x0 = np.zeros(len(STATES))
    scale = state_scales(plant.vehicle, plant.flap_frequency)
    for s, z in m.eigenvector.items():
        x0[STATE_INDEX[s]] = z.real * scale[STATE_INDEX[s]]
    key = "w" if number == 3 else ("theta_b" if number <= 3 else "phi_b")
    ref = x0[STATE_INDEX[key]] / (scale[STATE_INDEX["w"]] if key == "w" else 1.0)
    return x0 * (amplitude / ref) if ref != 0 else x0


@dataclass(frozen=True, kw_only=True)
class ModeScenario(Scenario):
    """An initial perturbation along natural mode ``mode`` (1–6) of the design plant;
    amplitude : Scaled — its attitude angle [rad] (w/U [-] for mode 3)."""

    kind: ClassVar[str] = "mode"
    needs: ClassVar[tuple[str, ...]] = ("mode", "amplitude")

    mode: int
    amplitude: Scaled

    def initial_state(self, plant: Plant) -> np.ndarray:
        return mode_perturbation(plant, self.mode, self.amplitude.si(plant.vehicle))


@dataclass(frozen=True, kw_only=True)
class _Disturbance(Scenario):
    """A disturbance or command that begins at ``start_beat`` [wingbeats]."""

    start_beat: int = 10

    @property
    def onset_beat(self) -> int:
        return self.start_beat


@dataclass(frozen=True, kw_only=True)
class _Command(_Disturbance):
    """A step of one reference state at ``start_beat``."""

    @property
    def tracked(self) -> str:
        """The commanded state (a name in STATES)."""
        raise NotImplementedError

    def command(self, vehicle: Vehicle) -> float:
        """The commanded value of :attr:`tracked` from ``start_beat`` on [SI]."""
        raise NotImplementedError

    def reference(self, vehicle: Vehicle, beat: int) -> np.ndarray:
        ref = np.zeros(len(STATES))
        if beat >= self.start_beat:
            ref[STATE_INDEX[self.tracked]] = self.command(vehicle)
        return ref

    def overshoot(self, x_mean: np.ndarray, reference: np.ndarray) -> float | None:
        idx = STATE_INDEX[self.tracked]
        target = reference[-1, idx]
        traj = x_mean[self.onset_beat:, idx]
        traj = traj[np.isfinite(traj)]
        return float(max(0.0, np.max(np.sign(target) * (traj - target))) / abs(target)) if len(traj) else None


@dataclass(frozen=True, kw_only=True)
class PositionStepScenario(_Command):
    """A step of the position command: axis "x", "y" or "z"; distance : Scaled [m]."""

    kind: ClassVar[str] = "position_step"
    needs: ClassVar[tuple[str, ...]] = ("axis", "distance")
    takes: ClassVar[tuple[str, ...]] = ("start_beat",)

    axis: str
    distance: Scaled

    @property
    def tracked(self) -> str:
        return self.axis

    def command(self, vehicle: Vehicle) -> float:
        return self.distance.si(vehicle)

    def position_deviation(self, x: np.ndarray, reference: np.ndarray) -> np.ndarray:
        """(K+1,) |error| along the step's axis only [m]."""
        i = STATE_INDEX[self.axis]
        return np.abs(x[:, i] - reference[:, i])


@dataclass(frozen=True, kw_only=True)
class HeadingStepScenario(_Command):
    """A step of the heading command; amplitude : Scaled [rad]."""

    kind: ClassVar[str] = "heading_step"
    needs: ClassVar[tuple[str, ...]] = ("amplitude",)
    takes: ClassVar[tuple[str, ...]] = ("start_beat",)

    amplitude: Scaled

    @property
    def tracked(self) -> str:
        return "psi_b"

    def command(self, vehicle: Vehicle) -> float:
        return self.amplitude.si(vehicle)


@dataclass(frozen=True, kw_only=True)
class _Wind(_Disturbance):
    """A wind of speed ``speed`` (Scaled [m/s]) along the world ``direction`` (normalised here)."""

    speed: Scaled
    direction: tuple[float, float, float] = (1.0, 0.0, 0.0)

    def _unit_direction(self) -> np.ndarray:
        d = np.asarray(self.direction, float)
        return d / np.linalg.norm(d)


@dataclass(frozen=True, kw_only=True)
class WindStepScenario(_Wind):
    """A steady wind from ``start_beat`` on.  The vehicle holds position at a new
    equilibrium, tilted into the wind: settling means reaching it (see :meth:`settle_reference`)."""

    kind: ClassVar[str] = "wind_step"
    needs: ClassVar[tuple[str, ...]] = ("speed",)
    takes: ClassVar[tuple[str, ...]] = ("direction", "start_beat")

    def wind(self, vehicle: Vehicle) -> np.ndarray:
        out = np.zeros((self.beats, 3))
        out[np.arange(self.beats) >= self.start_beat] = self.speed.si(vehicle) * self._unit_direction()
        return out

    def settle_reference(self, reference: np.ndarray, x_mean: np.ndarray) -> np.ndarray:
        """The reference of every state but the position is the run's final wingbeat-averaged state."""
        if not np.isfinite(x_mean[-1]).all():
            return reference
        ref = reference.copy()
        for i, s in enumerate(STATES):
            if s not in ("x", "y", "z"):
                ref[:, i] = x_mean[-1, i]
        return ref


@dataclass(frozen=True, kw_only=True)
class GustScenario(_Wind):
    """A 1-cosine gust of peak ``speed`` from ``start_beat``, lasting ``duration_beats`` [wingbeats]."""

    kind: ClassVar[str] = "gust"
    needs: ClassVar[tuple[str, ...]] = ("speed",)
    takes: ClassVar[tuple[str, ...]] = ("direction", "start_beat", "duration_beats")

    duration_beats: float = 20.0

    def wind(self, vehicle: Vehicle) -> np.ndarray:
        t = (np.arange(self.beats) - self.start_beat) / self.duration_beats
        shape = np.where((t >= 0) & (t <= 1), 0.5 * (1 - np.cos(2 * np.pi * t)), 0.0)
        return shape[:, None] * self.speed.si(vehicle) * self._unit_direction()[None, :]


@dataclass(frozen=True, kw_only=True)
class TurbulenceScenario(_Wind):
    """Dryden-form turbulence of intensity ``speed`` (the std of each component) and
    correlation time ``correlation_beats`` [wingbeats] from ``start_beat``; seeded by ``seed``.
    The along-wind component lies along ``direction``, the cross components orthogonal to it."""

    kind: ClassVar[str] = "turbulence"
    needs: ClassVar[tuple[str, ...]] = ("speed",)
    takes: ClassVar[tuple[str, ...]] = ("direction", "start_beat", "correlation_beats", "seed")
    settles_by_default: ClassVar[bool] = False

    correlation_beats: float = 20.0
    seed: int = 0

    def wind(self, vehicle: Vehicle) -> np.ndarray:
        series = dryden_turbulence(self.beats, self.speed.si(vehicle), self.correlation_beats, self.seed)
        e1 = self._unit_direction()
        helper = np.array([0.0, 0.0, 1.0]) if abs(e1[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
        e2 = np.cross(helper, e1)
        e2 /= np.linalg.norm(e2)
        e3 = np.cross(e1, e2)
        out = series[:, :1] * e1 + series[:, 1:2] * e2 + series[:, 2:3] * e3
        out[np.arange(self.beats) < self.start_beat] = 0.0
        return out


#: the scenario classes by file ``kind``, in the order the file schema lists them
SCENARIO_KINDS: dict[str, type[Scenario]] = {c.kind: c for c in (
    InitialScenario, ModeScenario, PositionStepScenario, HeadingStepScenario, WindStepScenario, GustScenario,
    TurbulenceScenario)}
KINDS: tuple[str, ...] = tuple(SCENARIO_KINDS)
