"""Closed-loop test scenarios: named, parametrised, stored in TOML, seeded.

A scenario file holds ``[[scenario]]`` entries (schema in the README, "Scenario
files").  Kinds:

- ``initial``: an initial perturbation of one state (``state``, ``amplitude``);
- ``mode``: an initial perturbation along a natural mode of the design plant
  (``mode`` = the paper's number 1–6; real part of the eigenvector, scaled so the mode's
  attitude angle — or, for the heave mode, w/U — equals ``amplitude``);
- ``position_step``: a step of the position command (``axis`` x, y or z; ``distance``);
- ``heading_step``: a step of the heading command (``amplitude``);
- ``wind_step``: a wind that steps on at ``start_beat`` (``speed``, ``direction``);
- ``gust``: a 1-cosine gust of peak ``speed`` along ``direction`` lasting ``duration_beats``;
- ``turbulence``: continuous turbulence, Dryden-form filters in time (below).

Lengths may be given in m or in wing lengths (``unit = "R"``); speeds in m/s or as a
fraction of the mean flapping speed U = 2ΦnR r̂2 (``unit = "U"``), so a scenario means
the same thing for a fruit fly and a hawkmoth.  Criteria (pass/fail) have defaults and
may be overridden per scenario.

Turbulence at hover.  The spatial Dryden model shapes turbulence by L/V, the time an
eddy of scale L takes to pass at airspeed V; at hover V → 0 and that time scale is
undefined.  The time-domain model here takes the correlation time τ directly (in
wingbeats) and applies Dryden's spectral shapes in time: the along-wind component
through σ·√(2τ)/(1 + τs), the two cross components through σ·√τ·(1 + √3 τs)/(1 + τs)²,
each driven by unit white noise and normalised so its stationary standard deviation is
exactly σ (the stated intensity).  The wind is frozen over each wingbeat (sampled at
the beat's start), which holds while τ spans several beats.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import scipy.linalg

from ._schema import UNITS, Number, Quantity, String, Validator, in_range, nonnegative, positive
from . import _files
from .errors import SpecFileError
from .signals import STATES
from .vehicle import Vehicle

KINDS: tuple[str, ...] = ("initial", "mode", "position_step", "heading_step", "wind_step", "gust", "turbulence")
DEG = math.pi / 180


@dataclass(frozen=True)
class Scaled:
    """A value in SI or relative to the vehicle: ``unit`` "SI", "U" (speeds) or "R" (lengths)."""

    value: float
    unit: str = "SI"

    def si(self, vehicle: Vehicle) -> float:
        if self.unit == "U":
            return self.value * vehicle.mean_flapping_speed
        if self.unit == "R":
            return self.value * vehicle.wing_length
        return self.value


@dataclass(frozen=True)
class Criteria:
    """Pass/fail criteria of a run.

    attitude_limit : float — |φ_b|, |θ_b| must stay below [rad] (default 30°)
    settle_wingbeats : float | None — settled within this many wingbeats of the disturbance
        onset (None: not required, e.g. for turbulence)
    settle_tolerance : float — the normalised error (see :mod:`mavctl.metrics`) counts as
        settled below this [-]
    max_saturation_fraction : float — largest share of beats with any input saturated [-]
    input_excess : float — the commanded input may exceed its limit by at most this share
        of the limit [-] (0: never saturate)
    """

    attitude_limit: float = 30 * DEG
    settle_wingbeats: float | None = 200.0
    settle_tolerance: float = 0.1
    max_saturation_fraction: float = 0.25
    input_excess: float = 1.0


@dataclass(frozen=True)
class Scenario:
    name: str
    kind: str
    beats: int
    description: str = ""
    state: str | None = None
    amplitude: Scaled | None = None   # initial / mode / heading_step
    mode: int | None = None
    axis: str | None = None
    distance: Scaled | None = None
    speed: Scaled | None = None
    direction: tuple[float, float, float] = (1.0, 0.0, 0.0)
    start_beat: int = 10
    duration_beats: float = 20.0
    correlation_beats: float = 20.0
    seed: int = 0
    criteria: Criteria = field(default_factory=Criteria)

    @property
    def onset_beat(self) -> int:
        """When the disturbance begins (0 for initial conditions and commands at start)."""
        return self.start_beat if self.kind in ("wind_step", "gust", "turbulence", "position_step",
                                                "heading_step") else 0

    # -- what the scenario does -----------------------------------------------------------
    def reference(self, vehicle: Vehicle, beat: int) -> np.ndarray:
        """The reference state at a beat (zero but for position/heading commands)."""
        ref = np.zeros(len(STATES))
        if beat >= self.start_beat:
            if self.kind == "position_step":
                ref[STATES.index(self.axis)] = self.distance.si(vehicle)
            elif self.kind == "heading_step":
                ref[STATES.index("psi_b")] = self.amplitude.si(vehicle)
        return ref

    def wind(self, vehicle: Vehicle) -> np.ndarray:
        """World-frame wind velocity at each beat, shape (beats, 3) [m/s]; seeded."""
        out = np.zeros((self.beats, 3))
        if self.kind not in ("wind_step", "gust", "turbulence"):
            return out
        speed = self.speed.si(vehicle)
        d = np.asarray(self.direction, float)
        d = d / np.linalg.norm(d)
        k = np.arange(self.beats)
        if self.kind == "wind_step":
            out[k >= self.start_beat] = speed * d
        elif self.kind == "gust":
            t = (k - self.start_beat) / self.duration_beats
            shape = np.where((t >= 0) & (t <= 1), 0.5 * (1 - np.cos(2 * np.pi * t)), 0.0)
            out = shape[:, None] * speed * d[None, :]
        else:
            series = dryden_turbulence(self.beats, speed, self.correlation_beats, self.seed)
            # along-wind component along `direction`, cross components orthogonal to it
            e1 = d
            helper = np.array([0.0, 0.0, 1.0]) if abs(d[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
            e2 = np.cross(helper, e1)
            e2 /= np.linalg.norm(e2)
            e3 = np.cross(e1, e2)
            out = series[:, :1] * e1 + series[:, 1:2] * e2 + series[:, 2:3] * e3
            out[k < self.start_beat] = 0.0
        return out


def _shaping_filters(tau: float) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """(A, B, C) of the along-wind and cross-wind Dryden shapes with time constant τ [beats]."""
    along = (np.array([[-1 / tau]]), np.array([[1.0]]), np.array([[math.sqrt(2 * tau) / tau]]))
    # √τ (1 + √3 τ s)/(1 + τ s)² in controllable canonical form
    a1, a0 = 2 / tau, 1 / tau**2
    b1, b0 = math.sqrt(tau) * math.sqrt(3) * tau / tau**2, math.sqrt(tau) / tau**2
    cross = (np.array([[0.0, 1.0], [-a0, -a1]]), np.array([[0.0], [1.0]]), np.array([[b0, b1]]))
    return [along, cross, cross]


def dryden_turbulence(beats: int, sigma: float, tau: float, seed: int) -> np.ndarray:
    """Three components of Dryden-form turbulence, one sample per wingbeat, std σ each.

    Exact discretisation (one beat) of each shaping filter driven by continuous unit white
    noise; each is normalised by its stationary standard deviation, so the stated
    intensity σ is the standard deviation of every component.  Starts in the stationary
    distribution.  Seeded: the same seed gives the same series.
    """
    rng = np.random.default_rng(seed)
    out = np.zeros((beats, 3))
    for c, (A, B, C) in enumerate(_shaping_filters(tau)):
        n = A.shape[0]
        Ad = scipy.linalg.expm(A)
        # covariance of the discretised noise over one beat: ∫ e^{As} B Bᵀ e^{Aᵀs} ds (Van Loan)
        M = np.block([[-A, B @ B.T], [np.zeros((n, n)), A.T]])
        E = scipy.linalg.expm(M)
        Qd = E[n:, n:].T @ E[:n, n:]
        Qd = 0.5 * (Qd + Qd.T)
        P = scipy.linalg.solve_continuous_lyapunov(A, -B @ B.T)  # stationary covariance
        std = math.sqrt(float((C @ P @ C.T)[0, 0]))
        Lq = np.linalg.cholesky(Qd + 1e-300 * np.eye(n))
        x = np.linalg.cholesky(P) @ rng.standard_normal(n)
        for k in range(beats):
            out[k, c] = float((C @ x)[0]) / std * sigma
            x = Ad @ x + Lq @ rng.standard_normal(n)
    return out


# -- files -------------------------------------------------------------------------------

_CRITERIA = {
    "attitude_limit": Quantity("angle", required=False, default=30 * DEG, check=positive),
    "settle_wingbeats": Number(required=False, default=200.0, check=positive),
    "settle_tolerance": Number(required=False, default=0.1, check=positive),
    "max_saturation_fraction": Number(required=False, default=0.25, check=in_range(0.0, 1.0)),
    "input_excess": Number(required=False, default=1.0, check=nonnegative),
}

_SCENARIO_KEYS = {
    "name": String(),
    "kind": String(choices=KINDS),
    "description": String(required=False, default=""),
    "beats": Number(integer=True, check=in_range(1, 100000)),
    "state": String(required=False, default=None, choices=STATES),
    "mode": Number(required=False, default=None, integer=True, check=in_range(1, 6)),
    "axis": String(required=False, default=None, choices=("x", "y", "z")),
    "start_beat": Number(required=False, default=10, integer=True, check=in_range(0, 100000)),
    "duration_beats": Number(required=False, default=20.0, check=positive),
    "correlation_beats": Number(required=False, default=20.0, check=positive),
    "seed": Number(required=False, default=0, integer=True, check=in_range(0, 2**63 - 1)),
}

#: keys holding a value with a unit that may be relative to the vehicle, and the units allowed
_SCALED_KEYS = {"amplitude": ("angle", "length", "speed", "angular_rate"), "distance": ("length",),
                "speed": ("speed",)}
_RELATIVE = {"length": "R", "speed": "U"}


def _parse_scaled(v: Validator, raw: Any, name: str, kinds: tuple[str, ...]) -> Scaled:
    allowed: dict[str, tuple[float, str]] = {}
    for kind in kinds:
        for unit, factor in UNITS[kind].items():
            allowed[unit] = (factor, "SI")
        if kind in _RELATIVE:
            allowed[_RELATIVE[kind]] = (1.0, _RELATIVE[kind])
    if "angle" in kinds or "angular_rate" in kinds:
        allowed["-"] = (1.0, "SI")
    if not isinstance(raw, dict) or set(raw) != {"value", "unit"}:
        v.fail(name, f"expected {{ value = <number>, unit = \"<unit>\" }} with unit one of {', '.join(allowed)}; "
                     f"got {raw!r}")
    value, unit = raw["value"], raw["unit"]
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
        v.fail(name, f"value: expected a finite number, got {value!r}")
    if unit not in allowed:
        v.fail(name, f"unit {unit!r} is not allowed here (allowed: {', '.join(allowed)})")
    factor, rel = allowed[unit]
    return Scaled(float(value) * factor, rel)


_EXTRA_KEYS = ("amplitude", "distance", "speed", "direction", "criteria")


def _table_with_extras(v: Validator, raw: dict, where: str) -> dict:
    """The scenario's plain keys; an unknown key's message lists every key a scenario may have."""
    unknown = sorted(set(raw) - set(_SCENARIO_KEYS))
    if unknown:
        v.fail(f"{where}.{unknown[0]}",
               f"unknown key in {where} (allowed: {', '.join([*_SCENARIO_KEYS, *_EXTRA_KEYS])})")
    return v.table(raw, _SCENARIO_KEYS, where)


def parse_scenarios(data: dict, path: str | Path = "<scenarios>") -> list[Scenario]:
    """Validate a parsed scenario file into a list of :class:`Scenario`."""
    v = Validator(path, SpecFileError)
    if not isinstance(data, dict) or set(data) - {"scenario", "schema", "criteria"}:
        extra = sorted(set(data) - {"scenario", "schema", "criteria"}) if isinstance(data, dict) else ["?"]
        v.fail(extra[0] if extra else "file", "unknown key at top level (allowed: schema, criteria, scenario)")
    defaults = v.table(data.get("criteria", {}), _CRITERIA, "criteria")
    entries = data.get("scenario")
    if not isinstance(entries, list) or not entries:
        v.fail("scenario", "expected at least one [[scenario]] table")
    out: list[Scenario] = []
    names: set[str] = set()
    for i, raw in enumerate(entries):
        where = f"scenario[{i}]"
        if not isinstance(raw, dict):
            v.fail(where, f"expected a table, got {raw!r}")
        raw = dict(raw)
        scaled = {k: raw.pop(k) for k in list(raw) if k in _SCALED_KEYS}
        direction = raw.pop("direction", None)
        crit_raw = raw.pop("criteria", {})
        d = _table_with_extras(v, raw, where)
        where = f"scenario '{d['name']}'"
        if d["name"] in names:
            v.fail(where, "name used twice")
        names.add(d["name"])
        crit = v.table(crit_raw, {k: replace(s, default=defaults[k]) for k, s in _CRITERIA.items()},
                       f"{where}.criteria")
        vals = {k: _parse_scaled(v, val, f"{where}.{k}", _SCALED_KEYS[k]) for k, val in scaled.items()}
        if direction is not None:
            if (not isinstance(direction, list) or len(direction) != 3
                    or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in direction)
                    or not all(math.isfinite(x) for x in direction) or math.hypot(*direction) == 0):
                v.fail(f"{where}.direction", f"expected three finite numbers, not all zero (world x, y, z); got {direction!r}")
            direction = tuple(float(x) for x in direction)
        kind = d["kind"]
        need = {"initial": ("state", "amplitude"), "mode": ("mode", "amplitude"),
                "position_step": ("axis", "distance"), "heading_step": ("amplitude",),
                "wind_step": ("speed",), "gust": ("speed",), "turbulence": ("speed",)}[kind]
        for key in need:
            if d.get(key) is None and key not in vals:
                v.fail(f"{where}.{key}", f"missing: a '{kind}' scenario needs {', '.join(need)}")
        if kind not in ("initial", "mode") and d["start_beat"] >= d["beats"]:
            v.fail(f"{where}.start_beat", f"{d['start_beat']} is not before the end of the run ({d['beats']} beats)")
        settle = crit["settle_wingbeats"] if kind != "turbulence" or "settle_wingbeats" in crit_raw else None
        criteria = Criteria(attitude_limit=crit["attitude_limit"], settle_wingbeats=settle,
                            settle_tolerance=crit["settle_tolerance"],
                            max_saturation_fraction=crit["max_saturation_fraction"],
                            input_excess=crit["input_excess"])
        out.append(Scenario(name=d["name"], kind=kind, beats=d["beats"], description=d["description"],
                            state=d["state"], amplitude=vals.get("amplitude"), mode=d["mode"], axis=d["axis"],
                            distance=vals.get("distance"), speed=vals.get("speed"),
                            direction=direction or (1.0, 0.0, 0.0), start_beat=d["start_beat"],
                            duration_beats=d["duration_beats"], correlation_beats=d["correlation_beats"],
                            seed=d["seed"], criteria=criteria))
    return out


DEFAULT_SCENARIOS = "default_scenarios.toml"


def load_scenarios(path: str | Path | None = None) -> list[Scenario]:
    """Scenarios from a file, or the defaults shipped in the package."""
    if path is None:
        text = resources.files("mavctl.data").joinpath(DEFAULT_SCENARIOS)
        with resources.as_file(text) as p:
            return parse_scenarios(_files.read_toml(Path(p), SpecFileError), "<default scenarios>")
    p = Path(path)
    if not p.is_file():
        raise SpecFileError(f"{p}: no such file")
    return parse_scenarios(_files.read_toml(p, SpecFileError), p)
