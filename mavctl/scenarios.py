"""Closed-loop test scenarios: named, parametrised, stored in TOML, seeded.

A scenario file holds ``[[scenario]]`` entries (schema in the README, "Scenario
files"); each entry's ``kind`` selects one of the classes of
:mod:`mavctl.scenario_kinds` (re-exported here), which declares the keys it needs and
takes.  Lengths may be given in m or in wing lengths (``unit = "R"``); speeds in m/s or
as a fraction of the mean flapping speed U = 2ΦnR r̂2 (``unit = "U"``), so a scenario
means the same thing for a fruit fly and a hawkmoth.  Criteria (pass/fail) have defaults
and may be overridden per scenario.  Keys a kind does not use are accepted and ignored.
"""

from __future__ import annotations

import math
from dataclasses import replace
from importlib import resources
from pathlib import Path
from typing import Any

from ._schema import (UNITS, Number, Quantity, String, Validator, identifier, in_range, nonnegative, positive,
                      shown)
from . import _files
from .errors import SpecFileError
from . import scenario_kinds
from .scenario_kinds import (SETTLING_CRITERIA, value_and_unit, Criteria, GustScenario, HeadingStepScenario,
                             InitialScenario, ModeScenario, PositionStepScenario, Scaled, Scenario,
                             TurbulenceScenario, WindStepScenario, mode_perturbation)
from .scenario_trajectory import TRACKING_CRITERIA, TrajectoryScenario, parse_trajectory
from .signals import STATES
from .turbulence import TAU_RANGE, dryden_turbulence

__all__ = ["KINDS", "SCENARIO_KINDS", "Criteria", "GustScenario", "HeadingStepScenario", "InitialScenario",
           "ModeScenario", "PositionStepScenario", "Scaled", "Scenario", "TrajectoryScenario", "TurbulenceScenario", "WindStepScenario",
           "dryden_turbulence", "load_scenarios", "mode_perturbation", "parse_scenarios"]

#: every scenario kind by file ``kind``: those of :mod:`mavctl.scenario_kinds`, then the trajectory
SCENARIO_KINDS: dict[str, type[Scenario]] = {**scenario_kinds.SCENARIO_KINDS, TrajectoryScenario.kind: TrajectoryScenario}
KINDS: tuple[str, ...] = tuple(SCENARIO_KINDS)

# -- files -------------------------------------------------------------------------------

_DEFAULT = Criteria()
#: the criteria keys of a ``[criteria]`` table, defaults from :class:`Criteria`
_CRITERIA = {
    "attitude_limit": Quantity("angle", required=False, default=_DEFAULT.attitude_limit, check=positive),
    "overshoot_limit": Number(required=False, default=_DEFAULT.overshoot_limit, check=nonnegative),
    "settle_wingbeats": Number(required=False, default=_DEFAULT.settle_wingbeats, check=positive),
    "settle_seconds": Number(required=False, default=_DEFAULT.settle_seconds, check=positive),
    "settle_tolerance": Number(required=False, default=_DEFAULT.settle_tolerance, check=positive),
    "max_final_error": Number(required=False, default=_DEFAULT.max_final_error, check=positive),
    "max_final_position_error": Number(required=False, default=_DEFAULT.max_final_position_error,
                                       check=positive),
    "max_peak_input": Number(required=False, default=_DEFAULT.max_peak_input, check=positive),
    "max_rms_input": Number(required=False, default=_DEFAULT.max_rms_input, check=positive),
    "max_input_rate": Number(required=False, default=_DEFAULT.max_input_rate, check=positive),
    "max_saturation_fraction": Number(required=False, default=_DEFAULT.max_saturation_fraction,
                                      check=in_range(0.0, 1.0)),
    "input_excess": Number(required=False, default=_DEFAULT.input_excess, check=nonnegative),
    "max_fallback_share": Number(required=False, default=_DEFAULT.max_fallback_share, check=in_range(0.0, 1.0)),
    "max_rms_tracking_error": Number(required=False, default=_DEFAULT.max_rms_tracking_error, check=positive),
    "max_peak_tracking_error": Number(required=False, default=_DEFAULT.max_peak_tracking_error, check=positive),
}

_SCENARIO_KEYS = {
    "name": String(check=identifier),
    "kind": String(choices=KINDS),
    "description": String(required=False, default=""),
    "beats": Number(integer=True, check=in_range(1, 100000)),
    "state": String(required=False, default=None, choices=STATES),
    "mode": Number(required=False, default=None, integer=True, check=in_range(1, 6)),
    "axis": String(required=False, default=None, choices=("x", "y", "z")),
    "start_beat": Number(required=False, default=10, integer=True, check=in_range(0, 100000)),
    "duration_beats": Number(required=False, default=20.0, check=in_range(0.5, 100000)),
    "correlation_beats": Number(required=False, default=20.0, check=in_range(*TAU_RANGE)),
    "seed": Number(required=False, default=0, integer=True, check=in_range(0, 2**63 - 1)),
    "score_from_beat": Number(required=False, default=None, integer=True, check=in_range(0, 100000)),
}

#: the kind of quantity of each state: a perturbation of it is given in that kind's units
STATE_QUANTITIES: dict[str, str] = {
    **dict.fromkeys(("u", "v", "w"), "speed"), **dict.fromkeys(("p", "q", "r"), "angular_rate"),
    **dict.fromkeys(("phi_b", "theta_b", "psi_b"), "angle"), **dict.fromkeys(("x", "y", "z"), "length")}
#: units relative to the vehicle: speeds × U, lengths × R
_RELATIVE = {"length": "R", "speed": "U"}
#: largest |value| of a scaled key, per kind of quantity: in the relative unit (× U, × R) for speeds and
#: lengths, else SI; with the unit shown in the message
_BOUNDS: dict[str, tuple[float, str]] = {"speed": (10.0, "U"), "length": (1e4, "R"), "angle": (math.pi / 2, "rad"),
                                         "heading": (math.pi, "rad"), "angular_rate": (1e4, "rad/s"),
                                         "ratio": (1.0, "-")}
#: rough largest U [m/s] and R [m] of a vehicle, to bound a speed or length given in SI
_SI_SCALE = {"speed": 10.0, "length": 0.2}


def _quantity_of(key: str, d: dict[str, Any]) -> str:
    """The kind of quantity of the scaled ``key`` of a scenario entry ``d`` (its plain keys, validated)."""
    if key == "speed":
        return "speed"
    if key == "distance":
        return "length"
    if d["kind"] == "initial":
        return STATE_QUANTITIES.get(d["state"], "angle") if d["state"] else "angle"
    if d["kind"] == "mode":
        return "ratio" if d["mode"] == 3 else "angle"       # mode 3: w/U; else the mode's attitude angle
    return "heading" if d["kind"] == "heading_step" else "angle"


def _parse_scaled(v: Validator, raw: Any, name: str, quantity: str) -> Scaled:
    """A ``{ value, unit }`` of the given kind of quantity (:func:`_quantity_of`), bounded by :data:`_BOUNDS`."""
    kind = {"heading": "angle", "ratio": None}.get(quantity, quantity)
    allowed: dict[str, tuple[float, str]] = {u: (f, "SI") for u, f in UNITS[kind].items()} if kind else {}
    if kind in _RELATIVE:
        allowed[_RELATIVE[kind]] = (1.0, _RELATIVE[kind])
    if quantity == "ratio":
        allowed["-"] = (1.0, "SI")
    what = {"ratio": "w/U (mode 3)", "heading": "an angle", "angle": "an angle", "angular_rate": "an angular rate",
            "speed": "a speed", "length": "a length"}[quantity]
    value, unit = value_and_unit(v, raw, name, allowed, what)
    factor, rel = allowed[unit]
    limit, shown_unit = _BOUNDS[quantity]
    relative = abs(value) * factor / (_SI_SCALE[kind] if rel == "SI" and kind in _SI_SCALE else 1.0)
    if relative > limit:
        v.fail(name, f"{shown(value)} {unit} is out of range: its size must be at most {limit:g} {shown_unit}"
                     + (f" (about {limit * _SI_SCALE[kind]:g} {'m/s' if kind == 'speed' else 'm'})"
                        if kind in _SI_SCALE else ""))
    return Scaled(float(value) * factor, rel)


_SCALED_KEYS = ("amplitude", "distance", "speed")
_EXTRA_KEYS = (*_SCALED_KEYS, "direction", "criteria", "trajectory")


def _table_with_extras(v: Validator, raw: dict, where: str) -> dict:
    """The scenario's plain keys; an unknown key's message lists every key a scenario may have."""
    unknown = sorted(set(raw) - set(_SCENARIO_KEYS))
    if unknown:
        v.fail(f"{where}.{unknown[0]}",
               f"unknown key in {where} (allowed: {', '.join([*_SCENARIO_KEYS, *_EXTRA_KEYS])})")
    return v.table(raw, _SCENARIO_KEYS, where)


def parse_scenarios(data: dict, path: str | Path = "<scenarios>") -> list[Scenario]:
    """Validate a parsed scenario file into a list of scenarios (one :class:`Scenario`
    subclass per kind)."""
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
        trajectory = raw.pop("trajectory", None)
        d = _table_with_extras(v, raw, where)
        where = f"scenario '{d['name']}'"
        if d["name"] in names:
            v.fail(where, "name used twice")
        names.add(d["name"])
        crit = v.table(crit_raw, {k: replace(s, default=defaults[k]) for k, s in _CRITERIA.items()},
                       f"{where}.criteria")
        vals = {k: _parse_scaled(v, val, f"{where}.{k}", _quantity_of(k, d)) for k, val in scaled.items()}
        if direction is not None:
            if (not isinstance(direction, list) or len(direction) != 3
                    or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in direction)
                    or not all(math.isfinite(x) for x in direction) or math.hypot(*direction) == 0):
                v.fail(f"{where}.direction", f"expected three finite numbers, not all zero (world x, y, z); got {direction!r}")
            direction = tuple(float(x) for x in direction)
        cls = SCENARIO_KINDS[d["kind"]]
        if trajectory is not None and cls is not TrajectoryScenario:
            v.fail(f"{where}.trajectory", f"only a 'trajectory' scenario takes a trajectory table, not a '{cls.kind}'")
        path = parse_trajectory(v, trajectory, f"{where}.trajectory") if cls is TrajectoryScenario else None
        values = {**d, **vals, "direction": direction, "path": path}
        for key in cls.needs:
            if values.get(key) is None:
                v.fail(f"{where}.{key}", f"missing: a '{cls.kind}' scenario needs {', '.join(cls.needs)}")
        if "start_beat" in cls.takes and d["start_beat"] >= d["beats"]:
            v.fail(f"{where}.start_beat", f"{d['start_beat']} is not before the end of the run ({d['beats']} beats)")
        if "score_from_beat" in cls.takes and (d["score_from_beat"] or 0) >= d["beats"]:
            v.fail(f"{where}.score_from_beat", f"{d['score_from_beat']} is not before the end of the run "
                                               f"({d['beats']} beats)")
        # a kind that does not settle (turbulence) is held to the settling criteria only where its own table asks;
        # only a trajectory has a tracking error
        criteria = Criteria(**{k: (None if (k in SETTLING_CRITERIA and not cls.settles_by_default and k not in crit_raw)
                                   or (k in TRACKING_CRITERIA and cls is not TrajectoryScenario) else crit[k])
                               for k in _CRITERIA})
        common = {"name": d["name"], "beats": d["beats"], "description": d["description"], "criteria": criteria}
        out.append(cls.from_table(common, values))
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
