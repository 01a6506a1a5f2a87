"""Vehicle files and the :class:`Vehicle` they load into.

A vehicle file is TOML with every dimensional value written with its unit::

    [body]
    mass = { value = 9.6e-4, unit = "g" }

:func:`load_vehicle` validates the whole file in one place and converts it to SI;
everything downstream works with the frozen :class:`Vehicle`.  The format is
documented in the README ("Vehicle files").
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from . import _files
from .actuators import DYNAMICS, ActuatorSet, vehicle_dynamics
from ._schema import (DEG, Number, NumberList, Quantity, String, StringList, Table, Validator, identifier, in_range,
                      positive)
from .errors import VehicleFileError

_length_or_fraction = {"body_length": lambda ctx: ctx["body.length"]}

# Physical ranges of vehicle-file quantities, generous but finite (SI).  They catch a value
# in the wrong unit or with a slipped exponent; the physics checks below add the ranges
# that involve two values (l̂1 within ±1 body length).
#: the heaviest vehicle [kg] and the longest body or wing [m]
MAX_MASS, MAX_LENGTH = 100.0, 10.0
#: the largest principal moment of inertia [kg·m²]: MAX_MASS · MAX_LENGTH²
MAX_INERTIA = MAX_MASS * MAX_LENGTH**2
#: the fastest wingbeat [Hz]
MAX_FREQUENCY = 1000.0
#: the densest fluid [kg/m³] and the strongest gravity [m/s²]
MAX_DENSITY, MAX_GRAVITY = 2000.0, 100.0
#: the largest chord in a chord table, in mean chords [-]
MAX_CHORD_RATIO = 100.0


def _up_to(hi: float, unit: str):
    """A check for 0 < x <= hi (``hi`` shown in ``unit``, SI)."""
    def check(x: float) -> str | None:
        if not x > 0:
            return "must be > 0"
        return None if x <= hi else f"must be <= {hi:g} {unit} (a physical vehicle's range)"

    return check


def _chord_ratio(x: float) -> str | None:
    """A check for 0 <= c/c̄ <= MAX_CHORD_RATIO."""
    if not x >= 0:
        return "must be >= 0"
    return None if x <= MAX_CHORD_RATIO else f"must be <= {MAX_CHORD_RATIO:g} (mean chords)"


def _within(hi: float, unit: str, scale: float = 1.0):
    """A check for -hi <= x <= hi, shown in ``unit``."""
    return in_range(-hi, hi, unit=unit, scale=scale)

#: Control inputs a vehicle file may give limits for, and the kind of their values.
ACTUATOR_KINDS: dict[str, str] = {
    "stroke_amplitude": "angle", "stroke_amplitude_differential": "angle", "stroke_offset": "angle",
    "split_cycle_differential": "number", "flap_frequency": "frequency",
}
#: Defaults (SI) where a file gives no [actuators] table: range ± about trim, rate per second.
ACTUATOR_DEFAULT_RANGE: dict[str, float] = {
    "stroke_amplitude": 15 * DEG, "stroke_amplitude_differential": 10 * DEG, "stroke_offset": 15 * DEG,
    "split_cycle_differential": 0.1, "flap_frequency": math.nan,  # flap frequency: ±10% of n
}
DEFAULT_INPUTS: tuple[str, ...] = ("stroke_amplitude", "stroke_amplitude_differential", "stroke_offset",
                                   "split_cycle_differential")


def _actuator_schema(kind: str) -> dict[str, Any]:
    """min, max (perturbations about trim: within ±1 for a number, ±180° for an angle, ±1 kHz for
    a frequency), an optional positive, finite rate limit per second, and the actuator dynamics
    keys of :data:`mavctl.actuators.DYNAMICS`."""
    bound, unit, scale = {"number": (1.0, "", 1.0), "angle": (math.pi, "deg", DEG),
                          "frequency": (MAX_FREQUENCY, "Hz", 1.0)}[kind]
    if kind == "number":
        value = lambda **kw: Number(**kw)  # noqa: E731
        rate = Quantity("per_second", required=False, default=math.inf, check=positive, doc="rate limit")
    else:
        value = lambda **kw: Quantity(kind, **kw)  # noqa: E731
        rate = Quantity("angular_rate" if kind == "angle" else "frequency_rate", required=False,
                        default=math.inf, check=positive, doc="rate limit")
    return {"min": value(check=in_range(-bound, 0.0, hi_open=True, unit=unit, scale=scale),
                         doc="most negative perturbation below trim"),
            "max": value(check=in_range(0.0, bound, lo_open=True, unit=unit, scale=scale),
                         doc="largest perturbation above trim"),
            "rate": rate, **DYNAMICS}


#: The schema of a vehicle file (version 1).
SCHEMA: dict[str, Any] = {
    "schema": Number(required=False, default=1, integer=True, check=lambda v: None if v == 1 else "must be 1"),
    "name": String(check=identifier, doc="short identifier, e.g. fruit_fly: letters, digits, _ and -, starting "
                                         "with a letter, at most 64 characters (it names report files)"),
    "label": String(required=False, default="", doc="human-readable name (free text; plots show it literally)"),
    "source": String(doc="where the numbers come from (free text)"),
    "body": Table(
        {
            "mass": Quantity("mass", check=_up_to(MAX_MASS, "kg"), doc="m, in (0, 100] kg"),
            "length": Quantity("length", check=_up_to(MAX_LENGTH, "m"), doc="body length L, in (0, 10] m"),
            "wing_base_height": Quantity(
                "length", extra_units=_length_or_fraction,
                check=_within(MAX_LENGTH, "m"),
                doc="l1: height of the wing bases above the centre of mass (l̂1 in body lengths), "
                    "within ±1 body length",
            ),
            "free_body_angle": Quantity("angle", check=in_range(-math.pi / 2, math.pi / 2, unit="deg", scale=DEG),
                                        doc="χ0 of Table II, in [-90, 90] deg: the free body angle (body "
                                            "axis against the horizontal stroke plane), recorded for "
                                            "reference only — the model's body frame is the stroke plane, "
                                            "so χ0 changes nothing in A or B"),
            "inertia": Table(
                {
                    "Ixx": Quantity("inertia", check=_up_to(MAX_INERTIA, "kg*m^2")),
                    "Iyy": Quantity("inertia", check=_up_to(MAX_INERTIA, "kg*m^2")),
                    "Izz": Quantity("inertia", check=_up_to(MAX_INERTIA, "kg*m^2")),
                    "Ixz": Quantity("inertia", required=False, default=0.0, check=_within(MAX_INERTIA, "kg*m^2")),
                },
                doc="about the body axes through the CoM; the tensor is [[Ixx,0,-Ixz],[0,Iyy,0],[-Ixz,0,Izz]]; "
                    "Ixx, Iyy, Izz in (0, 1e4] kg*m^2, positive definite",
            ),
        }
    ),
    "wing": Table(
        {
            "length": Quantity("length", check=_up_to(MAX_LENGTH, "m"), doc="R: wing length (base to tip), in (0, 10] m"),
            "mean_chord": Quantity("length", check=_up_to(MAX_LENGTH, "m"), doc="c̄: mean chord, in (0, 10] m"),
            # (0, 1] each; the moment conditions r3³ < r2² < r1 < 1 (below) make it (0, 1)
            "r1": Number(check=in_range(0.0, 1.0, lo_open=True), doc="r̂1(S): first moment of area / R, in (0, 1)"),
            "r2": Number(check=in_range(0.0, 1.0, lo_open=True), doc="r̂2(S), in (0, 1)"),
            "r3": Number(check=in_range(0.0, 1.0, lo_open=True), doc="r̂3(S), in (0, 1)"),
            "chord_table": Table(
                {
                    "radius": NumberList(check=in_range(0.0, 1.0), min_length=2, doc="r / R, from 0 to 1, increasing"),
                    "chord": NumberList(check=_chord_ratio, min_length=2,
                                        doc="c / c̄ at those radii, in [0, 100]"),
                },
                required=False,
                doc="a measured chord, piecewise linear between the points; the strip model uses it",
            ),
        }
    ),
    "kinematics": Table(
        {
            "flap_frequency": Quantity("frequency", check=_up_to(MAX_FREQUENCY, "Hz"), doc="n, in (0, 1000] Hz"),
            "stroke_amplitude": Quantity("angle", check=in_range(0.0, math.pi, lo_open=True, unit="deg", scale=DEG),
                                         doc="Φ: peak-to-peak stroke amplitude"),
            "stroke_offset": Quantity("angle", required=False, default=0.0,
                                      check=in_range(-math.pi / 2, math.pi / 2, lo_open=True, hi_open=True,
                                                     unit="deg", scale=DEG),
                                      doc="φ0: mean stroke angle (positive toward dorsal)"),
            "split_cycle": Number(required=False, default=0.5,
                                  check=in_range(0.0, 1.0, lo_open=True, hi_open=True),
                                  doc="σ: downstroke share of the cycle"),
            "rotation_amplitude": Quantity("angle", required=False, default=60 * DEG,
                                           check=in_range(0.0, math.pi / 2, unit="deg", scale=DEG),
                                           doc="η: α = 90° − η|sin θ|"),
        }
    ),
    "trim": Table(
        {
            "variable": String(required=False, default="stroke_amplitude",
                               choices=("stroke_amplitude", "flap_frequency"),
                               doc="the kinematic parameter that carries the weight at hover trim"),
            "max_stroke_amplitude": Quantity("angle", required=False, default=math.pi,
                                             check=in_range(0.0, math.pi, lo_open=True, unit="deg", scale=DEG),
                                             doc="upper limit of Φ for trim"),
            "max_flap_frequency": Quantity("frequency", required=False, default=math.inf,
                                           check=_up_to(MAX_FREQUENCY, "Hz"),
                                           doc="upper limit of n for trim, in (0, 1000] Hz (default: none)"),
        },
        required=False,
    ),
    "actuators": Table(
        {
            "inputs": StringList(required=False, default=DEFAULT_INPUTS, choices=tuple(ACTUATOR_KINDS), min_length=1,
                                 doc="the control inputs the vehicle has, in order"),
            **{name: Table(_actuator_schema(kind), required=False) for name, kind in ACTUATOR_KINDS.items()},
        },
        required=False,
    ),
    "environment": Table(
        {
            "air_density": Quantity("density", required=False, default=1.2, check=_up_to(MAX_DENSITY, "kg/m^3"),
                                    doc="ρ, in (0, 2000] kg/m^3"),
            "gravity": Quantity("acceleration", required=False, default=9.81, check=_up_to(MAX_GRAVITY, "m/s^2"),
                                doc="g, in (0, 100] m/s^2"),
        },
        required=False,
    ),
}


@dataclass(frozen=True)
class Vehicle:
    """A flapping-wing vehicle at hover, all fields SI.

    Attributes
    ----------
    mass : float — body mass [kg]
    body_length : float — L [m]
    wing_base_height : float — l1, wing bases above the CoM [m]
    free_body_angle : float — χ0 [rad]
    Ixx, Iyy, Izz, Ixz : float — inertia about the body axes [kg·m²]
    wing_length : float — R [m]
    mean_chord : float — c̄ [m]
    r1, r2, r3 : float — nondimensional radii of the first three area moments [-]
    flap_frequency : float — n [Hz]
    stroke_amplitude : float — Φ, peak to peak [rad]
    stroke_offset : float — φ0 [rad]
    split_cycle : float — σ [-]
    rotation_amplitude : float — η [rad]
    air_density : float — ρ [kg/m³]
    gravity : float — g [m/s²]
    trim_variable : str — "stroke_amplitude" or "flap_frequency": what carries the weight
    max_stroke_amplitude : float — trim limit of Φ [rad]
    max_flap_frequency : float — trim limit of n [Hz]
    chord_table : (radius, chord) or None — a measured chord, r/R and c/c̄, piecewise linear
    inputs : tuple[str] — the control inputs (conventions §5)
    actuator_limits : tuple of (input, min, max, rate) — perturbation range about trim and
        rate limit per second, SI; see :meth:`limits`
    actuator_dynamics : ActuatorSet or None — the actuators' responses (None: ideal), always
        simulated in the closed loop (:mod:`mavctl.actuators`)
    """

    name: str
    source: str
    mass: float
    body_length: float
    wing_base_height: float
    free_body_angle: float
    Ixx: float
    Iyy: float
    Izz: float
    Ixz: float
    wing_length: float
    mean_chord: float
    r1: float
    r2: float
    r3: float
    flap_frequency: float
    stroke_amplitude: float
    stroke_offset: float = 0.0
    split_cycle: float = 0.5
    rotation_amplitude: float = 60 * DEG
    air_density: float = 1.2
    gravity: float = 9.81
    trim_variable: str = "stroke_amplitude"
    max_stroke_amplitude: float = math.pi
    max_flap_frequency: float = math.inf
    chord_table: tuple[tuple[float, ...], tuple[float, ...]] | None = None
    inputs: tuple[str, ...] = DEFAULT_INPUTS
    actuator_limits: tuple[tuple[str, float, float, float], ...] = ()
    actuator_dynamics: ActuatorSet | None = None
    label: str = ""
    path: str | None = field(default=None, compare=False)

    # -- derived quantities -------------------------------------------------------
    @property
    def weight(self) -> float:
        """m·g [N]."""
        return self.mass * self.gravity

    @property
    def aspect_ratio(self) -> float:
        """AR = 2R/c̄ (both wings) [-]."""
        return 2.0 * self.wing_length / self.mean_chord

    @property
    def mean_flapping_speed(self) -> float:
        """U = 2ΦnR·r̂2, the paper's reference speed [m/s]."""
        return 2.0 * self.stroke_amplitude * self.flap_frequency * self.wing_length * self.r2

    @property
    def inertia_matrix(self) -> np.ndarray:
        """The 3×3 inertia tensor about the CoM in body axes [kg·m²]."""
        return np.array([[self.Ixx, 0.0, -self.Ixz], [0.0, self.Iyy, 0.0], [-self.Ixz, 0.0, self.Izz]])

    @property
    def wingbeat_period(self) -> float:
        """1/n [s]."""
        return 1.0 / self.flap_frequency

    def limits(self, name: str) -> tuple[float, float, float]:
        """(min, max, rate) of an input's perturbation about trim, SI (file value or default)."""
        for entry, lo, hi, rate in self.actuator_limits:
            if entry == name:
                return lo, hi, rate
        r = 0.1 * self.flap_frequency if name == "flap_frequency" else ACTUATOR_DEFAULT_RANGE[name]
        return -r, r, math.inf

    def with_kinematics(self, **changes: float) -> "Vehicle":
        """A copy with some fields replaced (e.g. ``stroke_amplitude=2.5``), re-validated."""
        new = replace(self, **changes)
        _check_physics(new, self.path or "<vehicle>")
        return new

    def to_dict(self) -> dict[str, Any]:
        """Plain SI values, for JSON output."""
        out = {k: getattr(self, k) for k in self.__dataclass_fields__ if k != "path"}
        out.update(weight=self.weight, aspect_ratio=self.aspect_ratio, mean_flapping_speed=self.mean_flapping_speed)
        return out


def _check_physics(v: Vehicle, where: str) -> None:
    """Checks that involve more than one value."""
    def fail(key: str, msg: str) -> None:
        raise VehicleFileError(f"{where}: {key}: {msg}")

    if not abs(v.wing_base_height) <= v.body_length:
        fail("body.wing_base_height",
             f"{v.wing_base_height / v.body_length:g} body lengths ({v.wing_base_height:g} m) must be within "
             f"±1 body length (±{v.body_length:g} m)")
    if not (v.r1 < v.r2 < v.r3 <= 1.0):
        fail("wing.r1, wing.r2, wing.r3",
             f"({v.r1:g}, {v.r2:g}, {v.r3:g}) must satisfy r1 < r2 < r3 <= 1")
    # moments of a distribution on [0, 1]: E[r³] < E[r²] < E[r]
    if not (v.r3**3 < v.r2**2 < v.r1):
        fail("wing.r1, wing.r2, wing.r3",
             f"({v.r1:g}, {v.r2:g}, {v.r3:g}): no wing has these area moments; a chord on [0, R] needs "
             f"r3^3 < r2^2 < r1 (here {v.r3**3:.4g}, {v.r2**2:.4g}, {v.r1:.4g})")
    if v.chord_table is not None:
        _check_chord_table(v, fail)
    eig = np.linalg.eigvalsh(v.inertia_matrix)
    if eig.min() <= 0:
        fail("body.inertia",
             f"tensor [[Ixx,0,-Ixz],[0,Iyy,0],[-Ixz,0,Izz]] with Ixx={v.Ixx:g}, Iyy={v.Iyy:g}, Izz={v.Izz:g}, "
             f"Ixz={v.Ixz:g} kg*m^2 is not positive definite (smallest eigenvalue {eig.min():g}); "
             "need Ixx*Izz > Ixz^2")
    for key, value in (("kinematics.stroke_amplitude", v.stroke_amplitude),):
        if not 0 < value <= math.pi:
            fail(key, f"{value / DEG:g} deg must be in (0, 180] deg")
    if not 0 < v.split_cycle < 1:
        fail("kinematics.split_cycle", f"{v.split_cycle:g} must be in (0, 1)")
    for key in ("mass", "body_length", "wing_length", "mean_chord", "flap_frequency", "air_density", "gravity"):
        value = getattr(v, key)
        if not (math.isfinite(value) and value > 0):
            fail(key, f"{value!r} must be a finite number > 0")


#: how closely a chord table must reproduce the file's c̄, r̂1, r̂2, r̂3 [relative]
CHORD_TABLE_TOLERANCE = 5e-3


@functools.lru_cache(maxsize=None)
def unit_gauss_legendre(n: int) -> tuple[np.ndarray, np.ndarray]:
    """The n-point Gauss–Legendre rule on [0, 1]: nodes and weights (summing to 1), read-only.

    Computed once per n (``numpy.polynomial.legendre.leggauss`` is costly and every cycle
    average, strip rule and chord table needs one)."""
    x, w = np.polynomial.legendre.leggauss(n)
    nodes, weights = 0.5 * (x + 1.0), 0.5 * w
    nodes.flags.writeable = weights.flags.writeable = False
    return nodes, weights


def chord_table_moments(radius, chord) -> tuple[float, float, float, float]:
    """(∫ĉ dr̂, r̂1, r̂2, r̂3) of a piecewise-linear chord ĉ(r̂) (exact: Gauss–Legendre per segment)."""
    t, w = unit_gauss_legendre(3)
    r, c = np.asarray(radius, float), np.asarray(chord, float)
    m = np.zeros(4)
    for a, b, ca_, cb in zip(r[:-1], r[1:], c[:-1], c[1:]):
        rr = a + (b - a) * t
        cc = ca_ + (cb - ca_) * t
        for k in range(4):
            m[k] += (b - a) * np.dot(w, cc * rr**k)
    area = m[0]
    return float(area), float(m[1] / area), float((m[2] / area) ** 0.5), float((m[3] / area) ** (1 / 3))


def _check_chord_table(v: "Vehicle", fail) -> None:
    radius, chord = v.chord_table
    key = "wing.chord_table"
    if len(radius) != len(chord):
        fail(key, f"radius has {len(radius)} entries but chord has {len(chord)}; they must pair up")
    if radius[0] != 0.0 or radius[-1] != 1.0 or any(b <= a for a, b in zip(radius, radius[1:])):
        fail(f"{key}.radius", f"{list(radius)} must increase strictly from 0 to 1 (r / R)")
    area, r1, r2, r3 = chord_table_moments(radius, chord)
    tol = CHORD_TABLE_TOLERANCE
    for name, got, want in (("mean chord (∫ c/c̄ dr/R)", area, 1.0), ("r1", r1, v.r1), ("r2", r2, v.r2),
                            ("r3", r3, v.r3)):
        if abs(got / want - 1) > tol:
            fail(key, f"the table gives {name} = {got:.4g} but the file says {want:.4g} "
                      f"(they must agree within {tol:.1%})")


def parse_vehicle(data: dict, path: str | Path = "<vehicle>") -> Vehicle:
    """Validate an already-parsed vehicle file (a dict) and build the :class:`Vehicle`."""
    validator = Validator(path, VehicleFileError)
    d = validator.table(data, SCHEMA)
    body, wing, kin, env, trim = d["body"], d["wing"], d["kinematics"], d["environment"], d["trim"]
    act, raw_act = d["actuators"], data.get("actuators", {})
    limits = []
    for name in ACTUATOR_KINDS:
        if act.get(name):
            lo, hi, rate = act[name]["min"], act[name]["max"], act[name]["rate"]
            if lo is None or hi is None:
                raise VehicleFileError(f"{path}: actuators.{name}: needs both min and max")
            limits.append((name, lo, hi, rate))
    vehicle = Vehicle(
        name=d["name"], label=d["label"] or d["name"], source=d["source"],
        mass=body["mass"], body_length=body["length"], wing_base_height=body["wing_base_height"],
        free_body_angle=body["free_body_angle"],
        Ixx=body["inertia"]["Ixx"], Iyy=body["inertia"]["Iyy"], Izz=body["inertia"]["Izz"],
        Ixz=body["inertia"]["Ixz"],
        wing_length=wing["length"], mean_chord=wing["mean_chord"], r1=wing["r1"], r2=wing["r2"], r3=wing["r3"],
        chord_table=None if wing["chord_table"] is None else (wing["chord_table"]["radius"],
                                                              wing["chord_table"]["chord"]),
        flap_frequency=kin["flap_frequency"], stroke_amplitude=kin["stroke_amplitude"],
        stroke_offset=kin["stroke_offset"], split_cycle=kin["split_cycle"],
        rotation_amplitude=kin["rotation_amplitude"],
        air_density=env["air_density"], gravity=env["gravity"], trim_variable=trim["variable"],
        max_stroke_amplitude=trim["max_stroke_amplitude"], max_flap_frequency=trim["max_flap_frequency"],
        inputs=act["inputs"], actuator_limits=tuple(limits), path=str(path),
        actuator_dynamics=vehicle_dynamics(raw_act, act, act["inputs"], validator),
    )
    _check_physics(vehicle, str(path))
    return vehicle


def load_vehicle(spec: str | Path) -> Vehicle:
    """Load a vehicle by bundled name (``"fruit_fly"``) or by path to a TOML file.

    Raises
    ------
    VehicleFileError
        naming the file, the key, the value and what is allowed.
    """
    if isinstance(spec, Vehicle):
        return spec
    path = _files.resolve(spec, "plants", VehicleFileError)
    return parse_vehicle(_files.read_toml(path, VehicleFileError), path)


def bundled_vehicles() -> list[str]:
    """Names of the bundled vehicle files."""
    return _files.bundled_names("plants")
