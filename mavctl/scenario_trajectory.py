"""The ``trajectory`` scenario kind: a reference path sampled once per wingbeat.

A trajectory scenario's ``[scenario.trajectory]`` table gives one path (README,
"Trajectories"):

- ``path = "circle"``: ``radius`` (length), ``period`` (time), ``plane`` "xy" or "xz";
  p(τ) = r (sin ωτ, 1 − cos ωτ) in that plane, so it starts at the hover point, moving along +x;
- ``path = "figure_eight"``: ``size`` (length), ``period`` (time); a Gerono-type eight in xy,
  p(τ) = a (sin ωτ, ½ sin 2ωτ, 0) with a = size: x spans ±a, y ±a/2, from the hover point;
- ``path = "transfer"``: ``to`` (and ``from``, default the origin) [x, y, z] in ``length_unit``,
  ``duration`` (time): a hover-to-hover minimum-jerk move (s = 10σ³ − 15σ⁴ + 6σ⁵ of σ = τ/T,
  zero velocity and acceleration at both ends);
- ``path = "waypoints"``: ``points`` = [[t, x, y, z], …] or [[t, x, y, z, heading], …] with
  ``time_unit`` ("beats" or "s"), ``length_unit`` ("R" or "m") and headings in deg;
  ``interpolation`` "min_jerk" (default: a rest-to-rest minimum-jerk segment between each two
  waypoints — the vehicle passes each waypoint at rest, the path is C² with continuous
  velocity and acceleration) or "linear" (piecewise linear, constant speed on a segment).

τ is the time since ``start_beat`` (the reference is the start point before it); every
path holds its last point after its end (a circle and an eight run on).  Times are in
wingbeats (``{ value, unit = "beats" }``) or seconds (converted with the vehicle file's n),
lengths in wing lengths R or metres.  The reference (12 states, conventions §5) holds the
position (world), the velocity feed-forward as the path's derivative (body velocities u, v, w
of the reference heading: Rz(−ψ_ref) ṗ) and the heading ψ_b; the other states are zero.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from ._schema import UNITS, String, Validator, positive
from .errors import ArgumentError
from .scenario_kinds import _Disturbance, value_and_unit
from .scales import DEG
from .signals import STATE_INDEX, STATES
from .vehicle import Vehicle

if TYPE_CHECKING:
    from .plant import Plant

__all__ = ["PATHS", "TRACKING_CRITERIA", "Circle", "FigureEight", "Length", "Time", "TrajectoryPath", "TrajectoryScenario",
           "Waypoints", "check_reach", "min_jerk", "parse_trajectory"]

_POS = [STATE_INDEX[s] for s in ("x", "y", "z")]
_VEL = [STATE_INDEX[s] for s in ("u", "v", "w")]
_PSI = STATE_INDEX["psi_b"]

#: the criteria (:class:`~mavctl.scenario_kinds.Criteria` keys) only a trajectory scenario is held to
TRACKING_CRITERIA = ("max_rms_tracking_error", "max_peak_tracking_error")

#: the largest distance of a path point from the origin [R], and the largest speed a path may ask
#: for [R per wingbeat] (about 0.2 U for these vehicles, U ≈ 2.3 R per beat): beyond it is out of reach
MAX_DISTANCE_R = 1e4
MAX_SPEED_R_PER_BEAT = 0.5


@dataclass(frozen=True)
class Length:
    """A length in metres (``unit`` "SI") or wing lengths (``unit`` "R")."""

    value: float
    unit: str = "R"

    def si(self, vehicle: Vehicle) -> float:
        return self.value * (vehicle.wing_length if self.unit == "R" else 1.0)

    def in_r(self, vehicle: Vehicle) -> float:
        return self.si(vehicle) / vehicle.wing_length


@dataclass(frozen=True)
class Time:
    """A duration in wingbeats (``unit`` "beats") or seconds (``unit`` "SI")."""

    value: float
    unit: str = "beats"

    def beats(self, vehicle: Vehicle) -> float:
        return self.value if self.unit == "beats" else self.value * vehicle.flap_frequency


@dataclass(frozen=True)
class TrajectoryPath:
    """A path: :meth:`sample` gives position [R], velocity [R/beat] and heading [rad] at τ [beats]."""

    name: ClassVar[str] = ""

    def sample(self, vehicle: Vehicle, tau: float) -> tuple[np.ndarray, np.ndarray, float]:
        """(position (3,) [R], velocity (3,) [R per wingbeat], heading [rad]) at τ ≥ 0 beats after the start."""
        raise NotImplementedError

    def peak_speed(self, vehicle: Vehicle) -> float:
        """The largest speed along the path [R per wingbeat]."""
        raise NotImplementedError

    def start(self, vehicle: Vehicle) -> np.ndarray:
        """(3,) the start point [R]."""
        return self.sample(vehicle, 0.0)[0]

    @property
    def relative(self) -> bool:
        """Whether every length is in R and every time in beats (the path is the same for every vehicle)."""
        raise NotImplementedError


@dataclass(frozen=True)
class Circle(TrajectoryPath):
    """radius : Length; period : Time; plane : "xy" or "xz"."""

    name: ClassVar[str] = "circle"
    radius: Length
    period: Time
    plane: str = "xy"

    def sample(self, vehicle, tau):
        r, w = self.radius.in_r(vehicle), 2 * math.pi / self.period.beats(vehicle)
        a, b = r * math.sin(w * tau), r * (1 - math.cos(w * tau))
        da, db = r * w * math.cos(w * tau), r * w * math.sin(w * tau)
        j = 1 if self.plane == "xy" else 2
        p, v = np.zeros(3), np.zeros(3)
        p[0], p[j], v[0], v[j] = a, b, da, db
        return p, v, 0.0

    def peak_speed(self, vehicle):
        return abs(self.radius.in_r(vehicle)) * 2 * math.pi / self.period.beats(vehicle)

    @property
    def relative(self):
        return self.radius.unit == "R" and self.period.unit == "beats"


@dataclass(frozen=True)
class FigureEight(TrajectoryPath):
    """size : Length — a (x spans ±a, y ±a/2); period : Time."""

    name: ClassVar[str] = "figure_eight"
    size: Length
    period: Time

    def sample(self, vehicle, tau):
        a, w = self.size.in_r(vehicle), 2 * math.pi / self.period.beats(vehicle)
        p = np.array([a * math.sin(w * tau), 0.5 * a * math.sin(2 * w * tau), 0.0])
        v = np.array([a * w * math.cos(w * tau), a * w * math.cos(2 * w * tau), 0.0])
        return p, v, 0.0

    def peak_speed(self, vehicle):
        return abs(self.size.in_r(vehicle)) * 2 * math.pi / self.period.beats(vehicle) * math.sqrt(2)

    @property
    def relative(self):
        return self.size.unit == "R" and self.period.unit == "beats"


def min_jerk(sigma: float) -> tuple[float, float]:
    """(s, ds/dσ) of the rest-to-rest minimum-jerk profile s = 10σ³ − 15σ⁴ + 6σ⁵, σ clipped to [0, 1]."""
    s = min(max(sigma, 0.0), 1.0)
    return 10 * s**3 - 15 * s**4 + 6 * s**5, (30 * s**2 - 60 * s**3 + 30 * s**4) if 0.0 < sigma < 1.0 else 0.0


@dataclass(frozen=True)
class Waypoints(TrajectoryPath):
    """times : (n,) Times; points : (n, 3) Lengths; headings : (n,) [rad]; interpolation "min_jerk" | "linear".

    A transfer is two waypoints, from A at 0 to B at the duration, interpolated by minimum jerk."""

    name: ClassVar[str] = "waypoints"
    times: tuple[Time, ...]
    points: tuple[tuple[Length, Length, Length], ...]
    headings: tuple[float, ...]
    interpolation: str = "min_jerk"

    def _table(self, vehicle):
        t = np.array([x.beats(vehicle) for x in self.times])
        p = np.array([[c.in_r(vehicle) for c in row] for row in self.points])
        return t, p, np.array(self.headings)

    def sample(self, vehicle, tau):
        t, p, h = self._table(vehicle)
        if tau <= t[0]:
            return p[0].copy(), np.zeros(3), float(h[0])
        if tau >= t[-1]:
            return p[-1].copy(), np.zeros(3), float(h[-1])
        i = int(np.searchsorted(t, tau, side="right")) - 1
        T = t[i + 1] - t[i]
        sigma = (tau - t[i]) / T
        s, ds = (sigma, 1.0) if self.interpolation == "linear" else min_jerk(sigma)
        return p[i] + s * (p[i + 1] - p[i]), ds / T * (p[i + 1] - p[i]), float(h[i] + s * (h[i + 1] - h[i]))

    def peak_speed(self, vehicle):
        t, p, _ = self._table(vehicle)
        factor = 1.0 if self.interpolation == "linear" else 1.875     # peak of ds/dσ of the min-jerk profile
        return float(np.max(np.linalg.norm(np.diff(p, axis=0), axis=1) / np.diff(t) * factor))

    @property
    def relative(self):
        return all(t.unit == "beats" for t in self.times) and all(c.unit == "R" for p in self.points for c in p)


#: the path classes by ``path`` name (a transfer is built as two waypoints)
PATHS: tuple[str, ...] = ("circle", "figure_eight", "transfer", "waypoints")


@dataclass(frozen=True, kw_only=True)
class TrajectoryScenario(_Disturbance):
    """Follow ``path`` (a :class:`TrajectoryPath`) from ``start_beat`` on; tracking metrics
    (:mod:`mavctl.metrics`) are scored from ``score_from_beat`` (default: ``start_beat``) to the end."""

    kind: ClassVar[str] = "trajectory"
    needs: ClassVar[tuple[str, ...]] = ("path",)
    takes: ClassVar[tuple[str, ...]] = ("start_beat", "score_from_beat")
    settles_by_default: ClassVar[bool] = False

    path: TrajectoryPath
    score_from_beat: int | None = None

    @property
    def scored_from(self) -> int:
        """The first beat of the tracking metrics' window."""
        return self.start_beat if self.score_from_beat is None else self.score_from_beat

    def initial_state(self, plant: Plant) -> np.ndarray:
        """Hover at the path's start point (ArgumentError if the path is out of reach for the vehicle)."""
        problem = check_reach(self, plant.vehicle)
        if problem:
            raise ArgumentError(problem)
        x0 = np.zeros(len(STATES))
        x0[_POS] = self.path.start(plant.vehicle) * plant.vehicle.wing_length
        return x0

    def reference(self, vehicle: Vehicle, beat: int) -> np.ndarray:
        p, v, psi = self.path.sample(vehicle, max(0.0, float(beat - self.start_beat)))
        if beat < self.start_beat:
            v = np.zeros(3)
        R, n = vehicle.wing_length, vehicle.flap_frequency
        ref = np.zeros(len(STATES))
        ref[_POS] = p * R
        c, s = math.cos(psi), math.sin(psi)
        vw = v * R * n
        ref[_VEL] = (c * vw[0] + s * vw[1], -s * vw[0] + c * vw[1], vw[2])     # Rz(−ψ) ṗ: body axes
        ref[_PSI] = psi
        return ref

    def tracking_window(self) -> slice:
        """The beat starts the tracking metrics score (of the (K+1,) beat-start arrays)."""
        return slice(self.scored_from, None)


# -- the [scenario.trajectory] table ---------------------------------------------------

_TIME_UNITS = {"beats": (1.0, "beats"), **{u: (f, "SI") for u, f in UNITS["time"].items()}}
_LENGTH_UNITS = {"R": (1.0, "R"), **{u: (f, "SI") for u, f in UNITS["length"].items()}}

_KEYS: dict[str, tuple[str, ...]] = {
    "circle": ("radius", "period", "plane"), "figure_eight": ("size", "period"),
    "transfer": ("to", "from", "duration", "length_unit"),
    "waypoints": ("points", "time_unit", "length_unit", "interpolation")}


def _scalar(v: Validator, raw: Any, name: str, units: dict[str, tuple[float, str]], what: str) -> tuple[float, str]:
    """A positive ``{ value, unit }`` of the given units: (value in the unit's base, "R"/"beats"/"SI")."""
    value, unit = value_and_unit(v, raw, name, units, what)
    if problem := positive(float(value)):
        v.fail(name, f"{value:g} {unit} {problem}: {what} must be positive")
    factor, base = units[unit]
    return float(value) * factor, base


def _unit(v: Validator, d: dict, key: str, units: dict, default: str, where: str) -> str:
    u = d.get(key, default)
    if u not in units:
        v.fail(f"{where}.{key}", f"{u!r} is not allowed (allowed: {', '.join(units)})")
    return u


def _point(v: Validator, raw: Any, name: str, unit: str, size: int | tuple[int, ...]) -> tuple[float, ...]:
    sizes = (size,) if isinstance(size, int) else size
    if (not isinstance(raw, list) or len(raw) not in sizes
            or not all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in raw)):
        v.fail(name, f"expected {' or '.join(map(str, sizes))} finite numbers, got {raw!r}")
    return tuple(float(x) for x in raw)


def parse_trajectory(v: Validator, raw: Any, where: str) -> TrajectoryPath:
    """The validated ``[scenario.trajectory]`` table ``raw`` of the scenario at ``where``: one
    one-line error (file, key, value, what was expected) for a bad table."""
    if not isinstance(raw, dict):
        v.fail(where, f"expected a [trajectory] table with path = one of {', '.join(PATHS)}; got {raw!r}")
    name = v.value(raw.get("path"), String(choices=PATHS), f"{where}.path", {}) if "path" in raw else None
    if name is None:
        v.fail(f"{where}.path", f"missing: a trajectory needs path = one of {', '.join(PATHS)}")
    allowed = ("path", *_KEYS[name])
    unknown = sorted(set(raw) - set(allowed))
    if unknown:
        v.fail(f"{where}.{unknown[0]}", f"unknown key for path {name!r} (allowed: {', '.join(allowed)})")
    for key in {"circle": ("radius", "period"), "figure_eight": ("size", "period"), "transfer": ("to", "duration"),
                "waypoints": ("points",)}[name]:
        if key not in raw:
            v.fail(f"{where}.{key}", f"missing: path {name!r} needs {key}")
    if name in ("circle", "figure_eight"):
        key = "radius" if name == "circle" else "size"
        length = Length(*_scalar(v, raw[key], f"{where}.{key}", _LENGTH_UNITS, "a length"))
        period = Time(*_scalar(v, raw["period"], f"{where}.period", _TIME_UNITS, "a period"))
        if name == "circle":
            plane = v.value(raw.get("plane", "xy"), String(choices=("xy", "xz")), f"{where}.plane", {})
            path: TrajectoryPath = Circle(radius=length, period=period, plane=plane)
        else:
            path = FigureEight(size=length, period=period)
        _check_distance(v, length, f"{where}.{key}")
    elif name == "transfer":
        lu = _unit(v, raw, "length_unit", _LENGTH_UNITS, "R", where)
        f, base = _LENGTH_UNITS[lu]
        b = _point(v, raw["to"], f"{where}.to", lu, 3)
        a = _point(v, raw["from"], f"{where}.from", lu, 3) if "from" in raw else (0.0, 0.0, 0.0)
        duration = Time(*_scalar(v, raw["duration"], f"{where}.duration", _TIME_UNITS, "a duration"))
        pts = tuple(tuple(Length(c * f, base) for c in p) for p in (a, b))
        for key, p in zip(("from", "to"), pts):
            for c in p:
                _check_distance(v, c, f"{where}.{key}")
        if a == b:
            v.fail(f"{where}.to", f"{list(b)} is the start point: a transfer must move")
        path = Waypoints(times=(Time(0.0, duration.unit), duration), points=pts, headings=(0.0, 0.0))
    else:
        path = _parse_waypoints(v, raw, where)
    _check_speed(v, path, where)
    return path


def _parse_waypoints(v: Validator, raw: dict, where: str) -> Waypoints:
    tu = _unit(v, raw, "time_unit", _TIME_UNITS, "beats", where)
    lu = _unit(v, raw, "length_unit", _LENGTH_UNITS, "R", where)
    interp = v.value(raw.get("interpolation", "min_jerk"), String(choices=("min_jerk", "linear")),
                     f"{where}.interpolation", {})
    pts = raw["points"]
    if not isinstance(pts, list) or len(pts) < 2:
        v.fail(f"{where}.points", f"expected at least 2 waypoints [t, x, y, z(, heading)], got "
                                  f"{len(pts) if isinstance(pts, list) else repr(pts)}")
    rows = [_point(v, p, f"{where}.points[{i}]", lu, (4, 5)) for i, p in enumerate(pts)]
    (tf, tb), (lf, lb) = _TIME_UNITS[tu], _LENGTH_UNITS[lu]
    times = [r[0] for r in rows]
    if times[0] < 0:
        v.fail(f"{where}.points[0]", f"time {times[0]:g} {tu} is negative: waypoint times start at 0 or later")
    for i in range(1, len(times)):
        if not times[i] > times[i - 1]:
            v.fail(f"{where}.points[{i}]", f"time {times[i]:g} {tu} is not after the previous waypoint's "
                                           f"({times[i - 1]:g} {tu}): waypoint times must increase")
    points = tuple(tuple(Length(c * lf, lb) for c in r[1:4]) for r in rows)
    for i, p in enumerate(points):
        for c in p:
            _check_distance(v, c, f"{where}.points[{i}]")
    headings = tuple((r[4] if len(r) == 5 else 0.0) * DEG for r in rows)
    for i, h in enumerate(headings):
        if abs(h) > 4 * math.pi:
            v.fail(f"{where}.points[{i}]", f"heading {h / DEG:g} deg is out of range (at most 720 deg)")
    return Waypoints(times=tuple(Time(t * tf, tb) for t in times), points=points, headings=headings,
                     interpolation=interp)


def _check_distance(v: Validator, length: Length, name: str) -> None:
    """Out of reach: farther than MAX_DISTANCE_R (in R; in metres, against a 0.2 m wing: the largest bundled)."""
    r = abs(length.value) if length.unit == "R" else abs(length.value) / 0.2
    if r > MAX_DISTANCE_R:
        v.fail(name, f"{length.value:g} {'R' if length.unit == 'R' else 'm'} is out of reach: at most "
                     f"{MAX_DISTANCE_R:g} R from the start")


def _check_speed(v: Validator, path: TrajectoryPath, where: str) -> None:
    """Out of reach: a path given in R and beats that asks for more than MAX_SPEED_R_PER_BEAT (paths in
    m or s are checked against the vehicle when the run starts, :func:`check_reach`)."""
    if not path.relative:
        return
    speed = path.peak_speed(_UNIT_VEHICLE)
    if speed > MAX_SPEED_R_PER_BEAT:
        v.fail(where, f"the path asks for {speed:.3g} R per wingbeat: out of reach (at most "
                      f"{MAX_SPEED_R_PER_BEAT:g} R per wingbeat, about 0.2 U; slow it down)")


class _Unit:
    """A stand-in vehicle for paths given in R and beats: R = 1, n = 1."""

    wing_length = 1.0
    flap_frequency = 1.0


_UNIT_VEHICLE: Any = _Unit()


def check_reach(scenario: TrajectoryScenario, vehicle: Vehicle) -> str | None:
    """Why the scenario's path is out of reach for ``vehicle`` (too fast), or None."""
    speed = scenario.path.peak_speed(vehicle)
    if speed > MAX_SPEED_R_PER_BEAT:
        return (f"scenario {scenario.name!r}: the path asks for {speed:.3g} R per wingbeat on {vehicle.name}: out of "
                f"reach (at most {MAX_SPEED_R_PER_BEAT:g} R per wingbeat)")
    return None

