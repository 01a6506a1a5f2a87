"""Provenance of a result: what produced it, from which inputs, how.

A :class:`Provenance` holds the mavctl version, the Python version and the versions of the
numerical dependencies (:data:`DEPENDENCIES`), a SHA-256 of each input file (vehicle,
controller specs, scenarios, perturbation table, sensor and actuator files — roles
:data:`SENSORS_ROLE`, :data:`ACTUATORS_ROLE`), the command line (``sys.argv`` when run from
the ``mavctl`` command, :data:`PYTHON_API` otherwise) and the random seeds.  The report prints
it; any JSON output can carry :meth:`Provenance.to_dict`.  Light imports only: nothing of the
pipeline.
"""

from __future__ import annotations

import hashlib
import platform
import shlex
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any, Iterable, Mapping, Protocol

from . import __version__

__all__ = ["ACTUATORS_ROLE", "DEPENDENCIES", "PYTHON_API", "SENSORS_ROLE", "InputFile", "Provenance",
           "cli_command_line", "dependency_versions", "file_sha256", "provenance"]

#: the distributions whose versions a result depends on (python-control is ``control``)
DEPENDENCIES: tuple[str, ...] = ("numpy", "scipy", "control", "casadi", "osqp", "matplotlib")
#: the command line of a result computed by calling the library from Python
PYTHON_API = "python API"
#: the roles of the sensor and actuator files among a result's inputs
SENSORS_ROLE = "sensors"
ACTUATORS_ROLE = "actuators"


class _Readable(Protocol):  # a Path, or an importlib.resources Traversable (a bundled data file)
    def read_bytes(self) -> bytes: ...


@dataclass(frozen=True)
class InputFile:
    """One input: ``role`` (vehicle, spec, scenarios, perturbation), where it came from, its SHA-256
    (hex; "" when it was not a file, e.g. scenarios given as objects)."""

    role: str
    path: str
    sha256: str

    def to_dict(self) -> dict[str, str]:
        return {"role": self.role, "path": self.path, "sha256": self.sha256}


@dataclass(frozen=True)
class Provenance:
    """Versions, input-file hashes, command line and seeds of a result.

    dependencies : ((distribution, version), ...) of :data:`DEPENDENCIES`
    seeds : ((what, seed), ...) e.g. ("Monte Carlo", 0)
    """

    mavctl_version: str
    python_version: str
    dependencies: tuple[tuple[str, str], ...]
    inputs: tuple[InputFile, ...]
    command_line: str
    seeds: tuple[tuple[str, int], ...]

    def input_file(self, role: str) -> InputFile | None:
        """The first input of ``role`` (e.g. :data:`SENSORS_ROLE`), None when there is none."""
        return next((f for f in self.inputs if f.role == role), None)

    def to_dict(self) -> dict[str, Any]:
        return {"mavctl_version": self.mavctl_version, "python_version": self.python_version,
                "dependencies": dict(self.dependencies), "inputs": [f.to_dict() for f in self.inputs],
                "command_line": self.command_line, "seeds": dict(self.seeds)}


def dependency_versions(names: Iterable[str] = DEPENDENCIES) -> tuple[tuple[str, str], ...]:
    """(name, installed version) of each distribution; "not installed" where it is missing."""
    out = []
    for name in names:
        try:
            out.append((name, metadata.version(name)))
        except metadata.PackageNotFoundError:
            out.append((name, "not installed"))
    return tuple(out)


def file_sha256(source: Path | str | _Readable) -> str:
    """The SHA-256 (hex) of a file's bytes."""
    data = Path(source).read_bytes() if isinstance(source, (str, Path)) else source.read_bytes()
    return hashlib.sha256(data).hexdigest()


def cli_command_line(argv: Iterable[str]) -> str:
    """The command line as a shell would take it back (``shlex.join``), the program as ``mavctl``."""
    args = list(argv)
    return shlex.join(["mavctl", *args[1:]]) if args else "mavctl"


def provenance(inputs: Iterable[tuple[str, str, Path | str | _Readable | None]], seeds: Mapping[str, int],
               command_line: str | None = None) -> Provenance:
    """The provenance of a result.

    inputs : (role, shown path, readable source or None) per input file; None: not a file (no hash)
    seeds : the random seeds, by what they seed
    command_line : the command as run (:func:`cli_command_line`); None: :data:`PYTHON_API`
    """
    files = tuple(InputFile(role, shown, "" if src is None else file_sha256(src)) for role, shown, src in inputs)
    return Provenance(mavctl_version=__version__, python_version=platform.python_version(),
                      dependencies=dependency_versions(), inputs=files,
                      command_line=PYTHON_API if command_line is None else command_line,
                      seeds=tuple((k, int(v)) for k, v in seeds.items()))
