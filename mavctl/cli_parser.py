"""The ``mavctl`` argument parser: every command, its arguments and their ranges (checked when
the command line is parsed, before any compute)."""

from __future__ import annotations

import argparse
import math
import sys

from . import __version__
from . import cli_commands as commands
from ._cli_types import MAX_SAMPLES, MAX_WORKERS, integer, real, scheduler_address
from ._schema import shown_text
from .controllers.spec import ESTIMATORS
from .signals import EXPORT_FORMATS, METHODS, PRECISIONS


class Parser(argparse.ArgumentParser):
    """argparse that reports a usage error as one line and exit status 2."""

    def error(self, message: str) -> None:  # noqa: D401 - argparse API
        message = shown_text(" ".join(message.split()), 300)
        sys.stderr.write(f"{self.prog}: error: {message} (see {self.prog} --help)\n")
        sys.exit(2)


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
    p.set_defaults(func=commands.cmd_analyze)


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
    p.set_defaults(func=commands.cmd_trim)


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
    p.set_defaults(func=commands.cmd_plant)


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
    p.set_defaults(func=commands.cmd_design)


def _executor_arguments(p, default: int | None, what: str, default_text: str) -> None:
    """``--workers N`` and ``--scheduler ADDRESS``: where ``what`` runs (mavctl.jobs.Executor)."""
    p.add_argument("--workers", type=integer(1, MAX_WORKERS, " (min(64, 4 × cores))"), default=default,
                   help=f"worker processes of {what}, 1 … {MAX_WORKERS} = min(64, 4 × cores) (default: {default_text})")
    p.add_argument("--scheduler", type=scheduler_address, default=None, metavar="ADDRESS",
                   help=f"run {what} on a Dask cluster at tcp://HOST:PORT or tls://HOST:PORT, connected to and "
                        "checked before any compute (needs mavctl[dask]; the scheduler must be trusted: jobs and "
                        "results travel by pickle)")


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
                   help="random seed of the sensor noise (and of the performance Monte Carlo), 0 … 2**32-1 (default 0)")
    p.add_argument("--no-margins", action="store_true", help="skip the loop margins")
    p.add_argument("--monte-carlo", type=integer(0, MAX_SAMPLES), default=0, metavar="N",
                   help=f"Monte Carlo samples over parameter uncertainty, 0 … {MAX_SAMPLES} (default 0: none)")
    p.add_argument("--spread", type=real(0.0, 1.0, hi_open=True), default=0.2,
                   help="Monte Carlo relative spread in [0, 1) (default 0.2 = ±20%%)")
    _executor_arguments(p, None, "the runs (scenario × fidelity) and the Monte Carlo campaigns", "all cores")
    p.add_argument("--controller-impl", nargs="+", default=["python"], metavar=("IMPL", "DIR"),
                   help="which implementation runs in the closed loop: python (default), or c DIR: the C "
                        "exported by mavctl export into DIR, compiled with gcc and loaded with ctypes (refused "
                        "when DIR was exported from another spec or vehicle)")
    p.add_argument("--compare-impl", action="store_true",
                   help="with --controller-impl c DIR: also step the Python law beside the C one on the same "
                        "states and report the largest input difference per run (a difference beyond the "
                        "tolerance fails)")
    p.add_argument("--timeseries", default=None, metavar="DIR",
                   help="write each run's time series to DIR (created if missing) as <scenario>__<fidelity>.npz: "
                        "t, beats, x, x_mean, u, u_command, wind, reference, saturated, names and units")
    # -- Monte Carlo on performance (mavctl.performance) --
    p.add_argument("--performance-samples", type=integer(0, MAX_SAMPLES), default=0, metavar="N",
                   help=f"after the verification, a Monte Carlo on performance: N perturbed vehicles, each re-trimmed "
                        f"and flown through the gusts and the x step (or the --scenario ones) at the linear and "
                        f"averaged fidelities (or --fidelity), 0 … {MAX_SAMPLES} (default 0: none)")
    p.add_argument("--perturbation", default=None, metavar="FILE",
                   help="perturbation table (TOML) of the performance Monte Carlo (default: the one shipped)")
    p.add_argument("--redesign", action="store_true",
                   help="performance Monte Carlo: design the spec anew on each sample (default: the controller "
                        "designed on the nominal vehicle flies every sample)")
    # -- end Monte Carlo on performance --
    # -- sensors, estimator and actuators (mavctl.sensors, mavctl.output_feedback, mavctl.actuators) --
    p.add_argument("--sensors", default=None, metavar="FILE",
                   help="output feedback: the controller runs on the steady-state Kalman estimate from the "
                        "sensors of FILE (a [sensors] table; 'default' for mavctl/data/default_sensors.toml); "
                        "the sensor noise is seeded by --seed")
    p.add_argument("--estimator", default=None, choices=ESTIMATORS,
                   help="with --sensors: the linear Kalman filter (default) or the extended Kalman filter on the "
                        "averaged nonlinear model")
    p.add_argument("--actuators", default=None, metavar="FILE",
                   help="actuator dynamics of FILE (an [actuators] table: per input a first- or second-order "
                        "response, rate limit, deadband) between the controller and the vehicle")
    # -- end sensors, estimator and actuators --
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=commands.cmd_verify)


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
                   help=f"eigenvalue Monte Carlo samples per controller, 0 … {MAX_SAMPLES} (default 200; 0: none)")
    p.add_argument("--scenarios", default=None, metavar="FILE",
                   help="scenario TOML file (default: the scenarios shipped with mavctl); its SHA-256 goes into "
                        "the report's provenance")
    p.add_argument("--envelope", action=argparse.BooleanOptionalAction, default=True,
                   help="each controller's gust-tolerance envelope at the linear fidelity, 1-cosine gusts along "
                        "±x, ±y, ±z over 5-100 wingbeats (default: on; the report's slowest part)")
    p.add_argument("--performance-samples", type=integer(0, MAX_SAMPLES), default=20, metavar="N",
                   help=f"samples of the Monte Carlo on performance per controller, 0 … {MAX_SAMPLES} "
                        "(default 20; 0: off)")
    _executor_arguments(p, None, "the report's job graph (verification runs, envelope points, output-feedback "
                        "runs, performance samples; --all: every vehicle in one graph)", "all cores")
    p.add_argument("--sensors", default="default", metavar="FILE|default|none",
                   help="output feedback: also run each controller (that does not already run on an estimate) "
                        "on the steady-state Kalman estimate from these sensors at the linear and averaged "
                        "fidelities ('default': mavctl/data/default_sensors.toml, the default; 'none': off; a "
                        "file is hashed in the provenance)")
    p.add_argument("--actuators", default=None, metavar="FILE",
                   help="actuator dynamics of FILE (an [actuators] table) between every controller and the "
                        "vehicle in the report's runs (hashed in the provenance; default: ideal actuators)")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.set_defaults(func=commands.cmd_report)


def _add_envelope(sub) -> None:
    p = sub.add_parser("envelope", help="gust-tolerance envelope: the largest gust, wind step and turbulence survived",
                       description="Design the controller and find, by a guided search to a verified bracket, the largest "
                                   "1-cosine gust (±x, ±y, ±z, at 20 wingbeats and across 5–100 wingbeats), steady "
                                   "wind step per axis and turbulence intensity it survives (the scenario's verdict "
                                   "passes), in U and m/s, with the criterion that fails just beyond. Exit status 0, "
                                   "2 for bad input.")
    _plant_argument(p)
    p.add_argument("spec", metavar="CONTROLLER_SPEC", help="bundled controller spec name or path to a spec TOML file")
    p.add_argument("--fidelity", default="linear", metavar="LIST",
                   help="comma-separated fidelities: linear (default), averaged, resolved, or all")
    p.add_argument("--family", action="append", default=None, metavar="FAMILY",
                   help="gust, gust_curve, wind_step or turbulence (repeatable; default all)")
    p.add_argument("--scenarios", default=None, metavar="FILE",
                   help="scenario TOML file whose first gust, wind_step and turbulence entries are the templates "
                        "(default: the scenarios shipped with mavctl)")
    p.add_argument("--tolerance", type=real(1e-4, 1.0), default=0.02,
                   help="relative width of the final bracket (default 0.02)")
    _executor_arguments(p, 1, "the envelope's searches", "1: in this process")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=commands.cmd_envelope)


def _add_export(sub) -> None:
    p = sub.add_parser("export", help="export a controller as a package for the robot: controller.json and C99",
                       description="Design the controller and write a self-contained package into DIR: "
                                   "controller.json (states, inputs with units, trim, scaling, limits, the law, "
                                   "hashes of the input files), mavctl_controller.h/.c (C99, no dynamic "
                                   "allocation), a Makefile and a main.c example. Exit status 0, 2 for bad input.")
    _plant_argument(p)
    p.add_argument("spec", metavar="CONTROLLER_SPEC", help="bundled controller spec name or path to a spec TOML file")
    p.add_argument("-o", "--output", required=True, metavar="DIR",
                   help="the package directory (created when missing, in an existing writable directory; "
                        "files of an earlier export in it are replaced)")
    p.add_argument("--format", choices=EXPORT_FORMATS, default="c",
                   help="c: controller.json and the C sources (default); json: controller.json only")
    p.add_argument("--precision", choices=PRECISIONS, default="double",
                   help="the C type of all arithmetic: double (default) or single (float)")
    # -- the estimator exported with the law (mavctl.export_estimator) --
    p.add_argument("--sensors", default=None, metavar="FILE",
                   help="export the law on the Kalman estimate from the sensors of FILE ('default' for "
                        "mavctl/data/default_sensors.toml): the estimator's C with the law, mavctl_step_measured")
    # -- end estimator export --
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=commands.cmd_export)


# -- sweep (design-space sweeps; mavctl.sweep) ------------------------------------------------

def _add_sweep(sub) -> None:
    p = sub.add_parser("sweep", help="design-space sweep: stability and control effort over many designs",
                       description="Evaluate every design of a sweep file (a base vehicle, parameters with ranges, "
                                   "grid / Latin-hypercube / Sobol sampling, coupled rules): hover trim, lift/weight, "
                                   "each mode's eigenvalue, growth rates, controllability, the default LQR's cost "
                                   "and gust input use. Writes DIR/<name>.csv (and .parquet with pyarrow) and "
                                   "DIR/<name>.pdf (maps, stability boundaries, species, Pareto front).")
    p.add_argument("sweep_file", metavar="SPEC", help="sweep TOML file (e.g. sweeps/fruit_fly_hinge_amplitude.toml)")
    p.add_argument("-o", "--output", default=None, metavar="DIR",
                   help="output directory, existing or creatable in an existing writable directory (default reports/)")
    p.add_argument("--method", choices=METHODS, default="analytical",
                   help="analytical = the batched closed forms (default); blade-element = one strip-model plant "
                        "per design")
    _executor_arguments(p, 1, "the sweep's jobs", "1: in this process")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=commands.cmd_sweep)


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(prog="mavctl", description=(
        "Hover controller design for flapping-wing micro air vehicles: flapping damping "
        "(Cheng & Deng 2011), blade-element model, trim, plants, controllers, closed-loop "
        "verification and PDF reports."))
    parser.add_argument("--version", action="version", version=f"mavctl {__version__}")
    parser.add_argument("--debug", action="store_true",
                        help="show the traceback of an unexpected error (exit status 3) and every warning")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=Parser)
    sub.required = True
    for add in (_add_analyze, _add_trim, _add_plant, _add_design, _add_verify, _add_envelope, _add_export,
                _add_report, _add_sweep):
        add(sub)
    return parser
