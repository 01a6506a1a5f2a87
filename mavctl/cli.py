"""The ``mavctl`` command line: a thin layer over the library.

Every command validates its input through the library; a :class:`MavctlError` (bad
file, impossible request) becomes one line on stderr and exit status 2.  The tables use
the shared formatters of :mod:`mavctl.formatting`.

The command handlers import the pipeline modules they need (trim, analysis, plant,
controllers, verification, report) when they run: those pull in CasADi, python-control
and matplotlib, and ``mavctl --help`` or a bad argument should not wait for them.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from typing import Any, Sequence

import numpy as np

from . import __version__
from .errors import ArgumentError, MavctlError
from .formatting import (format_analysis, format_design, format_floquet, format_periodic_trim, format_plant,
                         format_trim, format_verification)
from .signals import FIDELITIES, METHODS
from .vehicle import bundled_vehicles, load_vehicle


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

def warn(lines: Sequence[str]) -> None:
    """Print each warning as one line on stderr (stdout stays clean for --json)."""
    for line in lines:
        sys.stderr.write(f"mavctl: warning: {line}\n")


def _cmd_analyze(args: argparse.Namespace) -> int:
    from .analysis import analyze

    result = analyze(args.plant, method=args.method, neglect_base_translation=args.neglect_base_translation,
                     trimmed=args.trimmed)
    data = result.to_dict()
    floquet = None
    if args.floquet:
        from .floquet import floquet_analysis

        floquet = floquet_analysis(result.vehicle)
        data.update(floquet.to_dict())
        warn(floquet.warnings)
    if args.json:
        print_json(data)
    else:
        print(format_analysis(result) + ("" if floquet is None else "\n\n" + format_floquet(floquet)))
    return 0


# -- trim -----------------------------------------------------------------------------

def _cmd_trim(args: argparse.Namespace) -> int:
    from .trim import trim

    vehicle = load_vehicle(args.plant)
    if args.periodic:
        if args.variable is not None:
            raise ArgumentError("--periodic solves the vehicle file's [trim] variable; drop --variable "
                                "or change the file's [trim] table")
        from .periodic import periodic_trim

        pt = periodic_trim(vehicle)
        if args.json:
            print_json({"plant": vehicle.name, **pt.to_dict()})
        else:
            print(format_periodic_trim(pt))
        return 0
    result = trim(vehicle, variable=args.variable)
    data = {"plant": vehicle.name, **result.to_dict()}
    if args.json:
        print_json(data)
        return 0
    print(format_trim(vehicle.name, result))
    return 0


# -- plant ----------------------------------------------------------------------------

def _floquet_check(plant) -> None:
    """Warn (stderr) where the averaged modes of ``plant``'s vehicle disagree with its Floquet modes."""
    from .floquet import floquet_analysis

    warn(floquet_analysis(plant).warnings)


def _cmd_plant(args: argparse.Namespace) -> int:
    from .plant import build_plant, dominant_control_derivatives

    inputs = tuple(args.inputs.split(",")) if args.inputs else None
    plant = build_plant(args.plant, method=args.method, inputs=inputs)
    data = plant.to_dict(discrete=args.discrete, input_delay=args.input_delay)
    if args.floquet_check:
        _floquet_check(plant)
    if args.json:
        print_json(data)
        return 0
    print(format_plant(plant, data, dominant_control_derivatives(plant), discrete=args.discrete))
    return 0


# -- design ---------------------------------------------------------------------------

def _cmd_design(args: argparse.Namespace) -> int:
    from .controllers import design_for

    controller = design_for(args.plant, args.spec)
    data = controller.to_dict()
    if args.floquet_check:
        _floquet_check(controller.plant)
    if args.json:
        print_json(data)
        return 0
    print(format_design(controller, data))
    return 0


# -- verify ---------------------------------------------------------------------------

def _parse_fidelities(text: str) -> tuple[str, ...]:
    if text == "all":
        return FIDELITIES
    out = tuple(t.strip() for t in text.split(",") if t.strip())
    for f in out:
        if f not in FIDELITIES:
            raise ArgumentError(f"--fidelity: {f!r} is not known (allowed: {', '.join(FIDELITIES)}, all)")
    if not out:
        raise ArgumentError("--fidelity: give at least one fidelity")
    return out


def _select_scenarios(file: str | None, names: list[str] | None):
    from .scenarios import load_scenarios

    scenarios = load_scenarios(file)
    if not names:
        return scenarios
    known = {s.name: s for s in scenarios}
    missing = [n for n in names if n not in known]
    if missing:
        raise ArgumentError(f"--scenario: {missing[0]!r} is not in the scenario file (has: {', '.join(known)})")
    return [known[n] for n in names]


def _cmd_verify(args: argparse.Namespace) -> int:
    from .closed_loop import SimulationOptions
    from .controllers import design_for
    from .verify import verify

    fidelities = _parse_fidelities(args.fidelity)
    scenarios = _select_scenarios(args.scenarios, args.scenario)
    if args.sensor_noise < 0:
        raise ArgumentError(f"--sensor-noise must be >= 0, got {args.sensor_noise}")
    if args.monte_carlo < 0:
        raise ArgumentError(f"--monte-carlo must be >= 0, got {args.monte_carlo}")
    options = SimulationOptions(input_delay=args.input_delay, sensor_noise=args.sensor_noise, seed=args.seed)
    controller = design_for(args.plant, args.spec)
    result = verify(controller, scenarios, fidelities, options, margins=not args.no_margins,
                    monte_carlo_samples=args.monte_carlo, spread=args.spread, workers=args.workers,
                    scheduler=args.scheduler, progress=not args.json and sys.stderr.isatty())
    if args.json:
        print_json(result.to_dict())
    else:
        print(format_verification(result))
    return 0 if result.passed else 1


# -- report ---------------------------------------------------------------------------

def _cmd_report(args: argparse.Namespace) -> int:
    from .report import write_report

    if args.all and args.plant:
        raise ArgumentError("give a PLANT or --all, not both")
    if not args.all and not args.plant:
        raise ArgumentError("give a PLANT (bundled name or vehicle file) or --all")
    if args.all and args.output:
        raise ArgumentError("-o/--output names one file; with --all the reports go to reports/<plant>.pdf")
    if args.monte_carlo < 0:
        raise ArgumentError(f"--monte-carlo must be >= 0, got {args.monte_carlo}")
    fidelities = _parse_fidelities(args.fidelity)
    plants = bundled_vehicles() if args.all else [args.plant]
    progress = sys.stderr.isatty() and not args.quiet
    for plant in plants:
        start = time.perf_counter()
        if progress:
            sys.stderr.write(f"mavctl report: {plant} ...\n")
        path = write_report(plant, specs=args.controller, path=args.output, fidelities=fidelities,
                            monte_carlo_samples=args.monte_carlo, progress=progress)
        print(f"{path}  ({time.perf_counter() - start:.1f} s)")
    return 0


# -- parser ---------------------------------------------------------------------------

def _plant_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument("plant", metavar="PLANT", help="bundled vehicle name or path to a vehicle TOML file")


def _add_analyze(sub) -> None:
    p = sub.add_parser("analyze", help="stability derivatives, hover A matrices and natural modes of a vehicle",
                       description="Stability derivatives, linearized hover A matrices (eq. 27) and the natural "
                                   "modes of a vehicle (the paper's Tables III-V).")
    p.add_argument("plant", metavar="PLANT", help="bundled vehicle name (e.g. fruit_fly) or path to a vehicle TOML file")
    p.add_argument("--method", choices=METHODS, default="analytical",
                   help="how the derivatives are computed: analytical = the paper's closed forms (default)")
    p.add_argument("--neglect-base-translation", action="store_true",
                   help="blade-element only: neglect the wing-base velocity caused by body rotation, as the "
                        "paper's closed forms do")
    p.add_argument("--trimmed", action="store_true",
                   help="analyse at the hover trim instead of the vehicle file's (the paper's) kinematics")
    p.add_argument("--floquet", action="store_true",
                   help="also solve the wingbeat-resolved model's periodic hover and its Floquet modes, compare "
                        "them with the averaged modes and warn (stderr) where averaging fails (~1 s)")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of tables")
    p.set_defaults(func=_cmd_analyze)


def _add_trim(sub) -> None:
    p = sub.add_parser("trim", help="hover trim on the blade-element model",
                       description="Find the wing kinematics at which the cycle-averaged blade-element wrench "
                                   "balances the weight with zero moment. The trim variable (stroke amplitude by "
                                   "default, or flap frequency) comes from the vehicle file's [trim] table; the "
                                   "stroke offset zeroes the pitch moment.")
    _plant_argument(p)
    p.add_argument("--variable", choices=("stroke_amplitude", "flap_frequency"), default=None,
                   help="override the vehicle file's trim variable")
    p.add_argument("--periodic", action="store_true",
                   help="the periodic hover of the wingbeat-resolved model instead: trim variable, its change "
                        "from the averaged trim, residual and the in-beat body motion")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=_cmd_trim)


def _add_plant(sub) -> None:
    p = sub.add_parser("plant", help="linear hover plant: A, B, controllability",
                       description="The 12-state linear hover plant at trim with wing-kinematic inputs: A from "
                                   "the analytical (closed-form) or blade-element model, B from the exact "
                                   "derivatives of the averaged blade-element wrench, PBH controllability per mode.")
    _plant_argument(p)
    p.add_argument("--method", choices=METHODS, default="analytical",
                   help="source of A: analytical = the paper's closed forms at the trimmed kinematics (default); "
                        "blade-element = the exact Jacobian of the strip model")
    p.add_argument("--inputs", default=None, metavar="LIST",
                   help="comma-separated input names (default: the vehicle file's [actuators] inputs)")
    p.add_argument("--discrete", action="store_true",
                   help="zero-order hold over one wingbeat (dt = 1/n): A and B are the discrete matrices")
    p.add_argument("--input-delay", action="store_true",
                   help="with --discrete: one wingbeat of input delay (augments the state)")
    p.add_argument("--floquet-check", action=argparse.BooleanOptionalAction, default=True,
                   help="compare the averaged modes with the Floquet modes of the periodic hover and warn on "
                        "stderr where averaging fails (default: on; ~1 s)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=_cmd_plant)


def _add_design(sub) -> None:
    p = sub.add_parser("design", help="synthesise a controller from a spec",
                       description="Synthesise the controller a spec describes (LQR, pole placement, linear MPC, "
                                   "nonlinear MPC) on the vehicle's hover plant and report its gain and "
                                   "closed-loop eigenvalues.")
    _plant_argument(p)
    p.add_argument("spec", metavar="CONTROLLER_SPEC",
                   help="bundled controller spec name (lqr, pole_placement, mpc, nmpc) or path to a spec TOML file")
    p.add_argument("--floquet-check", action=argparse.BooleanOptionalAction, default=True,
                   help="compare the averaged modes with the Floquet modes of the periodic hover and warn on "
                        "stderr where averaging fails (default: on; ~1 s)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=_cmd_design)


def _add_verify(sub) -> None:
    p = sub.add_parser("verify", help="closed-loop step and gust tests, margins, Monte Carlo",
                       description="Design the controller and verify it in closed loop: every scenario at every "
                                   "fidelity (linear plant, averaged nonlinear model, wingbeat-resolved nonlinear "
                                   "model) with metrics and a pass/fail verdict, loop margins at the plant input "
                                   "and optionally a Monte Carlo campaign. Exit status 0 when every run passes, "
                                   "1 when any fails, 2 for bad input.")
    _plant_argument(p)
    p.add_argument("spec", metavar="CONTROLLER_SPEC", help="bundled controller spec name or path to a spec TOML file")
    p.add_argument("--fidelity", default="all", metavar="LIST",
                   help="comma-separated fidelities: linear, averaged, resolved, or all (default)")
    p.add_argument("--scenarios", default=None, metavar="FILE",
                   help="scenario TOML file (default: the scenarios shipped with mavctl)")
    p.add_argument("--scenario", action="append", default=None, metavar="NAME",
                   help="run only this scenario of the file (repeatable)")
    p.add_argument("--input-delay", action="store_true", help="apply each command one wingbeat late")
    p.add_argument("--sensor-noise", type=float, default=0.0, metavar="F",
                   help="state measurement noise, std as a fraction of each state's scale (default 0)")
    p.add_argument("--seed", type=int, default=0, help="random seed of the sensor noise (default 0)")
    p.add_argument("--no-margins", action="store_true", help="skip the loop margins")
    p.add_argument("--monte-carlo", type=int, default=0, metavar="N",
                   help="Monte Carlo samples over parameter uncertainty (default 0: none)")
    p.add_argument("--spread", type=float, default=0.2, help="Monte Carlo relative spread (default 0.2 = ±20%%)")
    p.add_argument("--workers", type=int, default=None, help="Monte Carlo worker processes (default: all cores)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="run the Monte Carlo on a Dask cluster at this scheduler address (needs mavctl[dask])")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=_cmd_verify)


def _add_report(sub) -> None:
    p = sub.add_parser("report", help="write a PDF design report",
                       description="Write a multi-page PDF design report: vehicle data, stability derivatives "
                                   "(closed forms, blade element, the paper's Table III), open-loop modes and pole "
                                   "map (Table IV), mode shapes, trim, control derivatives, and for each controller "
                                   "its gains, closed-loop poles, step and gust responses at the three fidelities, "
                                   "margins, Monte Carlo summary and pass/fail table. Written atomically.")
    p.add_argument("plant", metavar="PLANT", nargs="?", default=None,
                   help="bundled vehicle name or path to a vehicle TOML file")
    p.add_argument("--all", action="store_true", help="one report per bundled vehicle, to reports/<plant>.pdf")
    p.add_argument("--controller", action="append", default=None, metavar="SPEC",
                   help="controller spec to include (repeatable; default: every bundled spec)")
    p.add_argument("-o", "--output", default=None, metavar="FILE", help="output PDF (default reports/<plant>.pdf)")
    p.add_argument("--fidelity", default="all", metavar="LIST",
                   help="comma-separated fidelities: linear, averaged, resolved, or all (default)")
    p.add_argument("--monte-carlo", type=int, default=200, metavar="N",
                   help="Monte Carlo samples per controller (default 200; 0: none)")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.set_defaults(func=_cmd_report)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="mavctl", description=(
        "Hover controller design for flapping-wing micro air vehicles: flapping damping "
        "(Cheng & Deng 2011), blade-element model, trim, plants, controllers, closed-loop "
        "verification and PDF reports."))
    parser.add_argument("--version", action="version", version=f"mavctl {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    for add in (_add_analyze, _add_trim, _add_plant, _add_design, _add_verify, _add_report):
        add(sub)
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
