"""The handlers of the ``mavctl`` commands: each a thin layer over public library functions.

Each handler imports the pipeline modules it needs (trim, analysis, plant, controllers,
verification, report) when it runs: those pull in CasADi, python-control and matplotlib,
and ``mavctl --help`` or a bad argument should not wait for them.  The tables use the
shared formatters of :mod:`mavctl.formatting`.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Sequence

from ._cli_types import check_scheduler
from ._json import dumps
from ._output import report_targets
from .errors import ArgumentError, MavctlError
from .formatting import (format_analysis, format_floquet, format_periodic_trim, format_plant, format_trim,
                         format_verification)
from .signals import parse_fidelities
from .vehicle import load_vehicle


def print_json(data: dict) -> None:
    """``data`` as one JSON object on stdout (NaN and inf as null)."""
    print(dumps(data))


# -- analyze --------------------------------------------------------------------------

def warn(lines: Sequence[str]) -> None:
    """Print each warning as one line on stderr (stdout stays clean for --json)."""
    for line in lines:
        sys.stderr.write(f"mavctl: warning: {line}\n")


def cmd_analyze(args: argparse.Namespace) -> int:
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

def cmd_trim(args: argparse.Namespace) -> int:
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


def cmd_plant(args: argparse.Namespace) -> int:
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

def cmd_design(args: argparse.Namespace) -> int:
    from .controllers import design_for
    from .design_text import design_summary, format_design

    controller = design_for(args.plant, args.spec)
    data = {**controller.to_dict(), "spec": design_summary(controller)}
    if args.floquet_check:
        _floquet_check(controller.plant)
    if args.json:
        print_json(data)
        return 0
    print(format_design(controller, data))
    return 0


# -- verify ---------------------------------------------------------------------------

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


def cmd_verify(args: argparse.Namespace) -> int:
    from .closed_loop import SimulationOptions
    from .controllers import design_for
    from .verify import verify

    fidelities = parse_fidelities(args.fidelity)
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

def cmd_report(args: argparse.Namespace) -> int:
    targets = report_targets(args.plant, args.all, args.output)
    fidelities = parse_fidelities(args.fidelity)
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


def output_files(args: argparse.Namespace) -> list[Path]:
    """The files a command writes (for the supervisor's cleanup); cheap, no file is read."""
    try:
        return [path for _plant, path in report_targets(args.plant, args.all, args.output)] \
            if args.command == "report" else []
    except MavctlError:
        return []


# -- envelope -------------------------------------------------------------------------

def cmd_envelope(args: argparse.Namespace) -> int:
    from .controllers import design_for
    from .envelope import envelope, format_envelope
    from .scenarios import load_scenarios

    fidelities = parse_fidelities(args.fidelity)
    scenarios = load_scenarios(args.scenarios)
    check_scheduler(args.scheduler)
    controller = design_for(args.plant, args.spec)
    env = envelope(controller, args.family, fidelities, tolerance=args.tolerance, workers=args.workers,
                   scenarios=scenarios, scheduler=args.scheduler)
    if args.json:
        print_json(env.to_dict())
    else:
        print(format_envelope(env))
    return 0
