"""Controller specs: TOML files in ``controllers/``, validated once.

A spec names the controller type and holds its weights or target poles, horizon,
constraints and sample time.  Every default is scaled from the vehicle, so one spec
works on every vehicle without tuning:

- Bryson's rule for weights: the largest allowed excursion of each state — velocities
  as a fraction of the mean flapping speed U = 2ΦnR r̂2, rates in rad per wingbeat,
  angles in degrees, positions in wing lengths R — and of each input as a fraction of
  its actuator range;
- target poles as damping ratio and natural frequency in rad per wingbeat (ω·/n), or a
  settling time in wingbeats;
- the sample time in wingbeats (1/n).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from .. import _files
from .._schema import Bool, Number, Quantity, String, Table, Validator, identifier, in_range, nonnegative, positive
from ..errors import SpecFileError
from ..scales import DEG

TYPES: tuple[str, ...] = ("lqr", "pole_placement", "mpc", "nmpc", "lqg")

#: the estimators a law may run on (:mod:`mavctl.output_feedback`): the linear Kalman filter (a time-varying
#: recursion converging to the steady-state ``dlqe`` design) and the extended Kalman filter on the averaged model
ESTIMATORS: tuple[str, ...] = ("kalman", "ekf")

_positive_number = lambda default, doc="": Number(required=False, default=default, check=positive, doc=doc)  # noqa: E731

#: how far a Bryson excursion may be from its default (both ways): Q and R stay representable and
#: well conditioned (entries within 1e±6 of the default's; checked on the bundled vehicles, every
#: weight designing at 10^(k/4) of its default for |k| <= 12)
WEIGHT_RANGE: float = 1e3
#: the smallest input excursion, as a share of its default: below about 1/400 the Riccati solver
#: fails on the fruit fly (inputs so dear that the unstable modes are barely worth controlling)
INPUT_WEIGHT_FLOOR: float = 1e-2


def _weight(default: float, doc: str = "", angle: bool = False, floor: float = 1 / WEIGHT_RANGE) -> Number | Quantity:
    """A Bryson excursion within [``floor``, :data:`WEIGHT_RANGE`] × its default (angles given with a unit)."""
    lo, hi = default * floor * (1 - 1e-12), default * WEIGHT_RANGE * (1 + 1e-12)   # the ends themselves pass
    if angle:
        return Quantity("angle", required=False, default=default, check=in_range(lo, hi, unit="deg", scale=DEG))
    return Number(required=False, default=default, check=in_range(lo, hi), doc=doc)


_AXIS = {
    "damping_ratio": Number(required=False, default=0.7, check=in_range(0.0, 1.0, lo_open=True),
                            doc="ζ of the axis's oscillatory pole pair"),
    "natural_frequency": Number(required=False, default=None, check=positive,
                                doc="ω_n of that pair in rad per wingbeat (ω_n / n); default: the open-loop "
                                    "oscillation's |λ| (modes 2, 5) or 0.1 (heave)"),
    "settling_wingbeats": Number(required=False, default=None, check=positive,
                                 doc="2% settling time in wingbeats; sets ω_n = 4 / (ζ T_s)"),
    "position_frequency": Number(required=False, default=0.05, check=positive,
                                 doc="rad per wingbeat: the real poles of position (and heading, and "
                                     "integral) of the axis"),
    "spread": Number(required=False, default=1.3, check=in_range(1.0, 10.0, lo_open=True),
                     doc="ratio between successive position/integral poles of the axis, keeping them distinct"),
}

#: The design models a spec may choose: the averaged plant's A from the closed forms or the
#: strip model, or the discrete once-per-wingbeat Floquet plant (:func:`mavctl.floquet.floquet_plant`).
DESIGN_MODELS: tuple[str, ...] = ("analytical", "blade-element", "floquet")

SCHEMA: dict[str, Any] = {
    "schema": Number(required=False, default=1, integer=True, check=lambda v: None if v == 1 else "must be 1"),
    "name": String(check=identifier),
    "type": String(choices=TYPES),
    "description": String(required=False, default=""),
    "time": String(required=False, default="discrete", choices=("discrete", "continuous")),
    "sample_wingbeats": Number(required=False, default=1, integer=True, check=in_range(1, 100),
                               doc="sample time in wingbeats"),
    "design_model": String(required=False, default="blade-element", choices=DESIGN_MODELS,
                           doc="where the design plant's A comes from (floquet: the once-per-wingbeat "
                               "monodromy plant of the periodic hover)"),
    "integral_action": Bool(required=False, default=False, doc="integrate the position error (x, y, z)"),
    "actuator_states": Bool(required=False, default=False,
                            doc="design on the plant augmented with the vehicle's discrete actuator states "
                                "(lqr and lqg, discrete; the law propagates its own copy of them)"),
    "reference_filter_wingbeats": Number(required=False, default=0.0, check=in_range(0.0, 1000.0),
                                         doc="time constant of a first-order filter on the reference, in wingbeats "
                                             "(0: none; lqr and pole_placement): a step command is followed "
                                             "smoothly, the closed-loop poles are unchanged"),
    "weights": Table({
        "velocity": _weight(0.1, "largest velocity excursion, × U"),
        "rate": _weight(0.05, "largest body rate, rad per wingbeat"),
        "attitude": _weight(10 * DEG, angle=True),
        "heading": _weight(20 * DEG, angle=True),
        "position": _weight(1.0, "largest position error, × R"),
        "position_integral": _weight(20.0, "largest integrated position error, × R × wingbeats"),
        "input": _weight(0.5, "largest input, × the actuator's half range", floor=INPUT_WEIGHT_FLOOR),
    }, required=False),
    "poles": Table({
        "placement": String(required=False, default="specification", choices=("specification", "direct")),
        "heave": Table(dict(_AXIS), required=False),
        "longitudinal": Table(dict(_AXIS), required=False),
        "lateral": Table(dict(_AXIS), required=False),
    }, required=False),
    "mpc": Table({
        "horizon": Number(required=False, default=20, integer=True, check=in_range(1, 500)),
        "attitude_bound": Quantity("angle", required=False, default=30 * DEG, check=positive),
        "soft_constraints": Bool(required=False, default=True),
        "soft_penalty": _positive_number(1e4, "quadratic weight of the attitude-bound violation, as a fraction of the bound"),
        "rate_limits": Bool(required=False, default=True, doc="enforce the vehicle's input rate limits"),
        "max_iterations": Number(required=False, default=4000, integer=True, check=in_range(1, 10**7)),
        "tolerance": _positive_number(1e-7, "OSQP eps_abs and eps_rel"),
    }, required=False),
    "estimator": Table({
        "sensors": String(required=False, default="default",
                          doc="the sensor file: \"default\" (mavctl/data/default_sensors.toml) or a path relative "
                              "to the spec"),
        "kind": String(required=False, default="kalman", choices=ESTIMATORS,
                       doc="the linear Kalman filter or the extended Kalman filter on the averaged model"),
        "process_noise": Number(required=False, default=None, check=positive,
                                doc="the estimator's process noise, × each state's noise scale (default: the "
                                    "sensor file's)"),
        "wind_noise": Number(required=False, default=None, check=nonnegative,
                             doc="the estimator's random-walk wind per sample, × U (default: the sensor file's)"),
    }, required=False),
    "nmpc": Table({
        "horizon": Number(required=False, default=10, integer=True, check=in_range(1, 200)),
        "solver": String(required=False, default="sqpmethod", choices=("sqpmethod", "ipopt", "fatrop")),
        "max_iterations": Number(required=False, default=1, integer=True, check=in_range(1, 1000),
                                 doc="SQP iterations per step (1 = real-time iteration)"),
        "points_per_halfstroke": Number(required=False, default=4, integer=True, check=in_range(2, 64),
                                        doc="cycle-average nodes of the prediction model"),
        "n_strips": Number(required=False, default=4, integer=True, check=in_range(4, 64)),
        "attitude_bound": Quantity("angle", required=False, default=30 * DEG, check=positive),
        "wrench_model": String(required=False, default="quadratic", choices=("quadratic", "averaged"),
                               doc="prediction wrench: second-order Taylor expansion of the plant's cycle "
                                   "average about hover, or the cycle average on n_strips x points_per_halfstroke"),
        "integrator": String(required=False, default="exponential-euler",
                             choices=("exponential-euler", "exponential-rk2", "rk4"),
                             doc="discretisation of one sample of the prediction model"),
        "substeps": Number(required=False, default=1, integer=True, check=in_range(1, 50),
                           doc="integrator steps per sample"),
        "qpsol": String(required=False, default="qrqp", choices=("qrqp", "hpipm", "osqp"),
                        doc="QP solver of sqpmethod"),
        "hessian": String(required=False, default="gauss-newton", choices=("gauss-newton", "exact")),
        "soft_penalty": _positive_number(1e4, "weight of the squared attitude-bound violation (fraction of the bound)"),
        "rate_limits": Bool(required=False, default=False, doc="enforce the vehicle's input rate limits, per sample"),
        "tolerance": _positive_number(1e-8, "NLP tolerance (primal and dual) when iterating to convergence"),
        "jit": Bool(required=False, default=False, doc="compile the NLP functions with the C compiler"),
    }, required=False),
}


@dataclass(frozen=True)
class Weights:
    """Bryson's rule: the largest allowed excursion of each state group and of the inputs.

    velocity : × U [-];  rate : rad per wingbeat [-];  attitude, heading : [rad];
    position : × R [-];  position_integral : × R × wingbeats [-];  input : × the actuator's half range [-]
    """

    velocity: float
    rate: float
    attitude: float
    heading: float
    position: float
    position_integral: float
    input: float


@dataclass(frozen=True)
class AxisSpec:
    """Target poles of one axis (heave, longitudinal, lateral), see :mod:`.pole_placement`.

    damping_ratio : ζ [-];  natural_frequency : ω_n / n [rad per wingbeat] (None: from the open loop);
    settling_wingbeats : 2% settling time [wingbeats] (None: not given);
    position_frequency : [rad per wingbeat];  spread : ratio of successive position poles [-]
    """

    damping_ratio: float
    natural_frequency: float | None
    settling_wingbeats: float | None
    position_frequency: float
    spread: float


@dataclass(frozen=True)
class PoleSpec:
    """``[poles]``: ``placement`` "specification" (per-axis targets) or "direct" (``values``,
    complex poles per wingbeat [-], conjugates implied)."""

    placement: str
    heave: AxisSpec
    longitudinal: AxisSpec
    lateral: AxisSpec
    values: tuple[complex, ...] | None


@dataclass(frozen=True)
class MPCOptions:
    """``[mpc]`` of a spec (see :mod:`mavctl.controllers.mpc`).

    horizon : N [samples];  attitude_bound : b [rad];  soft_constraints : slack the attitude rows;
    soft_penalty : ρ [-] (weight of the squared violation, as a fraction of b);
    rate_limits : enforce the vehicle's input rate limits;  max_iterations : OSQP's budget;
    tolerance : OSQP's eps_abs and eps_rel [-]
    """

    horizon: int
    attitude_bound: float
    soft_constraints: bool
    soft_penalty: float
    rate_limits: bool
    max_iterations: int
    tolerance: float


@dataclass(frozen=True)
class EstimatorOptions:
    """``[estimator]`` of an ``lqg`` spec (see :mod:`mavctl.controllers.lqg`).

    sensors : "default" or the sensor file's path (resolved against the spec's directory);
    kind : "kalman" or "ekf";  process_noise, wind_noise : overrides of the sensor file's [-] (None: its own)
    """

    sensors: str
    kind: str
    process_noise: float | None
    wind_noise: float | None


@dataclass(frozen=True)
class NMPCOptions:
    """``[nmpc]`` of a spec (see :mod:`mavctl.controllers.nmpc`; choices in :data:`SCHEMA`).

    horizon : N [samples];  solver, qpsol, hessian : the NLP solver, sqpmethod's QP solver and Hessian;
    max_iterations : per step (1 = real-time iteration);  points_per_halfstroke, n_strips : the
    "averaged" wrench model's resolution;  attitude_bound : b [rad];  wrench_model, integrator,
    substeps : the prediction model;  soft_penalty : ρ [-];  rate_limits : per sample;
    tolerance : NLP tolerance [-];  jit : compile the NLP with the C compiler
    """

    horizon: int
    solver: str
    max_iterations: int
    points_per_halfstroke: int
    n_strips: int
    attitude_bound: float
    wrench_model: str
    integrator: str
    substeps: int
    qpsol: str
    hessian: str
    soft_penalty: float
    rate_limits: bool
    tolerance: float
    jit: bool


def _typed(cls, table: dict[str, Any]):
    """The frozen dataclass ``cls`` from a validated table (the schema's keys are its fields)."""
    return cls(**{f.name: table[f.name] for f in fields(cls)})


@dataclass(frozen=True)
class ControllerSpec:
    """A validated controller spec (see the module docstring; units as in the file)."""

    name: str
    type: str
    description: str
    time: str
    sample_wingbeats: int
    design_model: str
    integral_action: bool
    weights: Weights
    poles: PoleSpec
    mpc: MPCOptions
    nmpc: NMPCOptions
    path: str | None = None
    reference_filter_wingbeats: float = 0.0
    estimator: EstimatorOptions | None = None
    actuator_states: bool = False

    @property
    def discrete(self) -> bool:
        return self.time == "discrete"

    @property
    def plant_method(self) -> str:
        """The method of the design plant's A: the design model, except that a "floquet" design
        starts from the blade-element plant (the same strip model, whose averaged A the Floquet
        modes continue)."""
        return "blade-element" if self.design_model == "floquet" else self.design_model

    def axis(self, name: str) -> AxisSpec:
        return getattr(self.poles, name)


def _check_design_model(d: dict, path: str | Path) -> None:
    """design_model = "floquet" is a once-per-wingbeat discrete plant: the spec must sample once per beat."""
    if d["design_model"] != "floquet":
        return
    if d["type"] == "nmpc":
        raise SpecFileError(f"{path}: design_model: nmpc predicts with its own nonlinear averaged model; "
                            "\"floquet\" is for lqr, pole_placement and mpc (use \"analytical\" or \"blade-element\")")
    if d["time"] != "discrete" or d["sample_wingbeats"] != 1:
        raise SpecFileError(f"{path}: design_model = \"floquet\" is a discrete once-per-wingbeat plant: it needs "
                            f"time = \"discrete\" and sample_wingbeats = 1 (got time = {d['time']!r}, "
                            f"sample_wingbeats = {d['sample_wingbeats']})")


def parse_spec(data: dict, path: str | Path = "<spec>") -> ControllerSpec:
    """Validate a parsed spec (a dict) into a :class:`ControllerSpec`."""
    raw = dict(data)
    values = None
    if isinstance(raw.get("poles"), dict) and "values" in raw["poles"]:
        raw["poles"] = dict(raw["poles"])
        values = raw["poles"].pop("values")
    d = Validator(path, SpecFileError).table(raw, SCHEMA)
    if d["type"] in ("mpc", "nmpc") and d["reference_filter_wingbeats"] > 0:
        raise SpecFileError(f"{path}: reference_filter_wingbeats: {d['type']} previews the reference over its "
                            "horizon; a reference filter is for lqr and pole_placement (use 0)")
    if d["type"] in ("mpc", "nmpc") and d["time"] != "discrete":
        raise SpecFileError(f"{path}: time: {d['type']} works on the discrete plant; got {d['time']!r}")
    _check_design_model(d, path)
    if d["actuator_states"] and (d["type"] not in ("lqr", "lqg") or d["time"] != "discrete"):
        raise SpecFileError(f"{path}: actuator_states: the actuator-state design is for a discrete lqr or lqg "
                            f"(got type = {d['type']!r}, time = {d['time']!r})")
    estimator = _estimator_options(d, raw, path)
    poles = d["poles"]
    for axis in ("heave", "longitudinal", "lateral"):
        a = poles[axis]
        if a["natural_frequency"] is not None and a["settling_wingbeats"] is not None:
            raise SpecFileError(f"{path}: poles.{axis}: give natural_frequency or settling_wingbeats, not both")
    parsed = None
    if poles["placement"] == "direct":
        if values is None:
            raise SpecFileError(f"{path}: poles.values: placement = \"direct\" needs a list of [re, im] pairs "
                                "(units of the flap frequency n: per wingbeat)")
        parsed = tuple(_parse_poles(values, path))
    elif values is not None:
        raise SpecFileError(f"{path}: poles.values: given, but placement is {poles['placement']!r} (use \"direct\")")
    pole_spec = PoleSpec(placement=poles["placement"], values=parsed,
                         **{axis: _typed(AxisSpec, poles[axis]) for axis in ("heave", "longitudinal", "lateral")})
    return ControllerSpec(name=d["name"], type=d["type"], description=d["description"], time=d["time"],
                          sample_wingbeats=d["sample_wingbeats"], design_model=d["design_model"],
                          integral_action=d["integral_action"], weights=_typed(Weights, d["weights"]),
                          poles=pole_spec, mpc=_typed(MPCOptions, d["mpc"]), nmpc=_typed(NMPCOptions, d["nmpc"]),
                          path=str(path), reference_filter_wingbeats=float(d["reference_filter_wingbeats"]),
                          estimator=estimator, actuator_states=d["actuator_states"])


def _estimator_options(d: dict, raw: dict, path: str | Path) -> EstimatorOptions | None:
    """The ``[estimator]`` of an lqg spec (its sensor file must exist); an error for any other type."""
    if d["type"] != "lqg":
        if "estimator" in raw:
            raise SpecFileError(f"{path}: estimator: an [estimator] table belongs to type = \"lqg\" (got type = "
                                f"{d['type']!r}; to run another law on the estimate use verify --sensors)")
        return None
    e = d["estimator"]
    sensors = e["sensors"]
    if sensors != "default":
        where = Path(sensors) if Path(sensors).is_absolute() or path is None else Path(path).parent / sensors
        if not where.is_file():
            raise SpecFileError(f"{path}: estimator.sensors: no sensor file {str(where)!r} (a path relative to the "
                                "spec, or \"default\")")
        sensors = str(where)
    return EstimatorOptions(sensors=sensors, kind=e["kind"], process_noise=e["process_noise"],
                            wind_noise=e["wind_noise"])


def _parse_poles(values: Any, path) -> list[complex]:
    if not isinstance(values, list) or not values:
        raise SpecFileError(f"{path}: poles.values: expected a list of [re, im] pairs, got {values!r}")
    out = []
    for k, v in enumerate(values):
        if (not isinstance(v, list) or len(v) != 2
                or not all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in v)):
            raise SpecFileError(f"{path}: poles.values[{k}]: expected [re, im] with finite numbers, got {v!r}")
        out.append(complex(v[0], v[1]))
    return out


def load_spec(spec: str | Path) -> ControllerSpec:
    """Load a controller spec by bundled name (``"lqr"``) or by path."""
    if isinstance(spec, ControllerSpec):
        return spec
    path = _files.resolve(spec, "controllers", SpecFileError)
    return parse_spec(_files.read_toml(path, SpecFileError), path)


def bundled_specs() -> list[str]:
    return _files.bundled_names("controllers")
