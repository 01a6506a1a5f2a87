"""Perturbation tables: which vehicle-file quantities a Monte Carlo varies, how, and the draws.

A perturbation table is TOML (the shipped default is ``mavctl/data/default_perturbation.toml``;
the format is in the README, "Monte Carlo on performance")::

    schema = 1

    [quantity.mass]
    distribution = "normal"     # normal | uniform | lognormal
    std = 0.05                  # normal, lognormal: relative std (of ln(value/nominal) for lognormal)
    truncate = 3                # normal, lognormal: at ± this many std (default 3)
    min = { value = 9e-4, unit = "g" }   # optional bounds on the value (a bare number if dimensionless)

    [quantity.air_density]
    distribution = "uniform"
    half_range = 0.05           # uniform: nominal × [1 − 0.05, 1 + 0.05]

Each drawn value is ``nominal × (1 + size·z)`` (normal, uniform) or ``nominal × exp(size·z)``
(lognormal), with z a standard normal (uniform on [−1, 1]) restricted to the truncation and the
bounds: one uniform number per quantity and sample, mapped through the inverse distribution
function of the truncated distribution, so every draw lies in the table's range and nothing is
rejected.  Sample ``i`` of a campaign with seed ``s`` is drawn from its own generator,
``numpy.random.default_rng([s, i])``: the same whoever evaluates it, and the first k samples of
a larger campaign are those of a campaign of k.

The hover trim re-solves the trim variable (stroke amplitude, or flap frequency) and the stroke
offset of every perturbed vehicle, so those two quantities cannot be perturbed (a table that
tries is refused: its draws would change nothing).  A quantity whose nominal value is 0 stays 0
(sizes are relative).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Sequence

import numpy as np
from scipy import special

from . import _files
from ._schema import UNITS, Number, Quantity, String, Validator, in_range, nonnegative
from .errors import SpecFileError
from .vehicle import SCHEMA as VEHICLE_SCHEMA
from .vehicle import Vehicle

__all__ = ["DISTRIBUTIONS", "QUANTITIES", "PerturbedQuantity", "Perturbation", "QuantityInfo", "draw", "in_file_units",
           "load_perturbation", "parse_perturbation", "perturbed_vehicle"]

#: the distributions a quantity may follow
DISTRIBUTIONS: tuple[str, ...] = ("normal", "uniform", "lognormal")
#: the default truncation of a normal or lognormal draw [standard deviations]
DEFAULT_TRUNCATION: float = 3.0
#: the widest truncation allowed [standard deviations] (the inverse normal stays exact)
MAX_TRUNCATION: float = 8.0
#: the shipped table
DEFAULT_PERTURBATION = "default_perturbation.toml"


@dataclass(frozen=True)
class QuantityInfo:
    """A perturbable vehicle-file quantity.

    field : the :class:`~mavctl.vehicle.Vehicle` attribute (SI)
    key : where it sits in a vehicle file (e.g. ``("body", "inertia", "Ixx")``)
    kind : its kind of quantity (a key of :data:`mavctl._schema.UNITS`; None: dimensionless)
    unit : the unit values are shown in (the bundled vehicle files' unit)
    """

    field: str
    key: tuple[str, ...]
    kind: str | None
    unit: str

    @property
    def factor(self) -> float:
        """SI per shown unit."""
        return 1.0 if self.kind is None else UNITS[self.kind][self.unit]

    @property
    def file_key(self) -> str:
        return ".".join(self.key)


def _info(key: tuple[str, ...], kind: str | None, unit: str, field: str | None = None) -> QuantityInfo:
    return QuantityInfo(field=field or key[-1], key=key, kind=kind, unit=unit)


#: the quantities a table may perturb, by name (the Vehicle's field names)
QUANTITIES: dict[str, QuantityInfo] = {
    "mass": _info(("body", "mass"), "mass", "g"),
    "body_length": _info(("body", "length"), "length", "mm", "body_length"),
    "wing_base_height": _info(("body", "wing_base_height"), "length", "mm"),
    "Ixx": _info(("body", "inertia", "Ixx"), "inertia", "kg*m^2"),
    "Iyy": _info(("body", "inertia", "Iyy"), "inertia", "kg*m^2"),
    "Izz": _info(("body", "inertia", "Izz"), "inertia", "kg*m^2"),
    "Ixz": _info(("body", "inertia", "Ixz"), "inertia", "kg*m^2"),
    "wing_length": _info(("wing", "length"), "length", "mm", "wing_length"),
    "mean_chord": _info(("wing", "mean_chord"), "length", "mm"),
    "r1": _info(("wing", "r1"), None, "-"),
    "r2": _info(("wing", "r2"), None, "-"),
    "r3": _info(("wing", "r3"), None, "-"),
    "flap_frequency": _info(("kinematics", "flap_frequency"), "frequency", "Hz"),
    "stroke_amplitude": _info(("kinematics", "stroke_amplitude"), "angle", "deg"),
    "stroke_offset": _info(("kinematics", "stroke_offset"), "angle", "deg"),
    "split_cycle": _info(("kinematics", "split_cycle"), None, "-"),
    "rotation_amplitude": _info(("kinematics", "rotation_amplitude"), "angle", "deg"),
    "air_density": _info(("environment", "air_density"), "density", "kg/m^3"),
    "gravity": _info(("environment", "gravity"), "acceleration", "m/s^2"),
}


@dataclass(frozen=True)
class PerturbedQuantity:
    """How one quantity is drawn.

    name : a key of :data:`QUANTITIES`
    distribution : "normal", "uniform" or "lognormal"
    size : relative std (normal; of ln for lognormal) or half-range (uniform) [-]
    truncate : normal and lognormal: the draw stays within ± this many std (None: uniform)
    lower, upper : bounds on the value, SI (None: none)
    """

    name: str
    distribution: str
    size: float
    truncate: float | None = None
    lower: float | None = None
    upper: float | None = None

    @property
    def info(self) -> QuantityInfo:
        return QUANTITIES[self.name]

    def z_interval(self, nominal: float) -> tuple[float, float]:
        """The range of the standardised draw z for a quantity at ``nominal`` (SI): the
        truncation (uniform: [−1, 1]) cut by the bounds; empty (lo > hi) when they exclude it."""
        lo, hi = (-1.0, 1.0) if self.truncate is None else (-self.truncate, self.truncate)
        if self.size == 0 or nominal == 0:
            return lo, hi
        for bound, is_upper in ((self.lower, False), (self.upper, True)):
            if bound is None:
                continue
            if self.distribution != "lognormal":   # the value grows with z
                z, z_is_upper = (bound - nominal) / (self.size * abs(nominal)), is_upper
            else:                                   # nominal·exp(size·z): falls with z when nominal < 0
                z_is_upper = is_upper == (nominal > 0)
                ratio = bound / nominal
                if ratio <= 0:                      # a bound across zero: no limit, or none left
                    if not z_is_upper:
                        continue
                    z = -math.inf
                else:
                    z = math.log(ratio) / self.size
            lo, hi = (lo, min(hi, z)) if z_is_upper else (max(lo, z), hi)
        return lo, hi

    def value(self, nominal: float, z: float) -> float:
        """The value (SI) at the standardised draw ``z``."""
        if self.size == 0 or nominal == 0:
            return nominal
        if self.distribution == "lognormal":
            return nominal * math.exp(self.size * z)
        return nominal + self.size * abs(nominal) * z

    def draw(self, nominal: float, uniform: float) -> float:
        """The value (SI) for one uniform number in [0, 1) (inverse distribution function)."""
        lo, hi = self.z_interval(nominal)
        if self.distribution == "uniform":
            z = lo + uniform * (hi - lo)
        else:
            a, b = special.ndtr(lo), special.ndtr(hi)
            z = float(np.clip(special.ndtri(a + uniform * (b - a)), lo, hi))
        return self.value(nominal, z)

    def range(self, nominal: float) -> tuple[float, float]:
        """The smallest and largest value a draw can take (SI)."""
        lo, hi = self.z_interval(nominal)
        a, b = self.value(nominal, lo), self.value(nominal, hi)
        return min(a, b), max(a, b)

    def to_dict(self) -> dict[str, Any]:
        f = self.info.factor
        return {"quantity": self.name, "distribution": self.distribution, "size": self.size,
                "truncate": self.truncate, "unit": self.info.unit,
                "min": None if self.lower is None else self.lower / f,
                "max": None if self.upper is None else self.upper / f}


@dataclass(frozen=True)
class Perturbation:
    """A validated perturbation table: its quantities in file order, and where it came from."""

    quantities: tuple[PerturbedQuantity, ...]
    source: str = "<perturbation>"

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(q.name for q in self.quantities)

    def summary(self) -> tuple[tuple[str, str, float], ...]:
        """(quantity, distribution, size) per quantity."""
        return tuple((q.name, q.distribution, q.size) for q in self.quantities)

    def check(self, vehicle: Vehicle) -> None:
        """Refuse, before any compute, a table that cannot perturb ``vehicle``: a quantity the trim
        re-solves, or one whose draws all fall outside its bounds or the vehicle file's range."""
        resolved = {"stroke_offset", vehicle.trim_variable}
        for q in self.quantities:
            where = f"{self.source}: quantity.{q.name}"
            if q.name in resolved:
                raise SpecFileError(f"{where}: the hover trim re-solves {q.name} of {vehicle.name} (its trim variable "
                                    "and the stroke offset), so perturbing it would change nothing; perturb what "
                                    "the trim responds to (mass, inertia, morphology, flap_frequency or "
                                    "rotation_amplitude)")
            nominal = getattr(vehicle, q.info.field)
            lo, hi = q.z_interval(nominal)
            if not lo <= hi:
                raise SpecFileError(f"{where}: min/max exclude every draw: {vehicle.name}'s {q.name} is "
                                    f"{_shown(q.info, nominal)}, the draws span {_span(q, nominal)} and the bounds "
                                    f"are [{_bound(q.info, q.lower)}, {_bound(q.info, q.upper)}]")
            if q.size == 0 or nominal == 0:
                if not ((q.lower is None or nominal >= q.lower) and (q.upper is None or nominal <= q.upper)):
                    raise SpecFileError(f"{where}: min/max exclude the only value, {_shown(q.info, nominal)}")
                continue
            check = _vehicle_check(q.info)
            for end in q.range(nominal):
                problem = check(end) if check is not None else None
                if problem:
                    raise SpecFileError(f"{where}: draws reach {_shown(q.info, end)}, which a vehicle file may not "
                                        f"hold ({q.info.file_key} {problem}); narrow it (std, truncate, min/max)")

    def to_dict(self) -> dict[str, Any]:
        return {"source": self.source, "quantities": [q.to_dict() for q in self.quantities]}


def _shown(info: QuantityInfo, si: float) -> str:
    return f"{si / info.factor:.6g} {info.unit}".rstrip(" -")


def _bound(info: QuantityInfo, si: float | None) -> str:
    return "none" if si is None else _shown(info, si)


def _span(q: PerturbedQuantity, nominal: float) -> str:
    """The values the distribution alone (before min/max) reaches, for a message."""
    alone = replace(q, lower=None, upper=None).range(nominal)
    return f"[{_shown(q.info, alone[0])}, {_shown(q.info, alone[1])}]"


def _vehicle_check(info: QuantityInfo):
    """The vehicle file's own check of one value of this quantity (None: it has none)."""
    spec: Any = VEHICLE_SCHEMA[info.key[0]]
    for part in info.key[1:]:
        spec = spec.schema[part]
    return spec.check


# -- files ---------------------------------------------------------------------------------

def _entry_schema(info: QuantityInfo) -> dict[str, Any]:
    bound = (lambda doc: Number(required=False, doc=doc)) if info.kind is None else \
        (lambda doc: Quantity(info.kind, required=False, doc=doc))
    return {
        "distribution": String(choices=DISTRIBUTIONS, doc="normal, uniform or lognormal"),
        "std": Number(required=False, check=nonnegative, doc="relative standard deviation (normal, lognormal)"),
        "half_range": Number(required=False, check=in_range(0.0, 1.0, hi_open=True),
                             doc="relative half-range of a uniform draw, in [0, 1)"),
        "truncate": Number(required=False, check=in_range(0.0, MAX_TRUNCATION, lo_open=True),
                           doc=f"at ± this many std, in (0, {MAX_TRUNCATION:g}] (default {DEFAULT_TRUNCATION:g})"),
        "min": bound("smallest value drawn"),
        "max": bound("largest value drawn"),
    }


_TOP = {"schema": Number(required=False, default=1, integer=True, check=lambda v: None if v == 1 else "must be 1"),
        "description": String(required=False, default="")}


def _entry(v: Validator, name: str, raw: Any) -> PerturbedQuantity:
    where = f"quantity.{name}"
    d = v.table(raw, _entry_schema(QUANTITIES[name]), where)
    dist = d["distribution"]
    size_key, other = ("half_range", "std") if dist == "uniform" else ("std", "half_range")
    if d[other] is not None:
        v.fail(f"{where}.{other}", f"a {dist} distribution takes {size_key}, not {other}")
    if d[size_key] is None:
        v.fail(f"{where}.{size_key}", f"missing: a {dist} distribution needs {size_key}")
    if dist == "uniform" and d["truncate"] is not None:
        v.fail(f"{where}.truncate", "a uniform distribution is bounded by its half_range (use min/max to cut it)")
    if dist == "normal" and d["std"] >= 1:
        v.fail(f"{where}.std", f"{d['std']:g} must be < 1 for a normal distribution (relative; a larger one "
                               "changes the sign of the value: use lognormal)")
    if d["min"] is not None and d["max"] is not None and not d["min"] < d["max"]:
        v.fail(f"{where}.min", "must be below max")
    truncate = None if dist == "uniform" else (DEFAULT_TRUNCATION if d["truncate"] is None else d["truncate"])
    return PerturbedQuantity(name=name, distribution=dist, size=float(d[size_key]), truncate=truncate,
                             lower=d["min"], upper=d["max"])


def parse_perturbation(data: dict, path: str | Path = "<perturbation>") -> Perturbation:
    """Validate an already-parsed perturbation table (a dict); one :class:`SpecFileError` if it is
    malformed (naming the file, the key, the value and what is allowed)."""
    v = Validator(path, SpecFileError)
    if not isinstance(data, dict):
        v.fail("file", "expected a table")
    quantities = data.get("quantity")
    v.table({k: x for k, x in data.items() if k != "quantity"}, {**_TOP, "quantity": String(required=False)})
    if not isinstance(quantities, dict) or not quantities:
        v.fail("quantity", f"expected [quantity.<name>] tables (names: {', '.join(QUANTITIES)})")
    unknown = [k for k in quantities if k not in QUANTITIES]
    if unknown:
        v.fail(f"quantity.{unknown[0]}", f"unknown quantity (allowed: {', '.join(QUANTITIES)})")
    return Perturbation(quantities=tuple(_entry(v, name, raw) for name, raw in quantities.items()), source=str(path))


def load_perturbation(path: str | Path | Perturbation | None = None) -> Perturbation:
    """A perturbation table from a file, or the one shipped in the package (``None``)."""
    if isinstance(path, Perturbation):
        return path
    data, where = _files.read_toml_or_packaged(path, DEFAULT_PERTURBATION, "<default perturbation>", SpecFileError)
    return parse_perturbation(data, where)


# -- draws ---------------------------------------------------------------------------------

def draw(table: Perturbation, vehicle: Vehicle, seed: int, index: int) -> tuple[tuple[str, float], ...]:
    """Sample ``index`` of the campaign ``seed``: (quantity, value SI) per quantity of ``table``,
    from its own generator ``default_rng([seed, index])``."""
    u = np.random.default_rng([seed, index]).random(len(table.quantities))
    return tuple((q.name, q.draw(getattr(vehicle, q.info.field), float(x))) for q, x in zip(table.quantities, u))


def perturbed_vehicle(vehicle: Vehicle, values: Sequence[tuple[str, float]]) -> Vehicle:
    """``vehicle`` with the quantities ``values`` (name, SI) replaced, re-validated (one
    :class:`~mavctl.errors.VehicleFileError` naming the key when the combination is not a vehicle)."""
    changes = {QUANTITIES[name].field: value for name, value in values}
    return vehicle.with_kinematics(**changes)


def in_file_units(values: Sequence[tuple[str, float]]) -> tuple[tuple[str, float], ...]:
    """(quantity, value in its shown unit, :attr:`QuantityInfo.unit`) for (quantity, value SI)."""
    return tuple((name, value / QUANTITIES[name].factor) for name, value in values)

