"""The bad-input corpus: every bad input gets one line on stderr and exit status 2.

Each case breaks one thing in an otherwise valid base (a vehicle file, a controller spec,
a scenario file, a CLI argument, an output path) and asserts the CLI contract: exit
status 2, exactly one non-empty line on stderr, no ``Traceback``, and no file left in the
output directory (the working directory of the run).  The cases run in-process through
:func:`mavctl.cli.main` (python-control takes seconds to import, so a subprocess per case
would cost minutes); a handful run through a real subprocess.

Every case passes; none is marked as an expected failure.  The fault tests (signals
during the work) are in ``test_faults.py``.
"""

from __future__ import annotations

import math
import os
import re
import sys
import traceback
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import pytest

from conftest import ROOT, run_cli
from mavctl import cli

FRUIT_FLY = (ROOT / "plants" / "fruit_fly.toml").read_text()
LQR = (ROOT / "controllers" / "lqr.toml").read_text()

#: one cheap scenario (a mode perturbation) with the default criteria
SCENARIO = """schema = 1
[criteria]
attitude_limit = { value = 30, unit = "deg" }
settle_wingbeats = 200
settle_tolerance = 0.1
max_saturation_fraction = 0.25
input_excess = 1.0

[[scenario]]
name = "mode5_roll_oscillation"
description = "initial perturbation along the unstable lateral oscillation (mode 5), 5 deg roll"
kind = "mode"
mode = 5
amplitude = { value = 5, unit = "deg" }
beats = 250
"""

TURBULENCE = SCENARIO.split("[[scenario]]")[0] + """
[[scenario]]
name = "turbulence"
description = "Dryden-form turbulence"
kind = "turbulence"
speed = { value = 0.02, unit = "U" }
direction = [1, 0, 0]
correlation_beats = 20
start_beat = 0
seed = 1
beats = 400
"""

#: a cheap verification: the linear fidelity, no margins, the scenario file's one scenario
VERIFY = ("--fidelity", "linear", "--no-margins")
#: a cheap report
REPORT = ("--controller", "lqr", "--monte-carlo", "0", "--fidelity", "linear", "--quiet")


def sub(text: str, pattern: str, replacement: str) -> str:
    """``text`` with the one line matching ``pattern`` (multiline regex) replaced."""
    new, count = re.subn(pattern, replacement, text, count=1, flags=re.M)
    assert count == 1, pattern
    return new


@dataclass(frozen=True)
class Case:
    """One bad input: ``argv(inputs)`` builds the command line, writing files into ``inputs``."""

    id: str
    argv: Callable[[Path], list[str]]
    marks: tuple = ()


def _write(folder: Path, name: str, text: str) -> str:
    path = folder / name
    path.write_text(text)
    return str(path)


def vehicle_case(id, pattern, replacement, *marks, command=("analyze",), tail=(), marks_=()):
    """`mavctl analyze FILE` (or another command) on the fruit fly with one line changed."""
    return Case(id, lambda d: [*command, _write(d, "vehicle.toml", sub(FRUIT_FLY, pattern, replacement)), *tail],
                marks + tuple(marks_))


def spec_case(id, pattern, replacement, *marks):
    """`mavctl design fruit_fly SPEC` with one line of the LQR spec changed."""
    return Case(id, lambda d: ["design", "fruit_fly", _write(d, "spec.toml", sub(LQR, pattern, replacement))], marks)


def scenario_case(id, pattern, replacement, *marks, base=SCENARIO):
    """`mavctl verify fruit_fly lqr --scenarios FILE` with one line of the scenario file changed."""
    return Case(id, lambda d: ["verify", "fruit_fly", "lqr", *VERIFY, "--scenarios",
                               _write(d, "scenarios.toml", sub(base, pattern, replacement))], marks)


def args_case(id, *argv, marks=()):
    return Case(id, lambda d: list(argv), tuple(marks))


def verify_case(id, *extra, marks=()):
    """`mavctl verify fruit_fly lqr` (one cheap scenario) with extra arguments."""
    return Case(id, lambda d: ["verify", "fruit_fly", "lqr", *VERIFY, "--scenarios",
                               _write(d, "scenarios.toml", SCENARIO), *extra], tuple(marks))


TOO_LONG = "a" * 200_000

CASES = [
    # -- vehicle files: syntax, keys, types -------------------------------------------------
    Case("vehicle: missing file", lambda d: ["analyze", str(d / "nope.toml")]),
    Case("vehicle: not a bundled name", lambda d: ["analyze", "no_such_fly"]),
    Case("vehicle: not TOML", lambda d: ["analyze", _write(d, "v.toml", "this is [not toml")]),
    Case("vehicle: binary file", lambda d: ["analyze", str(_binary(d))]),
    Case("vehicle: a directory", lambda d: ["analyze", str(d) + "/"]),
    Case("vehicle: empty file", lambda d: ["analyze", _write(d, "v.toml", "")]),
    vehicle_case("vehicle: unknown key", r"^source = .*$", 'source = "x"\ncolour = "red"'),
    vehicle_case("vehicle: mass as a string", r"^mass = .*$", 'mass = { value = "heavy", unit = "mg" }'),
    vehicle_case("vehicle: mass NaN", r"^mass = .*$", 'mass = { value = nan, unit = "mg" }'),
    vehicle_case("vehicle: mass inf", r"^mass = .*$", 'mass = { value = inf, unit = "mg" }'),
    vehicle_case("vehicle: mass negative", r"^mass = .*$", 'mass = { value = -1, unit = "mg" }'),
    vehicle_case("vehicle: mass bare number", r"^mass = .*$", "mass = 0.96"),
    # -- vehicle files: units of the wrong kind -------------------------------------------
    vehicle_case("vehicle: mass in metres", r"^mass = .*$", 'mass = { value = 0.96, unit = "m" }'),
    vehicle_case("vehicle: frequency in rad", r"^flap_frequency = .*$",
                 'flap_frequency = { value = 218, unit = "rad" }'),
    vehicle_case("vehicle: stroke amplitude in m/s", r"^stroke_amplitude = .*$",
                 'stroke_amplitude = { value = 2.4, unit = "m/s" }'),
    vehicle_case("vehicle: unknown unit", r"^mass = .*$", 'mass = { value = 0.96, unit = "stone" }'),
    # -- vehicle files: physical ranges ---------------------------------------------------
    vehicle_case("vehicle: wing base 399 body lengths", r"^wing_base_height = .*$",
                 'wing_base_height = { value = 399, unit = "body_length" }'),
    vehicle_case("vehicle: wing base 2 m", r"^wing_base_height = .*$", 'wing_base_height = { value = 2, unit = "m" }'),
    vehicle_case("vehicle: mass one tonne", r"^mass = .*$", 'mass = { value = 1000, unit = "kg" }'),
    vehicle_case("vehicle: body 100 m long", r'^length = \{ value = 2.5, unit = "mm" \}$', 'length = { value = 100, unit = "m" }'),
    vehicle_case("vehicle: flap frequency 1 MHz", r"^flap_frequency = .*$",
                 'flap_frequency = { value = 1e6, unit = "Hz" }'),
    vehicle_case("vehicle: stroke amplitude 400 deg", r"^stroke_amplitude = .*$",
                 'stroke_amplitude = { value = 400, unit = "deg" }'),
    vehicle_case("vehicle: free body angle 200 deg", r"^free_body_angle = .*$",
                 'free_body_angle = { value = 200, unit = "deg" }'),
    vehicle_case("vehicle: r1 zero", r"^r1 = .*$", "r1 = 0"),
    vehicle_case("vehicle: r1 above r2", r"^r1 = .*$", "r1 = 0.6"),
    vehicle_case("vehicle: split cycle 1", r"^split_cycle = .*$", "split_cycle = 1.0"),
    vehicle_case("vehicle: air density of lead", r"^air_density = .*$",
                 'air_density = { value = 11340, unit = "kg/m^3" }'),
    # -- vehicle files: names and sizes -----------------------------------------------------
    vehicle_case("vehicle: absolute-path name", r"^name = .*$", 'name = "/tmp/evil"'),
    vehicle_case("vehicle: name with a dot", r"^name = .*$", 'name = "fruit.fly"'),
    vehicle_case("vehicle: name with a space", r"^name = .*$", 'name = "fruit fly"'),
    vehicle_case("vehicle: name starting with a digit", r"^name = .*$", 'name = "1fly"'),
    vehicle_case("vehicle: empty name", r"^name = .*$", 'name = ""'),
    vehicle_case("vehicle: name of 65 characters", r"^name = .*$", f'name = "{"f" * 65}"'),
    vehicle_case("vehicle: huge name", r"^name = .*$", f'name = "/{TOO_LONG}"'),
    vehicle_case("vehicle: integer of a million digits", r"^r1 = .*$", f"r1 = {'1' * 1_000_000}"),
    vehicle_case("vehicle: huge unit", r"^mass = .*$", f'mass = {{ value = 1, unit = "{TOO_LONG}" }}'),
    # -- vehicle files: inputs that leave a mode uncontrollable -------------------------------
    vehicle_case("design: inputs leave modes uncontrollable", r"^inputs = .*$",
                 'inputs = ["stroke_amplitude", "stroke_offset"]',
                 command=("design",), tail=("lqr",)),
    vehicle_case("verify: inputs leave modes uncontrollable", r"^inputs = .*$",
                 'inputs = ["stroke_amplitude", "stroke_offset"]', command=("verify",), tail=("lqr", *VERIFY)),
    vehicle_case("report: inputs leave modes uncontrollable", r"^inputs = .*$",
                 'inputs = ["stroke_amplitude", "stroke_offset"]', command=("report",), tail=(*REPORT, "-o", "r.pdf")),
    # -- controller specs ---------------------------------------------------------------------
    Case("spec: missing file", lambda d: ["design", "fruit_fly", str(d / "nope.toml")]),
    Case("spec: not a bundled name", lambda d: ["design", "fruit_fly", "no_such_controller"]),
    Case("spec: not TOML", lambda d: ["design", "fruit_fly", _write(d, "s.toml", "type = ")]),
    spec_case("spec: unknown type", r"^type = .*$", 'type = "pid"'),
    spec_case("spec: unknown key", r"^time = .*$", 'time = "discrete"\ngain = 3'),
    spec_case("spec: unknown time", r"^time = .*$", 'time = "sometimes"'),
    spec_case("spec: sample_wingbeats 0", r"^sample_wingbeats = .*$", "sample_wingbeats = 0"),
    spec_case("spec: sample_wingbeats negative", r"^sample_wingbeats = .*$", "sample_wingbeats = -2"),
    spec_case("spec: design model unknown", r"^design_model = .*$", 'design_model = "cfd"'),
    spec_case("spec: integral_action a string", r"^integral_action = .*$", 'integral_action = "yes"'),
    spec_case("spec: weights.velocity NaN", r"^velocity = .*$", "velocity = nan"),
    spec_case("spec: weights.velocity negative", r"^velocity = .*$", "velocity = -0.1"),
    spec_case("spec: weights.velocity 1e300", r"^velocity = .*$", "velocity = 1e300"),
    spec_case("spec: weights.input 1e-200", r"^input = .*$", "input = 1e-200"),
    spec_case("spec: attitude in metres", r"^attitude = .*$", 'attitude = { value = 10, unit = "m" }'),
    spec_case("spec: name with a slash", r"^name = .*$", 'name = "../../lqr"'),
    spec_case("spec: name with a dot", r"^name = .*$", 'name = "lqr.v2"'),
    spec_case("spec: huge string for a number", r"^sample_wingbeats = .*$", f'sample_wingbeats = "{TOO_LONG}"'),
    # -- scenario files -----------------------------------------------------------------------
    Case("scenarios: missing file", lambda d: ["verify", "fruit_fly", "lqr", "--scenarios", str(d / "no.toml")]),
    Case("scenarios: not TOML", lambda d: ["verify", "fruit_fly", "lqr", "--scenarios",
                                           _write(d, "s.toml", "[[scenario]\n")]),
    scenario_case("scenarios: roll amplitude in m/s", r"^amplitude = .*$", 'amplitude = { value = 5, unit = "m/s" }'),
    scenario_case("scenarios: unknown kind", r"^kind = .*$", 'kind = "earthquake"'),
    scenario_case("scenarios: mode 9", r"^mode = .*$", "mode = 9"),
    scenario_case("scenarios: beats negative", r"^beats = .*$", "beats = -1"),
    scenario_case("scenarios: beats 1e9", r"^beats = .*$", "beats = 1000000000"),
    scenario_case("scenarios: unknown key", r"^beats = .*$", "beats = 250\ncolour = 1"),
    scenario_case("scenarios: attitude limit in m", r"^attitude_limit = .*$",
                  'attitude_limit = { value = 30, unit = "m" }'),
    scenario_case("scenarios: name with a slash", r'^name = "mode5.*$', 'name = "../x"'),
    scenario_case("scenarios: correlation_beats 1e-300", r"^correlation_beats = .*$", "correlation_beats = 1e-300",
                  base=TURBULENCE),
    Case("scenarios: --scenario not in the file", lambda d: ["verify", "fruit_fly", "lqr", *VERIFY, "--scenarios",
                                                             _write(d, "s.toml", SCENARIO), "--scenario", "nope"]),
    # -- CLI arguments ------------------------------------------------------------------------
    args_case("args: no command"),
    args_case("args: unknown command", "fly", "fruit_fly"),
    args_case("args: unknown option", "analyze", "fruit_fly", "--colour"),
    args_case("args: unknown method", "analyze", "fruit_fly", "--method", "cfd"),
    args_case("args: unknown trim variable", "trim", "fruit_fly", "--variable", "mass"),
    args_case("args: unknown input", "plant", "fruit_fly", "--inputs", "thrust"),
    args_case("args: empty input list", "plant", "fruit_fly", "--inputs", ","),
    args_case("args: input twice", "plant", "fruit_fly", "--inputs", "stroke_offset,stroke_offset"),
    verify_case("args: unknown fidelity", "--fidelity", "perfect"),
    verify_case("args: --workers -3", "--monte-carlo", "2", "--workers", "-3"),
    verify_case("args: --workers 10000", "--monte-carlo", "2", "--workers", "10000"),
    verify_case("args: --workers zero", "--monte-carlo", "2", "--workers", "0"),
    verify_case("args: --seed -1", "--seed", "-1"),
    verify_case("args: --sensor-noise nan", "--sensor-noise", "nan"),
    verify_case("args: --sensor-noise inf", "--sensor-noise", "inf"),
    verify_case("args: --sensor-noise negative", "--sensor-noise", "-0.1"),
    verify_case("args: --sensor-noise a word", "--sensor-noise", "lots"),
    verify_case("args: --monte-carlo 1e9", "--monte-carlo", "1e9"),
    verify_case("args: --monte-carlo negative", "--monte-carlo", "-5"),
    verify_case("args: --spread negative", "--monte-carlo", "2", "--spread", "-0.2"),
    verify_case("args: --spread nan", "--monte-carlo", "2", "--spread", "nan"),
    verify_case("args: malformed --scheduler", "--monte-carlo", "2", "--scheduler", "not a host:port:x"),
    verify_case("args: unreachable --scheduler", "--monte-carlo", "2", "--scheduler", "tcp://127.0.0.1:9"),
    args_case("args: report with neither plant nor --all", "report"),
    args_case("args: report with plant and --all", "report", "fruit_fly", "--all"),
    args_case("args: report --monte-carlo negative", "report", "fruit_fly", "--monte-carlo", "-1"),
    args_case("args: report --monte-carlo above the bound", "report", "fruit_fly", "--monte-carlo", "100001"),
    args_case("args: report --monte-carlo a float", "report", "fruit_fly", "--monte-carlo", "2.5"),
    verify_case("args: --workers a word", "--workers", "many"),
    verify_case("args: --workers above the cap", "--workers", str(cli.MAX_WORKERS + 1)),
    verify_case("args: --seed 2**32", "--seed", str(2**32)),
    verify_case("args: --seed huge", "--seed", "9" * 5000),
    verify_case("args: --sensor-noise -inf", "--sensor-noise", "-inf"),
    verify_case("args: --monte-carlo above the bound", "--monte-carlo", str(cli.MAX_SAMPLES + 1)),
    verify_case("args: --spread 1", "--spread", "1"),
    verify_case("args: --spread inf", "--spread", "inf"),
    verify_case("args: --scheduler http://", "--scheduler", "http://127.0.0.1:8786"),
    verify_case("args: --scheduler without a port", "--scheduler", "tcp://127.0.0.1"),
    verify_case("args: --scheduler port 70000", "--scheduler", "tcp://127.0.0.1:70000"),
    verify_case("args: --scheduler huge", "--scheduler", f"tcp://{TOO_LONG}:1"),
    args_case("args: --debug after the command", "trim", "fruit_fly", "--debug"),
    args_case("args: huge unknown option", "trim", "fruit_fly", f"--{TOO_LONG}"),
    # -- output paths -------------------------------------------------------------------------
    Case("output: into a directory that does not exist",
         lambda d: ["report", "fruit_fly", *REPORT, "-o", str(Path.cwd() / "missing" / "r.pdf")]),
    Case("output: a directory", lambda d: ["report", "fruit_fly", *REPORT, "-o", str(d)]),
    Case("output: a directory, with a slash", lambda d: ["report", "fruit_fly", *REPORT, "-o", "new/"]),
    Case("output: a read-only file system", lambda d: ["report", "fruit_fly", *REPORT, "-o", "/proc/mavctl-r.pdf"]),
    Case("output: empty path", lambda d: ["report", "fruit_fly", *REPORT, "-o", ""]),
    Case("output: blank path", lambda d: ["report", "fruit_fly", *REPORT, "-o", "  "]),
    Case("output: not a PDF", lambda d: ["report", "fruit_fly", *REPORT, "-o", "r.txt"]),
    Case("output: no suffix", lambda d: ["report", "fruit_fly", *REPORT, "-o", "r"]),
    Case("output: a device", lambda d: ["report", "fruit_fly", *REPORT, "-o", "/dev/null"]),
    Case("output: beside a file, not in a directory",
         lambda d: ["report", "fruit_fly", *REPORT, "-o", _write(d, "file", "x") + "/r.pdf"]),
    Case("output: default path from an unsafe file name",
         lambda d: ["report", _write(d, "my fly.toml", FRUIT_FLY), *REPORT]),
    Case("output: default path from a file name with a dot",
         lambda d: ["report", _write(d, "fruit.fly.toml", FRUIT_FLY), *REPORT]),
    Case("output: huge path", lambda d: ["report", "fruit_fly", *REPORT, "-o", f"/{TOO_LONG}/r.pdf"]),
    Case("output: with --all", lambda d: ["report", "--all", "-o", str(Path.cwd() / "r.pdf")]),
]


def _binary(folder: Path) -> Path:
    path = folder / "v.toml"
    path.write_bytes(bytes(range(256)) * 4)
    return path


def _run(argv: list[str], capsys) -> tuple[int, str, str]:
    """``mavctl ARGV`` in this process: (exit status, stdout, stderr).  Warnings count as the
    stderr lines they would print in a process of its own; an escaping exception is exit 1
    with a traceback, as Python would do."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("default")
        try:
            code = cli.main(argv)
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else 1
        except Exception:  # noqa: BLE001 - what the interpreter would print
            code = 1
            sys.stderr.write(traceback.format_exc())
    out, err = capsys.readouterr()
    err += "".join(warnings.formatwarning(w.message, w.category, w.filename, w.lineno, w.line) for w in caught)
    return code, out, err


def assert_refused(code: int, err: str, out_dir: Path) -> None:
    """The CLI contract for bad input."""
    lines = [line for line in err.splitlines() if line.strip()]
    assert "Traceback" not in err, err[-2000:]
    assert code == 2, (code, err[-2000:])
    assert len(lines) == 1 and len(err.strip().splitlines()) == 1, err[-2000:]
    assert len(lines[0]) < 400, f"{len(lines[0])} characters: {lines[0][:200]}…"
    assert not any(out_dir.iterdir()), sorted(p.name for p in out_dir.iterdir())


@pytest.fixture
def dirs(tmp_path, monkeypatch):
    """(inputs, output): input files go to one folder; the run's working directory is the other."""
    inputs, out = tmp_path / "in", tmp_path / "out"
    inputs.mkdir()
    out.mkdir()
    monkeypatch.chdir(out)
    return inputs, out


@pytest.mark.parametrize("case", [pytest.param(c, id=c.id, marks=c.marks) for c in CASES])
def test_bad_input_is_refused_in_one_line(case, dirs, capsys):
    inputs, out = dirs
    code, _out, err = _run(case.argv(inputs), capsys)
    assert_refused(code, err, out)


def test_plant_shows_an_uncontrollable_mode_and_exits_0(dirs, capsys):
    """`plant` only describes: UNCONTROLLABLE on stdout and exit 0 (design, verify and report refuse)."""
    inputs, out = dirs
    path = _write(inputs, "vehicle.toml", sub(FRUIT_FLY, r"^inputs = .*$", 'inputs = ["stroke_amplitude", "stroke_offset"]'))
    code, stdout, err = _run(["plant", path, "--no-floquet-check"], capsys)
    assert code == 0 and "UNCONTROLLABLE" in stdout and not err.strip()
    # with the Floquet check (the default) stderr carries only its warnings, never an error
    code, stdout, err = _run(["plant", path], capsys)
    assert code == 0 and "UNCONTROLLABLE" in stdout
    assert all(line.startswith("mavctl: warning: ") for line in err.strip().splitlines())


def test_the_corpus_is_large():
    assert len(CASES) >= 60


# -- a handful through a real process --------------------------------------------------------

@pytest.mark.parametrize("argv", [
    ("analyze", "no_such_fly"),
    ("verify", "fruit_fly", "lqr", "--monte-carlo", "1e9"),
    ("plant", "fruit_fly", "--inputs", "thrust"),
], ids=["unknown vehicle", "monte-carlo 1e9", "unknown input"])
def test_bad_input_in_a_real_process(argv, tmp_path):
    r = run_cli(*argv, cwd=tmp_path, env=_env())
    assert_refused(r.returncode, r.stderr, tmp_path)


def test_a_huge_value_in_a_real_process(tmp_path):
    """A 5 MB name gives one short line, not a 5 MB one."""
    path = tmp_path / "in.toml"
    path.write_text(sub(FRUIT_FLY, r"^name = .*$", f'name = "{"x" * 5_000_000}"'))
    out = tmp_path / "out"
    out.mkdir()
    r = run_cli("analyze", str(path), cwd=out, env=_env())
    assert_refused(r.returncode, r.stderr, out)


def test_an_internal_error_is_one_line_with_exit_3(tmp_path, monkeypatch, capsys):
    """An unexpected exception (here planted in the trim) is 'internal error', exit 3, one line."""
    import mavctl.trim

    def boom(*a, **k):
        raise ZeroDivisionError("planted")

    monkeypatch.setattr(mavctl.trim, "trim", boom)
    monkeypatch.chdir(tmp_path)
    try:
        code = cli.main(["trim", "fruit_fly"])
    except BaseException as exc:  # noqa: BLE001 - what escapes main is the failure
        code = getattr(exc, "code", None) if isinstance(exc, SystemExit) else type(exc).__name__
    err = capsys.readouterr().err
    assert code == 3, code
    assert len(err.strip().splitlines()) == 1 and "internal error" in err


# -- API level: non-finite and huge states -----------------------------------------------------

@pytest.fixture(scope="module")
def lqr_controller():
    from mavctl.controllers import design_for

    return design_for("fruit_fly", "lqr")


@pytest.mark.parametrize("bad", [math.nan, math.inf, 1e300], ids=["nan", "inf", "huge"])
def test_a_controller_refuses_a_non_finite_state(lqr_controller, bad):
    from mavctl.errors import MavctlError

    x = np.zeros(12)
    x[3] = bad
    lqr_controller.reset()
    with pytest.raises(MavctlError, match="finite"):
        lqr_controller.step(x)


# -- helpers -------------------------------------------------------------------------------------

def _env() -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    return env
