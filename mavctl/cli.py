"""The ``mavctl`` command line: a thin layer over the library.

Every command validates its input through the library; a :class:`MavctlError` (bad
file, impossible request) becomes one line on stderr and exit status 2.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import Any, Sequence

import numpy as np

from . import __version__
from .errors import MavctlError


class _Parser(argparse.ArgumentParser):
    """argparse that reports a usage error as one line and exit status 2."""

    def error(self, message: str) -> None:  # noqa: D401 - argparse API
        sys.stderr.write(f"{self.prog}: error: {message} (see {self.prog} --help)\n")
        sys.exit(2)


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (np.floating, np.integer)):
        return obj.item()
    if isinstance(obj, complex):
        return [obj.real, obj.imag]
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def _finite(obj: Any) -> Any:
    """Replace NaN/inf (not JSON) by None."""
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    return obj


def print_json(data: dict) -> None:
    print(json.dumps(_finite(json.loads(json.dumps(data, default=_json_default))), indent=2))


# -- analyze --------------------------------------------------------------------------

def _fmt_complex(z: complex, digits: int = 3) -> str:
    if z.imag == 0:
        return f"{z.real:.{digits}g}"
    return f"{z.real:.{digits}g} ± {abs(z.imag):.{digits}g}i"


def format_analysis(result) -> str:
    from . import paper

    v = result.vehicle
    ref = paper.TABLE_III.get(v.name)
    ref4 = paper.TABLE_IV.get(v.name)
    lines = [f"{v.name}: {v.label}", f"method: {result.method}", f"source: {v.source}", "",
             "Stability derivatives (hover)"]
    head = f"  {'':5} {'nondim':>9} " + (f"{'paper':>7} " if ref else "") + f"{'dimensional':>12}  unit"
    lines.append(head)
    from .analysis import DERIVATIVE_UNITS
    for k, nd in result.nondimensional.items():
        row = f"  {k:5} {nd:9.3f} " + (f"{ref[k]:7.2f} " if ref else "")
        row += f"{result.derivatives.as_dict()[k]:12.4e}  {DERIVATIVE_UNITS[k]}"
        lines.append(row)
    for key, label in (("lift_over_weight", "mean lift / weight"),):
        if key in result.extra:
            lines.append(f"  {label}: {result.extra[key]:.4f}")
    lines += ["", "Modes (λ in 1/s; λ/n per wingbeat)"]
    lines.append(f"  {'#':>2} {'subsystem':12} {'λ':>20} {'λ/n':>18} " + (f"{'paper λ':>18} " if ref4 else "")
                 + f"{'kind':12} {'stable':6} {'t_half/t_double':>15} {'period':>9}")
    for m in result.modes:
        t = m.time_to_half if m.stable else m.time_to_double
        num = "-" if m.number is None else str(m.number)
        row = f"  {num:>2} {m.subsystem:12} {_fmt_complex(m.eigenvalue, 4):>20} {_fmt_complex(m.eigenvalue_nondimensional):>18} "
        if ref4:
            row += f"{_fmt_complex(ref4[m.number], 4) if m.number in ref4 else '':>18} "
        row += f"{m.kind:12} {'yes' if m.stable else 'NO':6} "
        row += f"{(f'{t:.4g} s' if t is not None else '-'):>15} {(f'{m.period:.4g} s' if m.period else '-'):>9}"
        lines.append(row)
    return "\n".join(lines)


def _cmd_analyze(args: argparse.Namespace) -> int:
    from .analysis import analyze

    result = analyze(args.plant, method=args.method)
    if args.json:
        print_json(result.to_dict())
    else:
        print(format_analysis(result))
    return 0


# -- parser ---------------------------------------------------------------------------

def build_parser() -> argparse.ArgumentParser:
    from .analysis import METHODS

    parser = _Parser(prog="mavctl", description=(
        "Hover controller design for flapping-wing micro air vehicles: flapping damping "
        "(Cheng & Deng 2011), linear hover dynamics and modes."))
    parser.add_argument("--version", action="version", version=f"mavctl {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True

    p = sub.add_parser("analyze", help="stability derivatives, hover A matrices and natural modes of a vehicle",
                       description="Stability derivatives, linearised hover A matrices (eq. 27) and the natural "
                                   "modes of a vehicle (the paper's Tables III-V).")
    p.add_argument("plant", metavar="PLANT", help="bundled vehicle name (e.g. fruit_fly) or path to a vehicle TOML file")
    p.add_argument("--method", choices=METHODS, default="analytical",
                   help="how the derivatives are computed: analytical = the paper's closed forms (default)")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of tables")
    p.set_defaults(func=_cmd_analyze)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except MavctlError as exc:
        sys.stderr.write(f"mavctl {args.command}: error: {exc}\n")
        return 2
    except BrokenPipeError:  # output piped into e.g. `head`
        sys.stderr.close()
        return 0
    except KeyboardInterrupt:
        sys.stderr.write("mavctl: interrupted\n")
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
