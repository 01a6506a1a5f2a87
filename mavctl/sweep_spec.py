"""Sweep files: a base vehicle, the parameters to vary, how to sample them, coupled rules.

A sweep file (README, "Sweeps")::

    schema = 1
    name = "fruit_fly_hinge_amplitude"
    vehicle = "fruit_fly"                  # a bundled name or a path (relative to this file)
    sampling = "grid"                      # grid | latin_hypercube | sobol (scipy.stats.qmc)
    samples = 1024                         # latin_hypercube, sobol (a power of 2)
    seed = 0

    [[parameter]]
    name = "wing_base_height"              # a Vehicle field or a vehicle-file key (body.wing_base_height)
    min = { value = -0.3, unit = "body_length" }   # units as in a vehicle file
    max = { value = 0.3, unit = "body_length" }
    points = 25                            # grid only
    scale = "linear"                       # or "log"

    [[rule]]
    kind = "trim"                          # re-trim: which variable carries the weight at hover
    variable = "flap_frequency"            # stroke_amplitude | flap_frequency | none (the design's own)

    [[rule]]
    kind = "hold_product"                  # hold a·b at its base value: b follows a
    parameters = ["stroke_amplitude", "flap_frequency"]
    adjust = "flap_frequency"

    [plot]
    x = "wing_base_height"                 # the maps' axes (default: the first two parameters)
    y = "stroke_amplitude"

    [outputs]
    lqr = true                             # LQR cost and gust input use of the default lqr spec
    envelope = false                       # the gust envelope per design (slow: ≤ 64 designs)

:func:`load_sweep` validates it all once (:class:`mavctl._schema.Validator`), including the
rules against each other and every corner of the parameter box against the vehicle-file
physics checks, and :func:`sample` draws the designs as a :class:`mavctl.batch.Designs`.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.stats import qmc

from . import _files
from ._schema import Bool, Number, Quantity, String, StringList, Table, Validator, identifier, shown
from .batch import FIELDS, Designs
from .errors import MavctlError, SpecFileError
from .vehicle import SCHEMA as VEHICLE_SCHEMA
from .vehicle import Vehicle, load_vehicle

SAMPLINGS: tuple[str, ...] = ("grid", "latin_hypercube", "sobol")
RULE_KINDS: tuple[str, ...] = ("trim", "hold_product")
TRIM_CHOICES: tuple[str, ...] = ("stroke_amplitude", "flap_frequency", "none")
#: the most designs one sweep may have
MAX_DESIGNS = 2_000_000
#: the most designs a sweep with ``envelope = true`` may have (each takes seconds)
MAX_ENVELOPE_DESIGNS = 64

#: Vehicle field → vehicle-file key, for the quantities a sweep may vary
PARAMETER_KEYS: dict[str, str] = {
    "mass": "body.mass", "body_length": "body.length", "wing_base_height": "body.wing_base_height",
    "Ixx": "body.inertia.Ixx", "Iyy": "body.inertia.Iyy", "Izz": "body.inertia.Izz", "Ixz": "body.inertia.Ixz",
    "wing_length": "wing.length", "mean_chord": "wing.mean_chord", "r1": "wing.r1", "r2": "wing.r2",
    "r3": "wing.r3", "flap_frequency": "kinematics.flap_frequency",
    "stroke_amplitude": "kinematics.stroke_amplitude", "stroke_offset": "kinematics.stroke_offset",
    "split_cycle": "kinematics.split_cycle", "rotation_amplitude": "kinematics.rotation_amplitude",
    "air_density": "environment.air_density", "gravity": "environment.gravity",
}
_BY_KEY = {v: k for k, v in PARAMETER_KEYS.items()}
assert set(PARAMETER_KEYS) <= set(FIELDS)


def _field_schema(key: str) -> Any:
    """The vehicle schema's entry for a file key such as "body.inertia.Ixx"."""
    spec: Any = Table(VEHICLE_SCHEMA)
    for part in key.split("."):
        spec = spec.schema[part]
    return spec


_TOP: dict[str, Any] = {
    "schema": Number(required=False, default=1, integer=True, check=lambda v: None if v == 1 else "must be 1"),
    "name": String(check=identifier, doc="identifier: names the output files"),
    "description": String(required=False, default=""),
    "vehicle": String(doc="a bundled vehicle name or a path (relative to the sweep file)"),
    "sampling": String(required=False, default="grid", choices=SAMPLINGS),
    "samples": Number(required=False, default=None, integer=True,
                      check=lambda v: None if 1 <= v <= MAX_DESIGNS else f"must be in 1 … {MAX_DESIGNS}"),
    "seed": Number(required=False, default=0, integer=True,
                   check=lambda v: None if 0 <= v < 2**32 else "must be in 0 … 2^32 − 1"),
    "plot": Table({"x": String(required=False, default=None), "y": String(required=False, default=None)},
                  required=False),
    "outputs": Table({"lqr": Bool(required=False, default=True), "envelope": Bool(required=False, default=False)},
                     required=False),
}
_PARAMETER_HEAD: dict[str, Any] = {
    "name": String(choices=tuple(PARAMETER_KEYS) + tuple(_BY_KEY)),
    "points": Number(required=False, default=None, integer=True,
                     check=lambda v: None if v >= 2 else "must be >= 2 (a range needs two points)"),
    "scale": String(required=False, default="linear", choices=("linear", "log")),
}
_RULE: dict[str, Any] = {
    "kind": String(choices=RULE_KINDS),
    "variable": String(required=False, default=None, choices=TRIM_CHOICES),
    "parameters": StringList(required=False, default=None, choices=tuple(PARAMETER_KEYS)),
    "adjust": String(required=False, default=None, choices=tuple(PARAMETER_KEYS)),
}


@dataclass(frozen=True)
class Parameter:
    """One varied quantity: ``field`` (a :data:`mavctl.batch.FIELDS` name) from ``low`` to ``high``
    (SI; for ``wing_base_height`` given in body lengths, a fraction of each design's body
    length when ``per_body_length``), ``points`` on a grid, ``scale`` linear or log."""

    field: str
    low: float
    high: float
    points: int | None
    scale: str
    per_body_length: bool = False


@dataclass(frozen=True)
class HoldProduct:
    """Hold parameters[0]·parameters[1] at the base vehicle's value by adjusting ``adjust``."""

    parameters: tuple[str, str]
    adjust: str


@dataclass(frozen=True)
class SweepSpec:
    """A validated sweep file (see the module docstring)."""

    name: str
    description: str
    vehicle: Vehicle
    sampling: str
    samples: int | None
    seed: int
    parameters: tuple[Parameter, ...]
    trim: str
    holds: tuple[HoldProduct, ...]
    plot: tuple[str, str] | None
    lqr: bool
    envelope: bool
    path: str = "<sweep>"

    @property
    def size(self) -> int:
        if self.sampling == "grid":
            return int(np.prod([p.points for p in self.parameters]))
        return int(self.samples)

    def parameter(self, field: str) -> Parameter:
        return next(p for p in self.parameters if p.field == field)


def load_sweep(path: str | Path) -> SweepSpec:
    """Read and validate a sweep file; one :class:`~mavctl.errors.SpecFileError` names what is wrong."""
    p = Path(path)
    if not p.is_file():
        raise SpecFileError(f"{path}: no such sweep file")
    return parse_sweep(_files.read_toml(p, SpecFileError), p)


def parse_sweep(data: dict, path: str | Path = "<sweep>") -> SweepSpec:
    """Validate an already-parsed sweep file (a dict)."""
    v = Validator(path, SpecFileError)
    if not isinstance(data, dict):
        v.fail("file", "expected a table")
    data = dict(data)
    raw_params, raw_rules = data.pop("parameter", None), data.pop("rule", [])
    top = v.table(data, _TOP)
    vehicle = _vehicle(v, top["vehicle"], Path(path))
    if not isinstance(raw_params, list) or not raw_params:
        v.fail("parameter", "expected at least one [[parameter]] table")
    params = tuple(_parameter(v, raw, f"parameter[{i}]", vehicle) for i, raw in enumerate(raw_params))
    fields = [q.field for q in params]
    if len(set(fields)) != len(fields):
        v.fail("parameter", f"{next(f for f in fields if fields.count(f) > 1)!r} is varied twice")
    _sampling(v, top, params)
    if not isinstance(raw_rules, list):
        v.fail("rule", "expected [[rule]] tables")
    rules = [v.table(r, _RULE, f"rule[{i}]") for i, r in enumerate(raw_rules)]
    trim, holds = _rules(v, rules, fields, vehicle)
    plot = _plot(v, top["plot"], fields)
    out = top["outputs"]
    spec = SweepSpec(name=top["name"], description=top["description"], vehicle=vehicle, sampling=top["sampling"],
                     samples=top["samples"], seed=top["seed"], parameters=params, trim=trim, holds=holds, plot=plot,
                     lqr=out["lqr"], envelope=out["envelope"], path=str(path))
    if spec.size > MAX_DESIGNS:
        v.fail("parameter", f"the grid has {spec.size} designs, more than {MAX_DESIGNS}")
    if spec.envelope and spec.size > MAX_ENVELOPE_DESIGNS:
        v.fail("outputs.envelope", f"the envelope takes seconds per design: at most {MAX_ENVELOPE_DESIGNS} "
                                   f"designs, this sweep has {spec.size}")
    _check_corners(v, spec)
    return spec


def _vehicle(v: Validator, name: str, path: Path) -> Vehicle:
    candidate = path.parent / name
    try:
        return load_vehicle(candidate if (name.endswith(".toml") and candidate.is_file()) else name)
    except MavctlError as exc:
        v.fail("vehicle", f"{shown(name)}: {exc}")
        raise  # unreachable


def _parameter(v: Validator, raw: Any, where: str, vehicle: Vehicle) -> Parameter:
    if not isinstance(raw, dict):
        v.fail(where, f"expected a table, got {shown(raw)}")
    raw = dict(raw)
    bounds = {k: raw.pop(k) for k in ("min", "max") if k in raw}
    head = v.table(raw, _PARAMETER_HEAD, where)
    field = _BY_KEY.get(head["name"], head["name"])
    spec = _field_schema(PARAMETER_KEYS[field])
    spec = Quantity(**{**spec.__dict__, "required": True}) if isinstance(spec, Quantity) else Number(
        check=spec.check, doc=spec.doc)
    ctx = {"body.length": vehicle.body_length}
    values = {}
    for k in ("min", "max"):
        if k not in bounds:
            v.fail(f"{where}.{k}", "missing required key")
        values[k] = v.value(bounds[k], spec, f"{where}.{k}", ctx)
    per_body = field == "wing_base_height" and all(
        isinstance(bounds[k], dict) and bounds[k].get("unit") == "body_length" for k in ("min", "max"))
    if per_body:
        values = {k: float(bounds[k]["value"]) for k in values}
    if not values["min"] < values["max"]:
        v.fail(where, f"empty range: min {shown(bounds['min'])} must be below max {shown(bounds['max'])}")
    if head["scale"] == "log" and not values["min"] > 0:
        v.fail(f"{where}.scale", "log needs a range of positive values")
    return Parameter(field=field, low=values["min"], high=values["max"], points=head["points"], scale=head["scale"],
                     per_body_length=per_body)


def _sampling(v: Validator, top: dict, params: tuple[Parameter, ...]) -> None:
    if top["sampling"] == "grid":
        if top["samples"] is not None:
            v.fail("samples", "applies to latin_hypercube and sobol sampling only (a grid has points per parameter)")
        for i, q in enumerate(params):
            if q.points is None:
                v.fail(f"parameter[{i}].points", "missing: a grid needs points per parameter")
        return
    for i, q in enumerate(params):
        if q.points is not None:
            v.fail(f"parameter[{i}].points", f"applies to grid sampling only ({top['sampling']} draws samples)")
    n = top["samples"]
    if n is None:
        v.fail("samples", f"missing: {top['sampling']} sampling needs a number of samples")
    if top["sampling"] == "sobol" and n & (n - 1):
        v.fail("samples", f"{n} is not a power of 2 (Sobol points keep their balance only in powers of 2)")


def _rules(v: Validator, rules: list[dict], fields: list[str], vehicle: Vehicle) -> tuple[str, tuple[HoldProduct, ...]]:
    trim = vehicle.trim_variable
    trims = [i for i, r in enumerate(rules) if r["kind"] == "trim"]
    if len(trims) > 1:
        v.fail(f"rule[{trims[1]}]", "a second trim rule: give one")
    holds = []
    for i, r in enumerate(rules):
        where = f"rule[{i}]"
        if r["kind"] == "trim":
            if r["variable"] is None or r["parameters"] is not None or r["adjust"] is not None:
                v.fail(where, "a trim rule takes variable (stroke_amplitude, flap_frequency or none) only")
            trim = r["variable"]
            continue
        if r["variable"] is not None or r["parameters"] is None or len(r["parameters"]) != 2 or r["adjust"] is None:
            v.fail(where, "a hold_product rule takes parameters = [a, b] and adjust (a or b)")
        a, b = r["parameters"]
        if r["adjust"] not in (a, b):
            v.fail(f"{where}.adjust", f"{r['adjust']!r} must be one of the rule's parameters {a!r}, {b!r}")
        held = b if r["adjust"] == a else a
        if r["adjust"] in fields:
            v.fail(where, f"cannot be satisfied: {r['adjust']!r} is swept, so it cannot follow {held!r}")
        if any(r["adjust"] == h.adjust for h in holds):
            v.fail(where, f"cannot be satisfied: {r['adjust']!r} already follows another rule")
        holds.append(HoldProduct(parameters=(a, b), adjust=r["adjust"]))
    for i, h in enumerate(holds):
        if trim in h.parameters:
            v.fail("rule", f"cannot be satisfied: trimming {trim} changes {h.parameters[0]}·{h.parameters[1]}, "
                           "which a hold_product rule holds fixed (the lift goes as (Φ·n)²: hold it or trim, not both)")
    if trim in fields:
        v.fail("rule", f"cannot be satisfied: the trim variable {trim!r} is swept; trim another variable "
                       "(a [[rule]] with kind = \"trim\") or none")
    return trim, tuple(holds)


def _plot(v: Validator, plot: dict, fields: list[str]) -> tuple[str, str] | None:
    x, y = plot["x"], plot["y"]
    if x is None and y is None:
        return (fields[0], fields[1]) if len(fields) >= 2 else None
    for k, name in (("x", x), ("y", y)):
        if _BY_KEY.get(name, name) not in fields:
            v.fail(f"plot.{k}", f"{shown(name)} is not a swept parameter (swept: {', '.join(fields)})")
    x, y = _BY_KEY.get(x, x), _BY_KEY.get(y, y)
    if x == y:
        v.fail("plot", "x and y must be two different parameters")
    return x, y


def _check_corners(v: Validator, spec: SweepSpec) -> None:
    """Every corner of the parameter box must be a valid vehicle (the physics checks are
    monotone in each parameter, so the corners bound the box)."""
    lows_highs = [(q.low, q.high) for q in spec.parameters]
    for corner in itertools.product(*lows_highs):
        d = apply_rules(spec, {q.field: np.array([c]) for q, c in zip(spec.parameters, corner)})
        text = ", ".join(f"{q.field} = {c:g}" for q, c in zip(spec.parameters, corner))
        for h in spec.holds:
            check = _field_schema(PARAMETER_KEYS[h.adjust]).check
            problem = check(float(d.values[h.adjust][0])) if check else None
            if problem:
                v.fail("rule", f"cannot be satisfied: at the corner ({text}) {h.adjust} would be "
                               f"{d.values[h.adjust][0]:g} (SI), which {problem}")
        try:
            d.vehicle(0).with_kinematics()
        except MavctlError as exc:
            v.fail("parameter", f"the design at the corner ({text}) is not a valid vehicle: {exc}")


def apply_rules(spec: SweepSpec, values: dict[str, np.ndarray]) -> Designs:
    """The designs for swept ``values`` (SI, or body lengths for a per-body-length l1), with the
    hold_product rules applied."""
    base = spec.vehicle
    arrays = dict(values)
    for q in spec.parameters:
        if q.per_body_length:
            L = arrays.get("body_length", base.body_length)
            arrays["wing_base_height"] = arrays["wing_base_height"] * L
    for h in spec.holds:
        a, b = h.parameters
        other = b if h.adjust == a else a
        product = getattr(base, a) * getattr(base, b)
        arrays[h.adjust] = product / np.asarray(arrays.get(other, getattr(base, other)), float)
    return Designs.from_vehicle(base, **arrays)


def sample(spec: SweepSpec) -> tuple[dict[str, np.ndarray], Designs]:
    """The swept values (per parameter, as given: SI or body lengths) and the :class:`Designs`."""
    k = len(spec.parameters)
    if spec.sampling == "grid":
        axes = [_scaled(q, np.linspace(0.0, 1.0, q.points)) for q in spec.parameters]
        mesh = np.meshgrid(*axes, indexing="ij")
        values = {q.field: m.ravel() for q, m in zip(spec.parameters, mesh)}
    else:
        if spec.sampling == "sobol":
            unit = qmc.Sobol(k, scramble=True, seed=spec.seed).random_base2(int(math.log2(spec.samples)))
        else:
            unit = qmc.LatinHypercube(k, seed=spec.seed).random(spec.samples)
        values = {q.field: _scaled(q, unit[:, i]) for i, q in enumerate(spec.parameters)}
    return values, apply_rules(spec, values)


def _scaled(q: Parameter, unit: np.ndarray) -> np.ndarray:
    if q.scale == "log":
        return np.exp(np.log(q.low) + unit * (np.log(q.high) - np.log(q.low)))
    return q.low + unit * (q.high - q.low)
