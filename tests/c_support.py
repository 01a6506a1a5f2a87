"""Build exported C sources (:class:`mavctl.export.CSources`) with gcc and load them with ctypes.

A small harness for the tests of the exported laws until ``mavctl.sil.build_shared_library``
(exportlin) is on main: mavctl's own files are compiled with ``-std=c99 -Wall -Wextra -Werror``,
the vendor solver code (paths under ``osqp/`` or ``casadi/``) with ``-std=c99`` and warnings
allowed, then linked into one shared library.
"""

from __future__ import annotations

import ctypes
import subprocess
from pathlib import Path

import numpy as np

STRICT = ("-std=c99", "-Wall", "-Wextra", "-Werror", "-O2", "-fPIC")
VENDOR = ("-std=c99", "-fPIC", "-w")
VENDOR_DIRS = ("osqp/", "casadi/")


def write_sources(sources, directory: Path) -> Path:
    directory = Path(directory)
    for rel, text in sources.files.items():
        path = directory / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    return directory


def build(sources, directory: Path, name: str = "libmavctl.so", vendor_optimization: str = "-O2") -> Path:
    """Write ``sources`` into ``directory``, compile every .c, link ``name``; returns its path.

    ``vendor_optimization``: for the vendor code (the tests compile CasADi's 1.7 MB with -O0: 10 s
    instead of a minute; on x86-64 (SSE2, no FMA contraction without -march) the arithmetic is the same)."""
    directory = write_sources(sources, directory)
    includes = [f"-I{directory / d}" for d in sources.include_dirs]
    objects = []
    for i, rel in enumerate(sources.sources):
        flags = (*VENDOR, vendor_optimization) if rel.startswith(VENDOR_DIRS) else STRICT
        obj = directory / f"obj_{i}.o"
        _run(["gcc", *flags, *sources.cflags, *includes, "-c", str(directory / rel), "-o", str(obj)])
        objects.append(str(obj))
    library = directory / name
    _run(["gcc", "-shared", "-o", str(library), *objects, "-lm"])
    return library


def _run(command: list[str]) -> None:
    done = subprocess.run(command, capture_output=True, text=True)
    if done.returncode:
        raise AssertionError(f"{' '.join(command)} failed:\n{done.stderr}")


class CLaw:
    """The loaded library as a step function: ``step(x, reference) -> (return code, inputs)``."""

    def __init__(self, library: Path, n_inputs: int, single: bool = False):
        self.lib = ctypes.CDLL(str(library))
        self.real = ctypes.c_float if single else ctypes.c_double
        self.dtype = np.float32 if single else np.float64
        self.m = n_inputs
        pointer = ctypes.POINTER(self.real)
        self.lib.mavctl_step.argtypes = [pointer, pointer, pointer]
        self.lib.mavctl_step.restype = ctypes.c_int
        self.lib.mavctl_spec_hash.restype = ctypes.c_char_p
        assert self.lib.mavctl_init() == 0
        self._u = np.zeros(n_inputs, dtype=self.dtype)
        self._ptr = pointer

    def reset(self) -> None:
        self.lib.mavctl_reset()

    def step(self, x, reference=None) -> tuple[int, np.ndarray]:
        x = np.ascontiguousarray(x, dtype=self.dtype)
        ref = None if reference is None else np.ascontiguousarray(reference, dtype=self.dtype)
        code = self.lib.mavctl_step(x.ctypes.data_as(self._ptr),
                                    None if ref is None else ref.ctypes.data_as(self._ptr),
                                    self._u.ctypes.data_as(self._ptr))
        return code, self._u.astype(float)

    def last(self) -> tuple[int, int, int]:
        """(status, iterations, fallback) of the last MPC sample (``mavctl_mpc_last``)."""
        values = [ctypes.c_int() for _ in range(3)]
        self.lib.mavctl_mpc_last(*[ctypes.byref(v) for v in values])
        return tuple(v.value for v in values)


class CControlLaw:
    """A loaded C law as a :class:`mavctl.controllers.ControlLaw` (runs in ``simulate``), counting
    the samples whose return code was 1 (the saturated-LQR fallback) in ``fallback_counts``."""

    def __init__(self, law: CLaw, controller):
        self.law, self.inputs, self.dt, self.plant = law, controller.inputs, controller.dt, controller.plant
        self.name = f"{controller.name}[C]"
        self.fallback_counts: dict[str, int] = {}

    def step(self, x, reference=None):
        code, u = self.law.step(x, reference)
        if code == 1:
            self.fallback_counts["saturated LQR"] = self.fallback_counts.get("saturated LQR", 0) + 1
        assert code in (0, 1), f"mavctl_step returned {code}"
        return u

    def reset(self):
        self.law.reset()
        self.fallback_counts = {}


class Shadow:
    """The Python law in ``simulate``, the C law stepped beside it on the same measured states and
    references.  Since :meth:`reset`: ``worst`` (max |Δu| / half range), ``fell_back`` (per sample,
    whether the Python law fell back to its saturated LQR law: ``fallbacks(controller)``, a running
    count, moved) and ``codes`` (C's return codes)."""

    def __init__(self, controller, law: CLaw, fallbacks):
        self.controller, self.law, self._fallbacks = controller, law, fallbacks
        self.inputs, self.dt, self.plant, self.name = controller.inputs, controller.dt, controller.plant, controller.name
        lim = controller.plant.limits
        self.scale = 0.5 * (lim.upper - lim.lower)
        self.reset()

    @property
    def fallback_counts(self):
        return self.controller.fallback_counts

    def reset(self):
        self.controller.reset()
        self.law.reset()
        self.worst, self.fell_back, self.codes = 0.0, [], []

    def step(self, x, reference=None):
        before = self._fallbacks(self.controller)
        u = self.controller.step(x, reference)
        self.fell_back.append(int(self._fallbacks(self.controller) != before))
        code, uc = self.law.step(x, reference)
        self.codes.append(code)
        self.worst = max(self.worst, float(np.max(np.abs(uc - u) / self.scale)))
        return u

    def over(self, states, references=None):
        """Both laws from reset over ``states`` (up to the first non-finite one); returns self."""
        self.reset()
        for k, x in enumerate(states):
            if not np.all(np.isfinite(x)):
                break
            self.step(x, None if references is None else references[k])
        return self


def run_beside(controller, law: CLaw, fallbacks, scenario, fidelity: str) -> Shadow:
    """The Python law in closed loop (``simulate``) with the C law stepped beside it."""
    from mavctl.closed_loop import simulate

    shadow = Shadow(controller, law, fallbacks)
    simulate(shadow, scenario, fidelity)
    return shadow
