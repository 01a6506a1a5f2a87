"""A controller as a self-contained package for the robot: ``controller.json`` and C99 sources.

:func:`export_controller` writes, into one directory,

- ``controller.json`` — everything needed to run the law anywhere: states and inputs with
  units, the trim kinematics, the state scales and limits, the sample time, the law (K, the
  integrators and their anti-windup rule; for MPC/NMPC their problem data), the mavctl
  version, the SHA-256 of each input file and ``spec_hash`` (:func:`law_hash`);
- with ``fmt="c"``: ``mavctl_controller.h`` (the C API below), the law's C sources
  (:mod:`mavctl.export_linear` for LQR, pole placement and ``from_gain`` laws;
  ``mavctl.export_mpc`` / ``mavctl.export_nmpc`` for MPC and NMPC), ``mavctl_spec_hash.h``
  (``MAVCTL_SPEC_HASH``) and, unless the law's sources define ``mavctl_spec_hash``, ``mavctl_hash.c``; a
  ``Makefile`` and a ``main.c`` example (the law-independent C text is in :mod:`mavctl.export_c`);
- for a law run on a Kalman estimate (:class:`~mavctl.output_feedback.OutputFeedback`, e.g. LQG) the
  estimator too: ``mavctl_estimator.h`` (the measurement vector and ``mavctl_step_measured``),
  its data and C (:mod:`mavctl.export_estimator`), and an ``estimator`` section in ``controller.json``.

The C API (``mavctl_controller.h``)::

    int  mavctl_init(void);     /* 0 on success; static storage only; calls mavctl_reset */
    void mavctl_reset(void);    /* integrators, warm starts, previous input cleared */
    int  mavctl_step(const mavctl_real state[MAVCTL_NX], const mavctl_real reference[MAVCTL_NX],
                     mavctl_real inputs[MAVCTL_NU]);
         /* 0 solved, 1 fell back to the saturated LQR law (MPC/NMPC), -1 state or reference
            refused (not finite, or beyond 1e6 x its scale; inputs not written);
            reference NULL: hover at the origin */
    const char *mavctl_spec_hash(void);   /* controller.json's spec_hash */

``mavctl_real`` is ``double``, or ``float`` with ``precision="single"`` (all arithmetic in it).
The Makefile compiles mavctl's own files (the sources at the package's top level: ``mavctl_*.c``,
``main.c``) with ``-std=c99 -Wall -Wextra -Werror -O2`` and exported solver code (in
subdirectories, e.g. ``osqp/``) with ``-std=c99 -O2`` (its own code, whose warnings are not
ours to fix), both with the generator's extra flags.
"""

from __future__ import annotations

import dataclasses
import glob
import hashlib
import importlib
import json
import os
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from . import __version__
from ._json import dumps
from ._output import _alive as alive
from ._schema import shown_text
from .controllers.base import INTEGRATED, STATE_LIMIT, Controller
from .errors import ExportError
from .export_c import (HASH_FILE, HASH_HEADER, HEADER_FILE, JSON_FILE, STRICT_CFLAGS, VENDOR_CFLAGS, CSources, c_array,
                       c_literal, defines_spec_hash, hash_header, hash_source, header_text, is_own_source, main_text,
                       makefile_text)
from .export_estimator import (estimator_json, estimator_sources, exportable_estimator, is_output_feedback,
                               measured_main_text)
from .scales import state_scales
from .signals import EXPORT_FORMATS, INPUT_UNITS, PRECISIONS, STATE_UNITS, STATES

#: re-exported for the law generators (mavctl.export_linear, export_mpc, export_nmpc) and mavctl.sil
__all__ = ["CSources", "ExportResult", "HASH_FILE", "HEADER_FILE", "JSON_FILE", "STRICT_CFLAGS", "VENDOR_CFLAGS",
           "c_array", "c_literal", "c_sources", "check_export_directory", "controller_hash", "controller_json",
           "export_controller", "header_text", "is_own_source", "law_hash", "package_files"]

#: the export format this module writes (controller.json "schema")
SCHEMA = 1
#: the controller kinds and the module (and function) that writes their C
GENERATORS: dict[str, tuple[str, str]] = {
    "lqr": ("mavctl.export_linear", "linear_sources"), "pole_placement": ("mavctl.export_linear", "linear_sources"),
    "from_gain": ("mavctl.export_linear", "linear_sources"), "open_loop": ("mavctl.export_linear", "linear_sources"),
    "mpc": ("mavctl.export_mpc", "mpc_sources"), "nmpc": ("mavctl.export_nmpc", "nmpc_sources")}
#: the module (and function) that adds a kind's own problem data to controller.json
JSON_EXTRAS: dict[str, tuple[str, str]] = {"mpc": ("mavctl.export_mpc", "mpc_json"),
                                           "nmpc": ("mavctl.export_nmpc", "nmpc_json")}


@dataclass(frozen=True)
class ExportResult:
    """What :func:`export_controller` wrote: the directory, its files (relative), the law's hash."""

    directory: Path
    files: tuple[str, ...]
    spec_hash: str
    kind: str
    fmt: str
    precision: str
    estimator: bool = False

    def to_dict(self) -> dict[str, Any]:
        return {"directory": str(self.directory), "files": list(self.files), "spec_hash": self.spec_hash,
                "kind": self.kind, "format": self.fmt, "precision": self.precision, "estimator": self.estimator}


# -- hashes -----------------------------------------------------------------------------

def law_hash(spec: bytes, vehicle: bytes, version: str = __version__, extra: bytes = b"") -> str:
    """SHA-256 (hex) of what defines an exported law: the spec's bytes, the vehicle's bytes, the
    mavctl version and ``extra`` (each part length-prefixed, so no two inputs collide)."""
    h = hashlib.sha256()
    for part in (spec, vehicle, version.encode(), extra):
        h.update(len(part).to_bytes(8, "little"))
        h.update(part)
    return h.hexdigest()


def _file_bytes(path: str | None) -> bytes:
    if not path:
        return b""
    try:
        return Path(path).read_bytes()
    except OSError:
        return b""


def _canonical(obj: Any) -> bytes:
    return json.dumps(obj, sort_keys=True, default=repr).encode()


def controller_hash(controller: Controller) -> str:
    """:func:`law_hash` of a controller: its spec file's bytes (and the spec as loaded, so an
    in-memory change counts), its vehicle file's bytes (and the vehicle as loaded), the plant's
    method and inputs; for a gain designed elsewhere the gain itself and dt in place of a spec; for
    a law on an estimate (OutputFeedback) the law's hash, the sensor set and the estimator's kind."""
    if is_output_feedback(controller):
        law, _kalman, P0 = exportable_estimator(controller)
        sensors = {"sensors": controller.sensors.to_dict(), "estimator": "kalman", "time_varying": P0 is not None}
        return law_hash(controller_hash(law).encode(), b"", extra=_canonical(sensors))
    spec, plant = controller.spec, controller.plant
    if spec is not None:
        described = {k: v for k, v in dataclasses.asdict(spec).items() if k != "path"}
        spec_bytes = _file_bytes(spec.path) + b"\0" + _canonical(described)
    else:
        spec_bytes = _canonical({"kind": controller.kind, "name": controller.name, "dt": controller.dt,
                                 "K": np.asarray(controller.K, dtype=float).tolist()})
    vehicle = {k: v for k, v in dataclasses.asdict(plant.vehicle).items() if k != "path"}
    vehicle_bytes = _file_bytes(plant.vehicle.path) + b"\0" + _canonical(vehicle)
    return law_hash(spec_bytes, vehicle_bytes, extra=_canonical({"method": plant.method, "inputs": plant.inputs}))


def _input_files(controller: Controller, extra: Sequence[str | Path]) -> dict[str, dict[str, str]]:
    """{role: {path, sha256}} of the spec, the vehicle and ``extra`` files."""
    out = {}
    named = [("spec", getattr(controller.spec, "path", None)), ("vehicle", controller.plant.vehicle.path)]
    named += [(f"input_{k}", str(p)) for k, p in enumerate(extra)]
    for role, path in named:
        if path and Path(path).is_file():
            out[role] = {"path": str(path), "sha256": hashlib.sha256(Path(path).read_bytes()).hexdigest()}
    return out


# -- controller.json --------------------------------------------------------------------

def _law(controller: Controller) -> dict[str, Any]:
    linear = controller.kind not in JSON_EXTRAS
    return {
        "form": ("u = -K e" if linear else f"the {controller.kind} problem below; K is its unconstrained LQR gain, "
                 "the saturated fallback law u = -K e") +
                ", e = (x - x_ref with the psi_b error wrapped to [-pi, pi) and the x, y error turned "
                "into the heading frame Rz(-psi_b)) followed by the integrators (integral action)",
        "K": np.asarray(controller.K, dtype=float).tolist(),
        "K_columns": controller.states,
        "integral_action": controller.integral,
        "integrated_states": list(INTEGRATED) if controller.integral else [],
        "integrator_update": "xi += sample_time * e[x, y, z] (heading frame)",
        "anti_windup": "conditional integration: the integrators hold while any command is outside "
                       "[min, max] of its input",
        "saturation": "the command is not clipped by the law; the actuators clip it to [min, max] and "
                      "to rate * sample_time from the previous applied input (rate null: no rate limit)",
        "reference_filter": {"alpha": controller.reference_filter_gain,
                             "update": "x_ref_f += alpha * (x_ref - x_ref_f) each sample, psi_b along the wrapped "
                                       "difference; x_ref_f = 0 after reset; the law uses x_ref_f (alpha 1: none)"},
    }


def controller_json(controller: Controller, precision: str = "double") -> dict[str, Any]:
    """The content of ``controller.json`` (without ``input_files``, which :func:`export_controller` adds)."""
    plant = controller.plant
    data: dict[str, Any] = {
        "schema": SCHEMA, "format": "mavctl-controller", "mavctl_version": __version__,
        "controller": controller.name, "kind": controller.kind, "plant": plant.vehicle.name,
        "design_model": controller.design_model_name, "precision": precision,
        "states": [{"name": s, "unit": STATE_UNITS[s]} for s in STATES],
        "inputs": [{"name": n, "unit": INPUT_UNITS.get(n, ""), **v} for n, v in plant.limits.to_dict().items()],
        "trim": plant.trim.to_dict(),
        "scaling": {"state_scales": state_scales(plant.vehicle, plant.flap_frequency).tolist(),
                    "state_scales_are": "U, U, U, n, n, n, 1 rad, 1 rad, 1 rad, R, R, R",
                    "state_limit": STATE_LIMIT,
                    "state_limit_is": "a state or reference beyond state_limit x its scale is refused"},
        "dt": controller.dt, "sample_time": controller.sample_time, "sample_wingbeats": controller.sample_wingbeats,
        "wingbeat": plant.dt, "law": _law(controller),
        "spec_hash": controller_hash(controller),
    }
    if controller.kind in JSON_EXTRAS:
        data.update(_generator(JSON_EXTRAS, controller.kind)(_law_of(controller)))
    if is_output_feedback(controller):   # the estimator's tolerance, or the solver's when larger
        estimator = estimator_json(controller, precision)
        estimator["input_tolerance"] = np.maximum(estimator["input_tolerance"],
                                                  data.get("input_tolerance", 0.0)).tolist()
        data.update(estimator)
    return data


# -- C ----------------------------------------------------------------------------------

def _generator(table: dict[str, tuple[str, str]], kind: str):
    module, function = table[kind]
    try:
        return getattr(importlib.import_module(module), function)
    except ModuleNotFoundError as exc:
        if exc.name != module:
            raise
        raise ExportError(f"export of {kind} controllers is not yet available ({module} is missing)") from None


def _law_of(controller: Controller) -> Controller:
    """The law itself: a law run on an estimate (OutputFeedback) is exported as its law plus its estimator."""
    return exportable_estimator(controller)[0] if is_output_feedback(controller) else controller


def c_sources(controller: Controller, precision: str = "double") -> CSources:
    """The C of ``controller``'s law by its kind (:data:`GENERATORS`), with the header and the hash file;
    for a law on an estimate, its estimator's C too (:mod:`mavctl.export_estimator`)."""
    if controller.kind not in GENERATORS:
        raise ExportError(f"controller {controller.name!r}: kind {controller.kind!r} cannot be exported "
                          f"(exportable: {', '.join(GENERATORS)})")
    law = _generator(GENERATORS, controller.kind)(_law_of(controller), precision)
    if is_output_feedback(controller):
        estimator = estimator_sources(controller, precision)
        law = CSources(files={**law.files, **estimator.files}, sources=law.sources + estimator.sources,
                       include_dirs=law.include_dirs, cflags=law.cflags)
    files = {**law.files, HEADER_FILE: header_text(controller, precision),
             HASH_HEADER: hash_header(controller_hash(controller))}
    sources = tuple(law.sources)
    if not defines_spec_hash(law):
        files[HASH_FILE] = hash_source()
        sources += (HASH_FILE,)
    return CSources(files=files, sources=sources, include_dirs=law.include_dirs, cflags=law.cflags)


# -- the package ------------------------------------------------------------------------

def check_export_directory(directory: str | Path) -> Path:
    """Refuse an output directory before any compute: it must be a directory or not exist, in an
    existing, writable parent.  Nothing is created here."""
    text = str(directory)
    if not text.strip():
        raise ExportError("-o: the output directory is empty; give a directory for the package")
    out = Path(text)
    quoted = shown_text(text)
    if out.exists() and not out.is_dir():
        raise ExportError(f"{quoted}: exists and is not a directory; give a directory for the package")
    parent = out.resolve().parent
    if not parent.is_dir():
        raise ExportError(f"{quoted}: the directory {shown_text(parent)} does not exist (create it first)")
    target = out if out.exists() else parent
    if not os.access(target, os.W_OK | os.X_OK):
        raise ExportError(f"{quoted}: cannot write in {shown_text(target)}")
    return out


def _check_choices(fmt: str, precision: str) -> None:
    if fmt not in EXPORT_FORMATS:
        raise ExportError(f"format {fmt!r} is not known (allowed: {', '.join(EXPORT_FORMATS)})")
    if precision not in PRECISIONS:
        raise ExportError(f"precision {precision!r} is not known (allowed: {', '.join(PRECISIONS)})")


def package_files(controller: Controller, fmt: str = "c", precision: str = "double",
                  inputs_files: Sequence[str | Path] = ()) -> dict[str, str]:
    """Relative path -> text of every file of the package (see the module docstring)."""
    _check_choices(fmt, precision)
    k_actuators = getattr(getattr(controller, "design", None), "K_actuators", None)
    if k_actuators is not None and np.size(k_actuators):
        raise ExportError(f"controller {controller.name!r}: a law designed with actuator states "
                          "(actuator_states = true) cannot be exported yet (its actuator copy is not in the package)")
    data = controller_json(controller, precision)
    data["input_files"] = _input_files(controller, inputs_files)
    files: dict[str, str] = {}
    if fmt == "c":
        sources = c_sources(controller, precision)
        data["build"] = {"sources": list(sources.sources), "include_dirs": list(sources.include_dirs),
                         "cflags": list(sources.cflags), "strict_cflags": list(STRICT_CFLAGS),
                         "vendor_cflags": list(VENDOR_CFLAGS), "libraries": ["m"]}
        files.update(sources.files)
        files["Makefile"] = makefile_text(sources)
        files["main.c"] = measured_main_text(controller) if is_output_feedback(controller) else \
            main_text(controller, precision)
    files[JSON_FILE] = dumps(data) + "\n"
    return files


def _staging(out: Path, pid: int) -> Path:
    """The directory beside ``out`` that process ``pid`` writes a package into before it is moved."""
    return out.resolve().parent / f".{out.name}.{pid}.tmp"


def _remove_stale_staging(out: Path) -> None:
    """Remove the staging directories of ``out`` left by processes that no longer run (killed exports)."""
    for entry in out.resolve().parent.glob(f".{glob.escape(out.name)}.*.tmp"):
        pid = entry.name[len(out.name) + 2:-4]
        if pid.isdigit() and entry.is_dir() and not alive(int(pid)):
            shutil.rmtree(entry, ignore_errors=True)


def export_controller(controller: Controller, directory: str | Path, *, fmt: str = "c", precision: str = "double",
                      inputs_files: Sequence[str | Path] = ()) -> ExportResult:
    """Write the package of ``controller`` into ``directory`` (created if missing; files of an
    earlier export replaced, ``controller.json`` last).  Every file is written to a temporary
    directory beside it first (``.<name>.<pid>.tmp``, removed on failure, and by the next export
    when its process was killed), so a failure leaves nothing half-written."""
    out = check_export_directory(directory)
    files = package_files(controller, fmt, precision, inputs_files)
    _remove_stale_staging(out)
    staging = _staging(out, os.getpid())
    shutil.rmtree(staging, ignore_errors=True)
    try:
        for rel, text in files.items():
            path = staging / rel
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(text)
        if not out.exists():
            os.rename(staging, out)
        else:
            for rel in sorted(files, key=lambda r: r == JSON_FILE):
                (out / rel).parent.mkdir(parents=True, exist_ok=True)
                os.replace(staging / rel, out / rel)
    except OSError as exc:
        raise ExportError(f"{shown_text(out)}: cannot write the package: {exc.strerror or shown_text(exc)}") from None
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    spec_hash = json.loads(files[JSON_FILE])["spec_hash"]
    return ExportResult(directory=out, files=tuple(files), spec_hash=spec_hash, kind=controller.kind, fmt=fmt,
                        precision=precision, estimator=is_output_feedback(controller))
