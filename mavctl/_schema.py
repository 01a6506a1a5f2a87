"""A small declarative validator for mavctl's TOML files.

A schema is a dict of key -> field.  Validation walks the parsed TOML once, converts
every quantity to SI, and raises one error naming the file, the key, the value and what
is allowed.  Vehicle files, controller specs and scenario files all use it.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from .errors import MavctlError

#: Radians per degree.
DEG: float = math.pi / 180.0

#: unit name -> factor to SI, per kind of quantity
UNITS: dict[str, dict[str, float]] = {
    "mass": {"kg": 1.0, "g": 1e-3, "mg": 1e-6},
    "length": {"m": 1.0, "cm": 1e-2, "mm": 1e-3, "um": 1e-6},
    "angle": {"rad": 1.0, "deg": DEG},
    "inertia": {"kg*m^2": 1.0, "N*m*s^2": 1.0, "g*cm^2": 1e-7, "g*mm^2": 1e-9},
    "frequency": {"Hz": 1.0},
    "density": {"kg/m^3": 1.0},
    "acceleration": {"m/s^2": 1.0},
    "speed": {"m/s": 1.0},
    "angular_rate": {"rad/s": 1.0, "deg/s": DEG},
    "time": {"s": 1.0, "ms": 1e-3},
    "frequency_rate": {"Hz/s": 1.0},
    "per_second": {"1/s": 1.0},
    # sensor noise (mavctl.sensors): white-noise densities and bias random walks
    "rate_noise_density": {"rad/s/sqrt(Hz)": 1.0, "deg/s/sqrt(Hz)": DEG},
    "acceleration_noise_density": {"m/s^2/sqrt(Hz)": 1.0, "ug/sqrt(Hz)": 9.81e-6},
    "rate_random_walk": {"rad/s/sqrt(s)": 1.0, "deg/s/sqrt(s)": DEG},
    "acceleration_random_walk": {"m/s^2/sqrt(s)": 1.0},
}


@dataclass(frozen=True)
class Quantity:
    """A dimensional value written ``{ value = 1.5, unit = "mm" }``; converted to SI.

    ``extra_units`` maps further unit names to functions of the context dict (values
    already read), e.g. ``"body_length"`` for a length given as a fraction of the body.
    ``check(value_si)`` returns an error text (what is allowed) or None.
    """

    kind: str
    required: bool = True
    default: float | None = None  # SI
    check: Callable[[float], str | None] | None = None
    extra_units: dict[str, Callable[[dict], float]] = field(default_factory=dict)
    doc: str = ""


@dataclass(frozen=True)
class Number:
    """A dimensionless number written bare (``r1 = 0.49``)."""

    required: bool = True
    default: float | None = None
    check: Callable[[float], str | None] | None = None
    integer: bool = False
    doc: str = ""


@dataclass(frozen=True)
class String:
    """A string, one of ``choices`` (if given); ``check(value)`` returns what is allowed or None."""

    required: bool = True
    default: str | None = None
    choices: tuple[str, ...] | None = None
    check: Callable[[str], str | None] | None = None
    doc: str = ""


@dataclass(frozen=True)
class StringList:
    """A list of strings, each one of ``choices`` (if given), without repeats."""

    required: bool = True
    default: tuple[str, ...] | None = None
    choices: tuple[str, ...] | None = None
    min_length: int = 0
    doc: str = ""


@dataclass(frozen=True)
class NumberList:
    """A list of finite numbers (each checked by ``check``), at least ``min_length`` long."""

    required: bool = True
    default: tuple[float, ...] | None = None
    check: Callable[[float], str | None] | None = None
    min_length: int = 1
    doc: str = ""


@dataclass(frozen=True)
class Bool:
    required: bool = True
    default: bool | None = None
    doc: str = ""


@dataclass(frozen=True)
class Table:
    """A sub-table with its own schema.  ``open_keys``: any key allowed, each validated by ``item``."""

    schema: dict[str, Any] = field(default_factory=dict)
    required: bool = True
    item: Any = None
    doc: str = ""


def positive(x: float) -> str | None:
    return None if x > 0 else "must be > 0"


def nonnegative(x: float) -> str | None:
    return None if x >= 0 else "must be >= 0"


def in_range(lo: float, hi: float, *, lo_open=False, hi_open=False, unit: str = "", scale: float = 1.0):
    """A check for lo <(=) x <(=) hi; bounds shown in ``unit`` (value_si / scale)."""

    def check(x: float) -> str | None:
        ok_lo = x > lo if lo_open else x >= lo
        ok_hi = x < hi if hi_open else x <= hi
        if ok_lo and ok_hi:
            return None
        left = "(" if lo_open else "["
        right = ")" if hi_open else "]"
        return f"must be in {left}{lo / scale:g}, {hi / scale:g}{right}{(' ' + unit) if unit else ''}"

    return check


#: what :func:`identifier` allows
IDENTIFIER_RULE = "letters, digits, _ and -, starting with a letter, at most 64 characters"
_IDENTIFIER = re.compile(r"[A-Za-z][A-Za-z0-9_-]{0,63}")


def identifier(s: str) -> str | None:
    """A check for names that become file names and python-control system names."""
    return None if _IDENTIFIER.fullmatch(s) else f"is not allowed (allowed: {IDENTIFIER_RULE})"


#: the longest quoted value in an error message [characters]
SHOWN_LENGTH = 80


def shown(value: Any, limit: int = SHOWN_LENGTH) -> str:
    """``repr(value)`` for an error message, cut to about ``limit`` characters (its full length said)."""
    return shown_text(repr(value), limit)


def shown_text(text: str, limit: int = SHOWN_LENGTH) -> str:
    """Free text (an exception's message, a path) cut like :func:`shown`, without quotes."""
    text = str(text)
    if len(text) <= limit:
        return text
    return f"{text[:limit - 24]}… ({len(text)} characters)"


def plain_text(s: str) -> str:
    r"""``s`` for a matplotlib text element, shown literally: every ``$`` becomes ``\$``, so that no
    pair of dollars switches on mathtext (and a lone one cannot fail to parse).  Outside ``$…$``
    mathtext has no other specials (matplotlib turns ``\$`` back into ``$``); with
    ``text.usetex`` on, TeX's specials would need escaping too — the report does not use it."""
    return s.replace("$", r"\$")


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


class Validator:
    """Validates one parsed file; ``error`` is the exception type to raise."""

    def __init__(self, path: Path | str, error: type[MavctlError]):
        self.path = str(path)
        self.error = error

    def fail(self, key: str, message: str) -> None:
        raise self.error(f"{self.path}: {key}: {message}")

    def table(self, data: Any, schema: dict[str, Any], prefix: str = "", context: dict | None = None) -> dict:
        """Validate ``data`` against ``schema``; return a dict of SI values (nested for tables)."""
        where = prefix or "top level"
        if not isinstance(data, dict):
            self.fail(prefix or "file", f"expected a table, got {type(data).__name__} {shown(data)}")
        unknown = sorted(set(data) - set(schema))
        if unknown:
            allowed = ", ".join(schema) or "none"
            self.fail(_join(prefix, unknown[0]), f"unknown key in {where} (allowed: {allowed})")
        out: dict[str, Any] = {}
        ctx = context if context is not None else {}
        for key, spec in schema.items():
            name = _join(prefix, key)
            if key not in data:
                if getattr(spec, "required", True):
                    self.fail(name, "missing required key")
                if isinstance(spec, Table):
                    # an absent optional table: its defaults, or None if it has required keys
                    has_required = any(getattr(f, "required", True) and not isinstance(f, Table)
                                       for f in spec.schema.values())
                    if spec.item is not None:
                        out[key] = {}
                    else:
                        out[key] = None if has_required else self.table({}, spec.schema, name, {})
                else:
                    out[key] = spec.default
                ctx[name] = out[key]
                continue
            out[key] = self.value(data[key], spec, name, ctx)
            ctx[name] = out[key]
        return out

    def value(self, raw: Any, spec: Any, name: str, ctx: dict) -> Any:
        if isinstance(spec, Table):
            if spec.item is None:
                return self.table(raw, spec.schema, name, {})
            if not isinstance(raw, dict):
                self.fail(name, f"expected a table, got {type(raw).__name__} {shown(raw)}")
            return {k: self.value(v, spec.item, _join(name, k), ctx) for k, v in raw.items()}
        if isinstance(spec, Quantity):
            return self.quantity(raw, spec, name, ctx)
        if isinstance(spec, Number):
            if not _is_number(raw):
                self.fail(name, f"expected a number, got {type(raw).__name__} {shown(raw)}")
            if spec.integer and not isinstance(raw, int):
                self.fail(name, f"expected a whole number, got {shown(raw)}")
            value = float(raw) if not spec.integer else int(raw)
            self._finite_and_check(value, spec.check, name, shown(raw))
            return value
        if isinstance(spec, String):
            if not isinstance(raw, str):
                self.fail(name, f"expected a string, got {type(raw).__name__} {shown(raw)}")
            if spec.choices is not None and raw not in spec.choices:
                self.fail(name, f"{shown(raw)} is not allowed (allowed: {', '.join(spec.choices)})")
            if spec.check is not None:
                problem = spec.check(raw)
                if problem:
                    self.fail(name, f"{shown(raw)} {problem}")
            return raw
        if isinstance(spec, StringList):
            if not isinstance(raw, list) or not all(isinstance(x, str) for x in raw):
                self.fail(name, f"expected a list of strings, got {shown(raw)}")
            if spec.choices is not None:
                for x in raw:
                    if x not in spec.choices:
                        self.fail(name, f"{shown(x)} is not allowed (allowed: {', '.join(spec.choices)})")
            if len(set(raw)) != len(raw):
                self.fail(name, f"{shown(raw)} names an entry twice")
            if len(raw) < spec.min_length:
                self.fail(name, f"needs at least {spec.min_length} entries, got {len(raw)}")
            return tuple(raw)
        if isinstance(spec, NumberList):
            if not isinstance(raw, list) or not all(_is_number(x) for x in raw):
                self.fail(name, f"expected a list of numbers, got {shown(raw)}")
            if len(raw) < spec.min_length:
                self.fail(name, f"needs at least {spec.min_length} numbers, got {len(raw)}")
            for k, x in enumerate(raw):
                self._finite_and_check(float(x), spec.check, f"{name}[{k}]", shown(x))
            return tuple(float(x) for x in raw)
        if isinstance(spec, Bool):
            if not isinstance(raw, bool):
                self.fail(name, f"expected true or false, got {shown(raw)}")
            return raw
        raise TypeError(f"bad schema entry for {name}: {spec!r}")  # programming error

    def quantity(self, raw: Any, spec: Quantity, name: str, ctx: dict) -> float:
        units = UNITS[spec.kind]
        allowed = ", ".join([*units, *spec.extra_units])
        if not isinstance(raw, dict) or set(raw) != {"value", "unit"}:
            self.fail(name, f"expected {{ value = <number>, unit = \"<unit>\" }} with unit one of {allowed}; got {shown(raw)}")
        value, unit = raw["value"], raw["unit"]
        if not _is_number(value):
            self.fail(name, f"value: expected a number, got {type(value).__name__} {shown(value)}")
        if not isinstance(unit, str) or (unit not in units and unit not in spec.extra_units):
            self.fail(name, f"unit {shown(unit)} is not allowed for a {spec.kind} (allowed: {allowed})")
        if unit in units:
            si = float(value) * units[unit]
        else:
            si = float(value) * spec.extra_units[unit](ctx)
        self._finite_and_check(si, spec.check, name, f"{shown(value)} {unit}")
        return si

    def _finite_and_check(self, value: float, check, name: str, shown: str) -> None:
        if not math.isfinite(value):
            self.fail(name, f"{shown} is not a finite number")
        if check is not None:
            problem = check(value)
            if problem:
                self.fail(name, f"{shown} {problem}")


def _join(prefix: str, key: str) -> str:
    return f"{prefix}.{key}" if prefix else key
