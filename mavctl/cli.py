"""The ``mavctl`` command line: a thin layer over the library.

Exit status: 0 success, 1 a verification FAILed, 2 bad input (a :class:`MavctlError` or
a usage error: one line on stderr), 3 an unexpected error (one line, ``--debug`` for the
traceback), 130 / 143 / 129 when stopped by SIGINT / SIGTERM / SIGHUP.  Every argument
and output path is checked before any compute (the numeric ranges by the argument types at
parse time).  Warnings raised during a command are shown after it succeeds or fails a
verification, never in an error path.  The console entry (``main()`` without ``argv``: the
``mavctl`` script, ``python -m mavctl``) runs the command in a supervised child process
(:mod:`mavctl._supervise`); ``main(argv)`` runs in this process.  The tables use the shared
formatters of :mod:`mavctl.formatting`.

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
import traceback
import warnings
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from . import __version__, _supervise
from ._cli_types import MAX_SAMPLES, MAX_WORKERS, check_scheduler, integer, real, scheduler_address
from ._output import remove_outputs, report_targets
from ._schema import shown_text
from .errors import ArgumentError, MavctlError
from .formatting import (format_analysis, format_design, format_floquet, format_periodic_trim, format_plant,
                         format_trim, format_verification)
from .signals import FIDELITIES, METHODS
from .vehicle import load_vehicle


class _Parser(argparse.ArgumentParser):
    """argparse that reports a usage error as one line and exit status 2."""

    def error(self, message: str) -> None:  # noqa: D401 - argparse API
        message = shown_text(" ".join(message.split()), 300)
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
    check_scheduler(args.scheduler)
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
    targets = report_targets(args.plant, args.all, args.output)
    fidelities = _parse_fidelities(args.fidelity)
    from .report import write_report  # after the checks: it imports matplotlib and the whole pipeline

    progress = sys.stderr.isatty() and not args.quiet
    for plant, path in targets:
        start = time.perf_counter()
        created = not path.parent.exists()
        if progress:
            sys.stderr.write(f"mavctl report: {plant} ...\n")
        write_report(plant, specs=args.controller, path=path if args.output is not None else None,
                     fidelities=fidelities, monte_carlo_samples=args.monte_carlo, progress=progress)
        note = f"; created {path.parent}/" if created else ""
        print(f"{path}  ({time.perf_counter() - start:.1f} s{note})")
    return 0


def _output_files(args: argparse.Namespace) -> list[Path]:
    """The files a command writes (for the supervisor's cleanup); cheap, no file is read."""
    try:
        return [path for _plant, path in report_targets(args.plant, args.all, args.output)] \
            if args.command == "report" else []
    except MavctlError:
        return []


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
    p.add_argument("--sensor-noise", type=real(0.0, math.inf), default=0.0, metavar="F",
                   help="state measurement noise, std as a fraction of each state's scale (finite, >= 0; "
                        "default 0)")
    p.add_argument("--seed", type=integer(0, 2**32 - 1), default=0,
                   help="random seed of the sensor noise, 0 … 2**32-1 (default 0)")
    p.add_argument("--no-margins", action="store_true", help="skip the loop margins")
    p.add_argument("--monte-carlo", type=integer(0, MAX_SAMPLES), default=0, metavar="N",
                   help=f"Monte Carlo samples over parameter uncertainty, 0 … {MAX_SAMPLES} (default 0: none)")
    p.add_argument("--spread", type=real(0.0, 1.0, hi_open=True), default=0.2,
                   help="Monte Carlo relative spread in [0, 1) (default 0.2 = ±20%%)")
    p.add_argument("--workers", type=integer(1, MAX_WORKERS, " (min(64, 4 × cores))"), default=None,
                   help=f"Monte Carlo worker processes, 1 … {MAX_WORKERS} = min(64, 4 × cores) "
                        "(default: all cores; 1: in this process)")
    p.add_argument("--scheduler", type=scheduler_address, default=None, metavar="ADDRESS",
                   help="run the Monte Carlo on a Dask cluster at tcp://HOST:PORT or tls://HOST:PORT, "
                        "connected to and checked before any compute (needs mavctl[dask]; the scheduler must "
                        "be trusted: results travel by pickle)")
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
    p.add_argument("--all", action="store_true",
                   help="one report per bundled vehicle, to reports/<plant>.pdf (reports/ is created in the "
                        "current directory when missing)")
    p.add_argument("--controller", action="append", default=None, metavar="SPEC",
                   help="controller spec to include (repeatable; default: every bundled spec)")
    p.add_argument("-o", "--output", default=None, metavar="FILE",
                   help="output PDF in an existing writable directory (default reports/<plant>.pdf, <plant> "
                        "the bundled name or the vehicle file's stem; reports/ is created when missing)")
    p.add_argument("--fidelity", default="all", metavar="LIST",
                   help="comma-separated fidelities: linear, averaged, resolved, or all (default)")
    p.add_argument("--monte-carlo", type=integer(0, MAX_SAMPLES), default=200, metavar="N",
                   help=f"Monte Carlo samples per controller, 0 … {MAX_SAMPLES} (default 200; 0: none)")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.set_defaults(func=_cmd_report)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="mavctl", description=(
        "Hover controller design for flapping-wing micro air vehicles: flapping damping "
        "(Cheng & Deng 2011), blade-element model, trim, plants, controllers, closed-loop "
        "verification and PDF reports."))
    parser.add_argument("--version", action="version", version=f"mavctl {__version__}")
    parser.add_argument("--debug", action="store_true",
                        help="show the traceback of an unexpected error (exit status 3) and every warning")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    for add in (_add_analyze, _add_trim, _add_plant, _add_design, _add_verify, _add_report):
        add(sub)
    return parser


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split())


def _run(args: argparse.Namespace) -> int:
    """Run the parsed command: its exit status, errors as one line (see the module docstring)."""
    prefix = f"mavctl {args.command}"
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("default")
        try:
            code = int(args.func(args) or 0)
        except MavctlError as exc:
            sys.stderr.write(f"{prefix}: error: {_one_line(exc)}\n")
            code = 2
        except BrokenPipeError:  # output piped into e.g. `head`
            sys.stderr.close()
            return 0
        except KeyboardInterrupt:
            sys.stderr.write(f"{prefix}: interrupted\n")
            return 130
        except Exception as exc:  # noqa: BLE001 - the one line of an unexpected error
            if args.debug:
                traceback.print_exc()
            sys.stderr.write(f"{prefix}: internal error: {type(exc).__name__}: {shown_text(_one_line(exc))} "
                             "(run with --debug for the traceback)\n")
            code = 3
    if code in (0, 1) or args.debug:
        for w in caught:
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    return code


def main(argv: Sequence[str] | None = None) -> int:
    """The ``mavctl`` command.  Without ``argv`` (the console entry) the command runs in a supervised
    child process that a signal stops at once (:mod:`mavctl._supervise`); with ``argv`` in this one."""
    args = build_parser().parse_args(argv)
    if argv is None and _supervise.supported():
        outputs = _output_files(args)
        new_dirs = {p.parent for p in outputs if not p.parent.exists()}
        code = _supervise.supervise(args.command, lambda child: remove_outputs(outputs, new_dirs, child))
        if code is not None:
            return code
    return _run(args)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
