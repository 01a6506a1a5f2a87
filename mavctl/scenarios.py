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

from ._schema import UNITS, Number, Quantity, String, Validator, in_range, nonnegative, positive
from . import _files
from .errors import SpecFileError
from .scales import DEG
from .scenario_kinds import (KINDS, SCENARIO_KINDS, Criteria, GustScenario, HeadingStepScenario,
                             InitialScenario, ModeScenario, PositionStepScenario, Scaled, Scenario,
                             TurbulenceScenario, WindStepScenario, mode_perturbation)
from .signals import STATES
from .turbulence import dryden_turbulence

__all__ = ["KINDS", "SCENARIO_KINDS", "Criteria", "GustScenario", "HeadingStepScenario", "InitialScenario",
           "ModeScenario", "PositionStepScenario", "Scaled", "Scenario", "TurbulenceScenario", "WindStepScenario",
           "dryden_turbulence", "load_scenarios", "mode_perturbation", "parse_scenarios"]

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
        cls = SCENARIO_KINDS[d["kind"]]
        values = {**d, **vals, "direction": direction}
        for key in cls.needs:
            if values.get(key) is None:
                v.fail(f"{where}.{key}", f"missing: a '{cls.kind}' scenario needs {', '.join(cls.needs)}")
        if "start_beat" in cls.takes and d["start_beat"] >= d["beats"]:
            v.fail(f"{where}.start_beat", f"{d['start_beat']} is not before the end of the run ({d['beats']} beats)")
        settle = crit["settle_wingbeats"] if cls.settles_by_default or "settle_wingbeats" in crit_raw else None
        criteria = Criteria(attitude_limit=crit["attitude_limit"], settle_wingbeats=settle,
                            settle_tolerance=crit["settle_tolerance"],
                            max_saturation_fraction=crit["max_saturation_fraction"],
                            input_excess=crit["input_excess"])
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
