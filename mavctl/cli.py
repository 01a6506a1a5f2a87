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
    ex = result.extra
    if "trim" in ex:
        lines.append(f"  at hover trim: {ex['trim']['trim_variable']} = {_fmt_si(ex['trim']['trim_variable'], ex['trim']['value'])}")
    if "lift_over_weight" in ex:
        lines.append(f"  mean lift / weight at these kinematics: {ex['lift_over_weight']:.4f}")
    if "closed_form_comparison" in ex:
        worst = max(ex["closed_form_comparison"].items(), key=lambda kv: abs(kv[1]["relative_difference"]))
        lines.append(f"  vs closed forms: largest difference {worst[0]} {worst[1]['relative_difference']:+.2%}"
                     f" (base translation {'neglected' if ex['neglect_base_translation'] else 'included'})")
        big = ex["couplings"]["largest"]
        lines.append(f"  largest coupling the closed forms call zero: {big['name']}+ = {big['value']:.3g}")
    if "base_translation" in ex:
        bt = ex["base_translation"]
        lines.append(f"  base translation adds {bt['M_q_change_vs_closed_form']:+.4f} to M_q+ "
                     f"(paper eq. 34 estimate {bt['M_q_change_eq34']:+.4f}) and "
                     f"{bt['L_p_change_vs_closed_form']:+.4f} to L_p+ (eq. 35: {bt['L_p_change_eq35']:+.4f})")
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


def _fmt_si(variable: str, value: float) -> str:
    if variable in ("stroke_amplitude", "stroke_offset", "rotation_amplitude"):
        return f"{math.degrees(value):.4f} deg ({value:.6f} rad)"
    if variable == "flap_frequency":
        return f"{value:.4f} Hz"
    return f"{value:.6g}"


def _cmd_analyze(args: argparse.Namespace) -> int:
    from .analysis import analyze

    result = analyze(args.plant, method=args.method, neglect_base_translation=args.neglect_base_translation,
                     trimmed=args.trimmed)
    if args.json:
        print_json(result.to_dict())
    else:
        print(format_analysis(result))
    return 0


# -- trim -----------------------------------------------------------------------------

def _cmd_trim(args: argparse.Namespace) -> int:
    from .trim import trim
    from .vehicle import load_vehicle

    vehicle = load_vehicle(args.plant)
    result = trim(vehicle, variable=args.variable)
    data = {"plant": vehicle.name, **result.to_dict()}
    if args.json:
        print_json(data)
        return 0
    k = result.kinematics
    lines = [f"{vehicle.name}: hover trim (blade-element model)",
             f"  trim variable: {result.trim_variable} = {_fmt_si(result.trim_variable, result.value)}",
             f"  lift / weight at the file's kinematics: {result.lift_over_weight_untrimmed:.4f}",
             f"  stroke amplitude {_fmt_si('stroke_amplitude', k.left.stroke_amplitude)}, "
             f"stroke offset {_fmt_si('stroke_offset', k.left.stroke_offset)}, "
             f"flap frequency {k.flap_frequency:.4f} Hz, split cycle {k.left.split_cycle:g}",
             "  residual (forces / weight, moments / (weight * R)): "
             + ", ".join(f"{n} {val:.1e}" for n, val in data["residual"].items()),
             f"  Newton iterations: {result.iterations}"]
    print("\n".join(lines))
    return 0


# -- plant ----------------------------------------------------------------------------

def _matrix_lines(M: np.ndarray, rows, cols, width: int = 11) -> list[str]:
    lines = ["  " + " " * 9 + "".join(f"{c[:width - 1]:>{width}}" for c in cols)]
    for name, row in zip(rows, np.asarray(M)):
        lines.append(f"  {name:9}" + "".join(f"{x:{width}.3g}" for x in row))
    return lines


def _cmd_plant(args: argparse.Namespace) -> int:
    from .plant import build_plant, dominant_control_derivatives

    inputs = tuple(args.inputs.split(",")) if args.inputs else None
    plant = build_plant(args.plant, method=args.method, inputs=inputs)
    data = plant.to_dict(discrete=args.discrete, input_delay=args.input_delay)
    if args.json:
        print_json(data)
        return 0
    A, B = np.asarray(data["A"]), np.asarray(data["B"])
    kind = f"discrete, dt = 1 wingbeat = {plant.dt:.6g} s" if args.discrete else "continuous"
    lines = [f"{plant.vehicle.name}: hover plant ({kind}; A from the {plant.method} model, "
             "B from the blade-element model)",
             f"  trim: {plant.trim.trim_variable} = {_fmt_si(plant.trim.trim_variable, plant.trim.value)}", "",
             "A (SI)"]
    lines += _matrix_lines(A, data["states"], data["states"])
    lines += ["", "B (SI)"] + _matrix_lines(B, data["states"], plant.inputs, width=14)
    lines += ["", "Dominant control derivatives (forces / weight, moments / (weight * R) per unit input)"]
    for name, d in dominant_control_derivatives(plant).items():
        lines.append(f"  {name:30} -> {d['component']}: {d['normalised'][d['component']]:+.4g}")
    lines += ["", "Controllability (PBH, per mode)"]
    for m in plant.controllability:
        z = m.eigenvalue
        lines.append(f"  {m.name:40} λ = {z.real:9.4g}{z.imag:+9.4g}j  x{m.multiplicity}  "
                     f"{'controllable' if m.controllable else 'UNCONTROLLABLE'}"
                     f"{'' if m.stable else (', marginal' if abs(z) < 1e-9 else ', unstable')}")
    lines.append(f"  controllable: {plant.controllable}; stabilizable: {plant.stabilizable}")
    diffs = data["A_differences"]["entries"]
    lines += ["", "Analytical vs blade-element A (largest relative differences)"]
    for e in diffs[:6]:
        rel = "new (closed forms: 0)" if e["relative"] is None else f"{e['relative']:+.1%}"
        lines.append(f"  A[{e['row']}, {e['col']}]: analytical {e['analytical']:.4g}, "
                     f"blade-element {e['blade_element']:.4g}  ({rel})")
    print("\n".join(lines))
    return 0


# -- design ---------------------------------------------------------------------------

def _cmd_design(args: argparse.Namespace) -> int:
    from .controllers import design_for

    controller = design_for(args.plant, args.spec)
    data = controller.to_dict()
    if args.json:
        print_json(data)
        return 0
    plant = controller.plant
    n = plant.flap_frequency
    plane = data["eigenvalue_plane"]
    lines = [f"{plant.vehicle.name}: {data['type']} controller '{data['controller']}' "
             f"({'discrete, dt = ' + format(controller.dt, '.6g') + ' s' if controller.dt else 'continuous'}; "
             f"design model: {plant.method}; integral action: {'yes' if controller.integral else 'no'})",
             f"  stable: {'yes' if controller.stable else 'NO'}", "",
             "Gain K (u = -K x; SI)"]
    lines += _matrix_lines(controller.K, controller.inputs, controller.states, width=11)
    lines += ["", f"Closed-loop eigenvalues ({plane}-plane; and as s/n per wingbeat)"]
    ev = np.asarray(controller.closed_loop_eigenvalues, dtype=complex)
    for z in sorted(ev, key=lambda z: (-abs(z) if plane == "z" else z.real, z.imag)):
        s_over_n = (np.log(z) / controller.dt / n) if plane == "z" else z / n
        lines.append(f"  {z.real:12.6g} {z.imag:+12.6g}j    s/n = {s_over_n.real:9.4f} {s_over_n.imag:+9.4f}j")
    for key in ("riccati_residual", "placement_error"):
        if key in data:
            lines.append(f"  {key.replace('_', ' ')}: {data[key]:.2e}")
    print("\n".join(lines))
    return 0


# -- verify ---------------------------------------------------------------------------

def _parse_fidelities(text: str) -> tuple[str, ...]:
    from .closed_loop import FIDELITIES
    from .errors import ArgumentError

    if text == "all":
        return FIDELITIES
    out = tuple(t.strip() for t in text.split(",") if t.strip())
    for f in out:
        if f not in FIDELITIES:
            raise ArgumentError(f"--fidelity: {f!r} is not known (allowed: {', '.join(FIDELITIES)}, all)")
    if not out:
        raise ArgumentError("--fidelity: give at least one fidelity")
    return out


def format_verification(result) -> str:
    lines = [f"{result.plant}: closed-loop verification of '{result.controller}'", ""]
    fids = sorted({r.fidelity for r in result.runs}, key=["linear", "averaged", "resolved"].index)
    names = list(dict.fromkeys(r.scenario for r in result.runs))
    table = {(r.scenario, r.fidelity): r for r in result.runs}
    width = max(len(n) for n in names) + 2
    lines.append(f"  {'scenario':{width}}" + "".join(f"{f:>22}" for f in fids))
    for n in names:
        row = f"  {n:{width}}"
        for f in fids:
            r = table.get((n, f))
            if r is None:
                row += f"{'-':>22}"
                continue
            m = r.metrics
            settle = "-" if m.settling_beats is None else f"{m.settling_beats:.0f}b"
            att = "inf" if not np.isfinite(m.peak_attitude) else f"{np.degrees(m.peak_attitude):.1f}°"
            row += f"{('pass' if r.passed else 'FAIL') + ' ' + att + ' ' + settle:>22}"
        lines.append(row)
    lines.append("  (each cell: verdict, peak attitude, settling time in wingbeats)")
    failed = [r for r in result.runs if not r.passed]
    if failed:
        lines += ["", "Failures"]
        lines += [f"  {r.scenario} [{r.fidelity}]: {'; '.join(r.failures)}" for r in failed]
    if result.fidelity_comparison:
        lines += ["", "Averaged vs wingbeat-resolved response (max scaled difference ÷ max scaled response)"]
        for c in result.fidelity_comparison:
            lines.append(f"  {c['scenario']:{width}} {c['difference']:7.1%}  verdicts "
                         f"{'agree' if c['agree'] else 'DISAGREE'}")
    if result.margins is not None:
        m = result.margins
        lines += ["", "Margins at the plant input",
                  f"  disk margin {m.disk_margin:.3f}: gain ×{m.disk_gain_margin:.2f}, phase ±{m.disk_phase_margin:.1f}°"]
        for name, lm in m.loops.items():
            lines.append(f"  {name:30} gain ×[{lm['gain_reduction_margin']:.3g}, {lm['gain_margin']:.3g}], "
                         f"phase ±{lm['phase_margin_deg']:.1f}°")
    if result.monte_carlo is not None:
        mc = result.monte_carlo
        lines += ["", f"Monte Carlo (±{mc.spread:.0%} on mass, inertia, stability and control derivatives; "
                      f"{mc.samples} samples, seed {mc.seed})",
                  f"  fraction stable: {mc.fraction_stable:.1%}; worst {mc.measure}: {mc.worst:.4f}"]
    lines += ["", f"verdict: {'PASS' if result.passed else 'FAIL'} "
                  f"({sum(r.passed for r in result.runs)}/{len(result.runs)} runs passed)"]
    return "\n".join(lines)


def _cmd_verify(args: argparse.Namespace) -> int:
    from .closed_loop import SimulationOptions
    from .controllers import design_for
    from .errors import ArgumentError
    from .scenarios import load_scenarios
    from .verify import verify

    fidelities = _parse_fidelities(args.fidelity)
    scenarios = load_scenarios(args.scenarios)
    if args.scenario:
        known = {s.name: s for s in scenarios}
        missing = [n for n in args.scenario if n not in known]
        if missing:
            raise ArgumentError(f"--scenario: {missing[0]!r} is not in the scenario file (has: {', '.join(known)})")
        scenarios = [known[n] for n in args.scenario]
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
    import time

    from .errors import ArgumentError
    from .report import write_report
    from .vehicle import bundled_vehicles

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


def build_parser() -> argparse.ArgumentParser:
    from .analysis import METHODS

    parser = _Parser(prog="mavctl", description=(
        "Hover controller design for flapping-wing micro air vehicles: flapping damping "
        "(Cheng & Deng 2011), blade-element model, trim, plants, controllers, closed-loop "
        "verification and PDF reports."))
    parser.add_argument("--version", action="version", version=f"mavctl {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True

    p = sub.add_parser("analyze", help="stability derivatives, hover A matrices and natural modes of a vehicle",
                       description="Stability derivatives, linearised hover A matrices (eq. 27) and the natural "
                                   "modes of a vehicle (the paper's Tables III-V).")
    p.add_argument("plant", metavar="PLANT", help="bundled vehicle name (e.g. fruit_fly) or path to a vehicle TOML file")
    p.add_argument("--method", choices=METHODS, default="analytical",
                   help="how the derivatives are computed: analytical = the paper's closed forms (default)")
    p.add_argument("--neglect-base-translation", action="store_true",
                   help="blade-element only: neglect the wing-base velocity caused by body rotation, as the "
                        "paper's closed forms do")
    p.add_argument("--trimmed", action="store_true",
                   help="analyse at the hover trim instead of the vehicle file's (the paper's) kinematics")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of tables")
    p.set_defaults(func=_cmd_analyze)

    p = sub.add_parser("trim", help="hover trim on the blade-element model",
                       description="Find the wing kinematics at which the cycle-averaged blade-element wrench "
                                   "balances the weight with zero moment. The trim variable (stroke amplitude by "
                                   "default, or flap frequency) comes from the vehicle file's [trim] table; the "
                                   "stroke offset zeroes the pitch moment.")
    _plant_argument(p)
    p.add_argument("--variable", choices=("stroke_amplitude", "flap_frequency"), default=None,
                   help="override the vehicle file's trim variable")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=_cmd_trim)

    p = sub.add_parser("plant", help="linear hover plant: A, B, controllability",
                       description="The 12-state linear hover plant at trim with wing-kinematic inputs: A from "
                                   "the analytical (closed-form) or blade-element model, B from the exact "
                                   "derivatives of the averaged blade-element wrench, PBH controllability per mode.")
    _plant_argument(p)
    p.add_argument("--method", choices=("analytical", "blade-element"), default="analytical",
                   help="source of A: analytical = the paper's closed forms at the trimmed kinematics (default); "
                        "blade-element = the exact Jacobian of the strip model")
    p.add_argument("--inputs", default=None, metavar="LIST",
                   help="comma-separated input names (default: the vehicle file's [actuators] inputs)")
    p.add_argument("--discrete", action="store_true",
                   help="zero-order hold over one wingbeat (dt = 1/n): A and B are the discrete matrices")
    p.add_argument("--input-delay", action="store_true",
                   help="with --discrete: one wingbeat of input delay (augments the state)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=_cmd_plant)

    p = sub.add_parser("design", help="synthesise a controller from a spec",
                       description="Synthesise the controller a spec describes (LQR, pole placement, linear MPC, "
                                   "nonlinear MPC) on the vehicle's hover plant and report its gain and "
                                   "closed-loop eigenvalues.")
    _plant_argument(p)
    p.add_argument("spec", metavar="CONTROLLER_SPEC",
                   help="bundled controller spec name (lqr, pole_placement, mpc, nmpc) or path to a spec TOML file")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=_cmd_design)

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
