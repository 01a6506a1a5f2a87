"""Software in the loop: an exported controller's C, compiled with gcc and run from Python.

:func:`build_shared_library` compiles a package (:func:`mavctl.export.export_controller`)
into a shared library; :func:`load` opens it as a :class:`CController`, which implements
:class:`~mavctl.controllers.base.ControlLaw` (``inputs``, ``dt``, ``step``, ``reset``) and so
runs in :func:`mavctl.closed_loop.simulate` and :func:`mavctl.verify.verify` as it is.  Given
the Python controller it should implement, ``load`` refuses a package made from another spec
or vehicle (:class:`~mavctl.errors.ExportError`), and the :class:`CController` carries that
controller's design (gain, plant, poles) for the margins and Monte Carlo of ``verify``.
:func:`compare` runs the Python and the C law side by side on the same states and reports
the largest input difference per run.
"""

from __future__ import annotations

import ctypes
import hashlib
import json
import os
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from ._schema import shown_text
from .closed_loop import Run, SimulationOptions, simulate
from .controllers.base import STATE_LIMIT, Controller
from .errors import ArgumentError, ExportError
from .export import JSON_FILE, STRICT_CFLAGS, VENDOR_CFLAGS, controller_hash, is_own_source
from .export_estimator import is_output_feedback
from .metrics import compute_metrics, verdict
from .scenarios import Scenario, load_scenarios
from .signals import STATES

__all__ = ["CController", "ImplementationDifference", "build_shared_library", "compare", "compile_objects",
           "link_arguments", "load", "read_package", "SideBySide", "side_by_side", "tolerance"]

#: the largest input difference [SI] of C from Python that counts as equal, per precision: the
#: acceptance target 1e-9 in double; in single, 1e-5 x each input's half range (float32 carries
#: about 7 digits, and the gain's terms partly cancel)
DOUBLE_TOLERANCE = 1e-9
SINGLE_RELATIVE_TOLERANCE = 1e-5

#: the name of the SIL criterion: |u_C − u_Python| within the tolerance (:func:`tolerance`) on every input
CRITERION = "implementation_tolerance"

#: what a CController passes through from the Python controller it implements (the design)
DESIGN_ATTRIBUTES = ("plant", "design", "K", "integral", "spec", "kind", "closed_loop_eigenvalues", "stable",
                     "sample_time", "sample_wingbeats", "states", "design_model", "design_model_name")


def read_package(directory: str | Path) -> dict[str, Any]:
    """The ``controller.json`` of an exported package, checked to be one."""
    path = Path(directory) / JSON_FILE
    quoted = shown_text(directory)
    if not Path(directory).is_dir():
        raise ExportError(f"{quoted}: not a directory with an exported controller (run mavctl export first)")
    try:
        data = json.loads(path.read_text())
    except OSError as exc:
        raise ExportError(f"{quoted}: no readable {JSON_FILE} ({exc.strerror}); run mavctl export first") from None
    except (ValueError, UnicodeDecodeError) as exc:
        raise ExportError(f"{shown_text(path)}: not valid JSON: {shown_text(exc)}") from None
    if not isinstance(data, dict) or data.get("format") != "mavctl-controller":
        raise ExportError(f"{shown_text(path)}: not a mavctl controller export (no \"format\": \"mavctl-controller\")")
    if "build" not in data:
        raise ExportError(f"{quoted}: the export has no C sources (exported with --format json); "
                          "export with --format c")
    return data


def compile_objects(directory: str | Path, out: str | Path, position_independent: bool = True) -> list[Path]:
    """Compile every source of the package in ``directory`` into object files in ``out``: mavctl's
    own with :data:`~mavctl.export.STRICT_CFLAGS`, exported solver code with
    :data:`~mavctl.export.VENDOR_CFLAGS`, both with the package's extra flags."""
    directory, out = Path(directory), Path(out)
    build = read_package(directory)["build"]
    includes = [f"-I{directory}"] + [f"-I{directory / d}" for d in build.get("include_dirs", [])]
    objects = []
    for k, src in enumerate(build["sources"]):
        flags = STRICT_CFLAGS if is_own_source(src) else VENDOR_CFLAGS
        obj = out / f"{k}_{Path(src).stem}.o"
        _gcc([*flags, *build.get("cflags", []), *(["-fPIC"] if position_independent else []), *includes, "-c",
              str(directory / src), "-o", str(obj)])
        objects.append(obj)
    return objects


def link_arguments(directory: str | Path) -> list[str]:
    """The ``-l`` flags the package links with (libm)."""
    return [f"-l{lib}" for lib in read_package(directory)["build"].get("libraries", ["m"])]


def _gcc(arguments: list[str]) -> None:
    if shutil.which("gcc") is None:
        raise ExportError("gcc is not installed: software-in-the-loop needs it to build the exported C")
    done = subprocess.run(["gcc", *arguments], capture_output=True, text=True)
    if done.returncode != 0:
        first = next((line for line in done.stderr.splitlines() if "error" in line), done.stderr.strip()[:300])
        raise ExportError(f"gcc failed to build the exported C: {shown_text(first, 300)}")


def build_shared_library(directory: str | Path) -> Path:
    """Compile the package in ``directory`` (mavctl's files with ``-std=c99 -Wall -Wextra -Werror
    -O2``) into ``build/libmavctl_<digest>.so`` and return its path; the digest is that of the
    sources, so an unchanged package is not compiled again."""
    directory = Path(directory)
    build = read_package(directory)["build"]
    digest = hashlib.sha256()
    try:
        for name in sorted(p for p in directory.rglob("*") if p.is_file() and p.suffix in (".c", ".h")
                           and "build" not in p.relative_to(directory).parts):
            digest.update(str(name.relative_to(directory)).encode() + b"\0" + name.read_bytes())
    except OSError as exc:
        raise ExportError(f"{shown_text(directory)}: cannot read the sources: {exc.strerror}") from None
    digest.update(json.dumps(build, sort_keys=True).encode())
    out = directory / "build" / f"libmavctl_{digest.hexdigest()[:16]}.so"
    if not out.is_file():
        out.parent.mkdir(exist_ok=True)
        with tempfile.TemporaryDirectory(dir=out.parent) as tmp:
            staged = Path(tmp) / out.name
            objects = compile_objects(directory, tmp)
            _gcc(["-shared", "-o", str(staged), *map(str, objects), *link_arguments(directory)])
            os.replace(staged, out)
    return out


class CController:
    """The exported C law as a :class:`~mavctl.controllers.base.ControlLaw` (see the module docstring).

    Each instance has its own copy of the library, so its static state is its own.  ``step``
    refuses a state as the Python law does (:class:`~mavctl.errors.ArgumentError`); a step that
    returned 1 (MPC/NMPC fell back to the saturated LQR law) counts in :attr:`fallback_counts`.
    """

    #: the exported C laws take the current reference only (README "Trajectories"): no preview
    preview_samples = 0

    def __init__(self, library: Path, package: dict[str, Any], python: Controller | None = None,
                 directory: Path | None = None):
        self.package = package
        self.directory = directory
        self.python = python
        self.precision = package["precision"]
        self.inputs = tuple(i["name"] for i in package["inputs"])
        self.dt = package["dt"]
        self.name = f"{package['controller']} (C)"
        self._real = ctypes.c_double if self.precision == "double" else ctypes.c_float
        self._numpy = np.float64 if self.precision == "double" else np.float32
        with tempfile.TemporaryDirectory() as tmp:   # a private copy: dlopen shares one path's statics
            private = Path(tmp) / library.name
            shutil.copyfile(library, private)
            self._lib = ctypes.CDLL(str(private))
        pointer = ctypes.POINTER(self._real)
        self._lib.mavctl_step.argtypes = [pointer, pointer, pointer]
        self._lib.mavctl_step.restype = ctypes.c_int
        self._lib.mavctl_spec_hash.restype = ctypes.c_char_p
        self.spec_hash = self._lib.mavctl_spec_hash().decode()
        self._fallbacks: dict[str, int] = {}
        self.last_status = 0
        if self._lib.mavctl_init() != 0:
            raise ExportError(f"{self.name}: mavctl_init failed")

    def __getattr__(self, name: str) -> Any:
        if name in DESIGN_ATTRIBUTES and self.__dict__.get("python") is not None:
            return getattr(self.python, name)
        raise AttributeError(f"{type(self).__name__!r} has no attribute {name!r}"
                             + (" (load it with the Python controller to get its design)"
                                if name in DESIGN_ATTRIBUTES else ""))

    def _vector(self, v: np.ndarray) -> Any:
        return np.ascontiguousarray(v, dtype=self._numpy).ctypes.data_as(ctypes.POINTER(self._real))

    def step(self, x: np.ndarray, reference: np.ndarray | None = None) -> np.ndarray:
        """Input perturbations [SI] from the C law for the 12-state perturbation ``x`` (and reference)."""
        x = np.asarray(x, dtype=float)
        ref = None if reference is None else np.asarray(reference, dtype=float)
        for what, v in (("state", x), ("reference", ref)):
            if v is not None and v.shape != (len(STATES),):
                raise ArgumentError(f"{what} must have {len(STATES)} entries ({' '.join(STATES)}), got shape {v.shape}")
        xs = np.ascontiguousarray(x, dtype=self._numpy)
        rs = None if ref is None else np.ascontiguousarray(ref, dtype=self._numpy)
        out = np.zeros(len(self.inputs), dtype=self._numpy)
        status = self._lib.mavctl_step(self._vector(xs), None if rs is None else self._vector(rs), self._vector(out))
        self.last_status = status
        if status < 0:
            raise ArgumentError(f"controller {self.name!r}: the state or reference is not finite or beyond "
                                f"{STATE_LIMIT:g} × its scale: a controller takes finite states within "
                                f"{STATE_LIMIT:g} × their scales")
        if status == 1:
            self._fallbacks["LQR (C fallback)"] = self._fallbacks.get("LQR (C fallback)", 0) + 1
        return out.astype(float)

    def reset(self) -> None:
        """Clear the C law's integrators, warm starts and previous input."""
        self._lib.mavctl_reset()
        self._fallbacks = {}

    @property
    def fallback_counts(self) -> dict[str, int]:
        return dict(self._fallbacks)


def load(directory: str | Path, controller: Controller | None = None) -> CController:
    """Build (if needed) and open the export in ``directory`` as a :class:`CController`.

    controller : the Python controller the export should implement; when given, a package made
        from a different spec, vehicle or mavctl version (:func:`mavctl.export.controller_hash`)
        is an :class:`~mavctl.errors.ExportError`, and the CController carries its design.
    """
    package = read_package(directory)
    if controller is not None:
        if is_output_feedback(controller) != ("estimator" in package):
            raise ExportError(f"export in {shown_text(directory)} " + (
                "holds an estimator: run it on the sensors it was exported with (--sensors FILE)"
                if "estimator" in package else "has no estimator: re-export with the sensors "
                "(mavctl export … --sensors FILE) to run the law on the estimate in C"))
        expected = controller_hash(controller)
        if package.get("spec_hash") != expected:
            raise ExportError(f"export in {shown_text(directory)} was made from a different spec/vehicle (hash "
                              f"{str(package.get('spec_hash'))[:12]}…, this controller's {expected[:12]}…), re-export")
    c = CController(build_shared_library(directory), package, controller, Path(directory))
    if c.spec_hash != package.get("spec_hash"):
        raise ExportError(f"export in {shown_text(directory)}: the C sources (hash {c.spec_hash[:12]}…) and "
                          f"{JSON_FILE} ({str(package.get('spec_hash'))[:12]}…) are from different exports, re-export")
    return c


def tolerance(c_controller: CController) -> np.ndarray:
    """Per input, the largest difference [SI] from Python that counts as equal: the package's own
    ``input_tolerance`` (MPC/NMPC give their solver's), else :data:`DOUBLE_TOLERANCE`, or in
    single precision :data:`SINGLE_RELATIVE_TOLERANCE` × the input's half range."""
    inputs = c_controller.package["inputs"]
    given = c_controller.package.get("input_tolerance")
    if given is not None:
        return np.broadcast_to(np.asarray(given, dtype=float), (len(inputs),)).copy()
    if c_controller.precision == "double":
        return np.full(len(inputs), DOUBLE_TOLERANCE)
    return np.array([SINGLE_RELATIVE_TOLERANCE * 0.5 * (i["max"] - i["min"]) for i in inputs])


@dataclass(frozen=True)
class ImplementationDifference:
    """One run with the C law in the loop and the Python law stepped beside it on the same states.

    largest_input_difference : max over samples and inputs of |u_C − u_Python| [SI]
    largest_share : the same, each input's difference ÷ its tolerance (≤ 1: equal) [-]
    passed : the run's verdict (C in the loop)
    """

    scenario: str
    fidelity: str
    samples: int
    largest_input_difference: float
    largest_share: float
    passed: bool

    @property
    def agrees(self) -> bool:
        """The criterion :data:`CRITERION`: every input's difference within its tolerance."""
        return self.largest_share <= 1.0

    def to_dict(self) -> dict[str, Any]:
        return {"scenario": self.scenario, "fidelity": self.fidelity, "samples": self.samples,
                "largest_input_difference": self.largest_input_difference, "largest_share": self.largest_share,
                "agrees": self.agrees, "criterion": CRITERION, "passed": self.passed}


class SideBySide:
    """The C law in the loop, the Python law stepped on the same measured states beside it
    (:func:`side_by_side` runs it; :mod:`mavctl.sil_estimator` overrides :meth:`c_input`)."""

    def __init__(self, python: Any, c: Any):
        self.python, self.c = python, c
        self.inputs, self.dt, self.plant, self.name = c.inputs, c.dt, python.plant, c.name
        self.scale = tolerance(c)
        self.largest = self.share = 0.0

    def c_input(self, x: np.ndarray, reference: np.ndarray | None, u_python: np.ndarray) -> np.ndarray:
        """The C law's input for this sample (after the Python law's ``u_python``)."""
        return self.c.step(x, reference)

    def step(self, x: np.ndarray, reference: np.ndarray | None = None) -> np.ndarray:
        u_python = np.asarray(self.python.step(x, reference), dtype=float)
        u_c = self.c_input(x, reference, u_python)
        d = np.abs(u_c - u_python)
        self.largest = max(self.largest, float(d.max()))
        self.share = max(self.share, float((d / self.scale).max()))
        return u_c

    def reset(self) -> None:
        self.python.reset()
        self.c.reset()
        self.largest = self.share = 0.0

    @property
    def fallback_counts(self) -> dict[str, int]:
        return self.c.fallback_counts


def compare(controller: Controller, c_controller: CController, scenarios: Sequence[Scenario] | None = None,
            fidelities: Sequence[str] = ("linear", "averaged"),
            options: SimulationOptions = SimulationOptions()) -> list[ImplementationDifference]:
    """Run every scenario at every fidelity with ``c_controller`` in the loop and ``controller``
    stepped beside it on the same states: the largest input difference per run."""
    if tuple(controller.inputs) != tuple(c_controller.inputs):
        raise ArgumentError(f"the C controller's inputs {c_controller.inputs} differ from the Python "
                            f"controller's {tuple(controller.inputs)}")
    return side_by_side(SideBySide(controller, c_controller), scenarios, fidelities, options)


def side_by_side(law: Any, scenarios: Sequence[Scenario] | None, fidelities: Sequence[str],
                 options: SimulationOptions) -> list[ImplementationDifference]:
    """Every scenario at every fidelity with ``law`` (a C law with its Python law beside it: ``plant``,
    ``largest``, ``share``, ``reset``) in the loop: an :class:`ImplementationDifference` per run."""
    scenarios = load_scenarios() if scenarios is None else list(scenarios)
    out = []
    for scenario in scenarios:
        for fidelity in fidelities:
            run: Run = simulate(law, scenario, fidelity, plant=law.plant, options=options)
            v = verdict(compute_metrics(run, law.plant), run)
            out.append(ImplementationDifference(scenario.name, fidelity, run.samples, law.largest, law.share,
                                                v.passed))
    return out
