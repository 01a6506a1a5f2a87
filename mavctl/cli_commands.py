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
from .formatting import (format_analysis, format_export, format_floquet, format_implementation_comparison,
                         format_periodic_trim, format_plant, format_trim,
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


def _implementation(args: argparse.Namespace) -> str | None:
    """The export directory of ``--controller-impl c DIR`` (checked to hold a C export), or None for python."""
    impl = args.controller_impl
    if impl == ["python"]:
        if args.compare_impl:
            raise ArgumentError("--compare-impl compares the C law with the Python one: give --controller-impl c DIR")
        return None
    if impl[0] != "c" or len(impl) != 2:
        raise ArgumentError(f"--controller-impl: expected 'python' or 'c DIR', got {' '.join(impl)!r}")
    from .sil import read_package

    read_package(impl[1])
    return impl[1]


def cmd_verify(args: argparse.Namespace) -> int:
    from .closed_loop import SimulationOptions
    from .controllers import design_for
    from .performance import format_performance
    from .verify import check_timeseries_directory, verify, write_timeseries

    fidelities = parse_fidelities(args.fidelity)
    scenarios = _select_scenarios(args.scenarios, args.scenario)
    check_scheduler(args.scheduler)
    export_dir = _implementation(args)
    if args.timeseries is not None:
        check_timeseries_directory(args.timeseries)
    options = SimulationOptions(input_delay=args.input_delay, sensor_noise=args.sensor_noise, seed=args.seed)
    performance = _performance_campaign(args, scenarios, options)  # checked here, run after the verification
    hardware, hardware_settings = _hardware_in_the_loop(args)   # the files checked before any compute
    controller = law = design_for(args.plant, args.spec)
    from .sil_estimator import has_estimator

    if export_dir is not None and has_estimator(export_dir):   # the estimator and the law in C (issue 16)
        from .sil_estimator import load as load_measured

        controller = hardware(controller)   # the Python law on the estimate the C implements
        law = load_measured(export_dir, controller, args.seed)
    else:
        if export_dir is not None:
            from .sil import load

            law = load(export_dir, controller)
        law = hardware(law)
    from .jobs import Executor

    with Executor(workers=args.workers, scheduler=args.scheduler, progress=False) as executor:  # one pool
        result = verify(law, scenarios, fidelities, options, margins=not args.no_margins,
                        monte_carlo_samples=args.monte_carlo, spread=args.spread, workers=args.workers,
                        scheduler=args.scheduler, progress=not args.json and sys.stderr.isatty(), executor=executor)
        differences = None
        if args.compare_impl:
            from .sil_estimator import compare

            differences = compare(controller, law, scenarios, fidelities, options)
        agree = differences is None or all(d.agrees for d in differences)
        campaign = performance(executor) if performance else None
    if args.timeseries is not None:
        write_timeseries(result, args.timeseries)
    if args.json:
        data = result.to_dict()
        data["implementation"] = "python" if export_dir is None else "c"
        data.update(hardware_settings)
        if differences is not None:
            data["implementation_comparison"] = [d.to_dict() for d in differences]
        if campaign is not None:
            data["performance_monte_carlo"] = campaign.to_dict()
        print_json(data)
    else:
        print(format_verification(result))
        if differences is not None:
            print("\n" + format_implementation_comparison(differences))
        if campaign is not None:
            print("\n" + format_performance(campaign))
    return 0 if result.passed and agree else 1


def _hardware_in_the_loop(args: argparse.Namespace):
    """``--actuators FILE``, ``--sensors FILE`` and ``--estimator KIND``, read and validated now: (a function
    putting a law behind its actuators (:class:`mavctl.actuators.WithActuators`) and on the estimate
    (:func:`mavctl.output_feedback.output_feedback`, seeded by ``--seed``), the settings for the JSON)."""
    from .actuators import WithActuators, load_actuators
    from .output_feedback import output_feedback
    from .sensors import load_sensors

    # an actuator file replaces the vehicle's model; without one, simulate flies the vehicle's
    actuators = None if args.actuators is None else load_actuators(args.actuators)
    flown = actuators if actuators is not None else load_vehicle(args.plant).actuator_dynamics
    sensors = None if args.sensors is None else load_sensors(None if args.sensors == "default" else args.sensors)
    if args.estimator is not None and sensors is None:
        raise ArgumentError("--estimator goes with --sensors FILE (the estimator runs on the sensors)")
    estimator = args.estimator or "kalman"

    def wrap(law):
        if actuators is not None:
            law = WithActuators(law, actuators)
        return law if sensors is None else output_feedback(law, sensors, args.seed, estimator=estimator)
    settings = {"sensors": None if sensors is None else sensors.to_dict(),
                "estimator": None if sensors is None else estimator,
                "actuators": None if flown is None else flown.to_dict()}
    return wrap, settings


def _performance_campaign(args: argparse.Namespace, scenarios, options):
    """``--performance-samples N [--perturbation FILE] [--redesign]``: the Monte Carlo on performance
    (:func:`mavctl.performance.performance_monte_carlo`) as a function to call after the verification,
    its table and scenarios checked now, before any compute; None without it.  Its scenarios: the
    ``--scenario`` ones, else the default gusts and x step of the scenario file; its fidelities:
    ``--fidelity`` unless all, else linear and averaged; its seed ``--seed``."""
    if not args.performance_samples:
        if args.perturbation is not None or args.redesign:
            raise ArgumentError("--perturbation and --redesign go with --performance-samples N")
        return None
    from .performance import DEFAULT_FIDELITIES, DEFAULT_SCENARIOS, performance_monte_carlo
    from .perturbation import load_perturbation

    table = load_perturbation(args.perturbation)
    table.check(load_vehicle(args.plant))
    chosen = scenarios if args.scenario else [s for s in scenarios if s.name in DEFAULT_SCENARIOS]
    if not chosen:
        raise ArgumentError(f"--performance-samples: the scenario file has none of {', '.join(DEFAULT_SCENARIOS)}; "
                            "choose its scenarios with --scenario NAME")
    fidelities = DEFAULT_FIDELITIES if args.fidelity == "all" else parse_fidelities(args.fidelity)
    return lambda executor=None: performance_monte_carlo(
        args.plant, args.spec, args.performance_samples, chosen, fidelities, table, seed=args.seed,
        workers=args.workers, scheduler=args.scheduler, progress=not args.json and sys.stderr.isatty(),
        redesign=args.redesign, options=options, executor=executor)


# -- report ---------------------------------------------------------------------------

def _report_hardware(args: argparse.Namespace):
    """``--sensors FILE|default|none`` and ``--actuators FILE`` of ``report``, validated before any compute
    (returns what :func:`mavctl.report.write_reports` takes: the keywords, paths for hashing)."""
    if args.sensors not in ("default", "none"):
        from .sensors import load_sensors

        load_sensors(args.sensors)
    if args.actuators is not None:
        from .actuators import load_actuators

        load_actuators(args.actuators)
    return args.sensors, args.actuators


def cmd_report(args: argparse.Namespace) -> int:
    targets = report_targets(args.plant, args.all, args.output)
    fidelities = parse_fidelities(args.fidelity)
    check_scheduler(args.scheduler)
    if args.scenarios is not None:
        from .scenarios import load_scenarios

        load_scenarios(args.scenarios)  # a bad scenario file is refused before any compute
    sensors, actuators = _report_hardware(args)
    from .provenance import cli_command_line
    from .report import write_reports  # after the checks: it imports matplotlib and the whole pipeline

    progress = sys.stderr.isatty() and not args.quiet
    start = time.perf_counter()
    created = [not path.parent.exists() for _plant, path in targets]
    if progress:
        sys.stderr.write(f"mavctl report: {', '.join(plant for plant, _ in targets)} (one job graph) ...\n")
    outs = write_reports([plant for plant, _ in targets], specs=args.controller,
                         paths=[path if args.output is not None else None for _plant, path in targets],
                         fidelities=fidelities, scenarios=args.scenarios, monte_carlo_samples=args.monte_carlo,
                         progress=progress, workers=args.workers, envelope=args.envelope,
                         performance_samples=args.performance_samples, scheduler=args.scheduler,
                         command_line=cli_command_line(sys.argv), sensors=sensors, actuators=actuators)
    elapsed = time.perf_counter() - start
    for path, new in zip(outs, created):
        note = f"; created {path.parent}/" if new else ""
        print(f"{path}  ({elapsed:.1f} s{note})")
    return 0


def output_files(args: argparse.Namespace) -> list[Path]:
    """The files a command writes (for the supervisor's cleanup); cheap, no file is read."""
    try:
        if args.command == "verify" and args.timeseries:   # its temporaries are .<name>.npz.<pid>.tmp
            return [Path(args.timeseries) / "timeseries.npz"]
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


# -- export ---------------------------------------------------------------------------

def cmd_export(args: argparse.Namespace) -> int:
    from .controllers import design_for
    from .export import check_export_directory, export_controller

    check_export_directory(args.output)
    sensors = _export_sensors(args.sensors)
    controller = design_for(args.plant, args.spec)
    if sensors is not None:
        from .export_estimator import is_output_feedback
        from .output_feedback import output_feedback

        if is_output_feedback(controller):
            raise ArgumentError(f"--sensors: the spec {args.spec!r} already runs on an estimator (its own sensors); "
                                "export it without --sensors")
        controller = output_feedback(controller, sensors)
    result = export_controller(controller, args.output, fmt=args.format, precision=args.precision)
    if args.json:
        print_json(result.to_dict())
    else:
        print(format_export(result))
    return 0


def _export_sensors(path: str | None):
    """``mavctl export --sensors FILE|default``: the sensor set, read and validated before any compute."""
    if path is None:
        return None
    from .sensors import load_sensors

    return load_sensors(None if path == "default" else path)


# -- sweep ------------------------------------------------------------------------------

def cmd_sweep(args: argparse.Namespace) -> int:
    from ._output import check_output_path
    from .sweep import format_sweep, run_sweep
    from .sweep_report import write_outputs
    from .sweep_spec import load_sweep

    spec = load_sweep(args.sweep_file)
    folder = Path(args.output) if args.output is not None else Path("reports")
    if folder.exists() and not folder.is_dir():
        raise ArgumentError(f"-o/--output: {folder} exists and is not a directory")
    check_output_path(folder / f"{spec.name}.pdf", ".pdf", create_parent=True)
    check_scheduler(args.scheduler)
    start = time.perf_counter()
    result = run_sweep(spec, method=args.method, workers=args.workers, scheduler=args.scheduler)
    files = write_outputs(result, folder)
    seconds = time.perf_counter() - start
    if args.json:
        print_json({**result.to_dict(), "files": [str(f) for f in files], "seconds": seconds})
    else:
        print(format_sweep(result))
        print("\n".join(str(f) for f in files) + f"  ({seconds:.1f} s)")
    return 0
