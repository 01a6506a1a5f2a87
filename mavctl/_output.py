"""Output files: checking a path before any compute, and writing it atomically.

A file is written to a temporary file beside the target, ``.<name>.<pid>.tmp``, created
with the user's umask (``0o666 & ~umask``, 0644 under umask 022), flushed to disk and
renamed over the target in one step (:func:`os.replace`), so a reader sees either the
old file or the complete new one.  The temporary name carries the writing process's id:
temporaries left by a process that died (SIGKILL, power loss) are removed at the next
write into the same directory, and a supervising parent removes those of its child.
"""

from __future__ import annotations

import os
import re
from pathlib import Path
from typing import Callable, TypeVar

from ._schema import IDENTIFIER_RULE, identifier, shown, shown_text
from .errors import ArgumentError
from .vehicle import Vehicle, bundled_vehicles

T = TypeVar("T")


def temp_path(target: Path, pid: int | None = None, probe: bool = False) -> Path:
    """The temporary file a process ``pid`` (default: this one) writes ``target`` through (or, with
    ``probe``, tests that the directory is writable with)."""
    return target.parent / f".{target.name}{'.probe' if probe else ''}.{os.getpid() if pid is None else pid}.tmp"


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process
        return True
    return True


def remove_temps(folder: Path, suffix: str, pid: int | None = None) -> list[Path]:
    """Remove the temporaries ``.<name><suffix>[.probe].<pid>.tmp`` in ``folder``: of process ``pid``, or
    (``pid`` None) of every process that no longer runs.  Returns what was removed."""
    pattern = re.compile(rf"\..+{re.escape(suffix)}(?:\.probe)?\.(\d+)\.tmp")
    removed = []
    try:
        entries = list(folder.iterdir())
    except OSError:
        return removed
    for entry in entries:
        m = pattern.fullmatch(entry.name)
        if not m:
            continue
        owner = int(m.group(1))
        if (owner == pid) if pid is not None else (owner != os.getpid() and not _alive(owner)):
            try:
                entry.unlink()
                removed.append(entry)
            except OSError:
                pass
    return removed


def check_output_path(path: str | Path, suffix: str, create_parent: bool = False) -> Path:
    """Refuse an output path before any compute; returns it as a :class:`Path`.

    The path must not be empty, must end in ``suffix``, must not be a directory or another
    non-regular file, and its parent must be an existing, writable directory — or, with
    ``create_parent`` (the documented default folder ``reports/``), one that can be created in
    an existing writable directory.  Nothing is created here.
    """
    try:
        return _checked_output_path(path, suffix, create_parent)
    except OSError as exc:  # e.g. a name too long for the file system
        raise ArgumentError(f"{shown_text(path)}: not a usable output path: {exc.strerror or shown_text(exc)}") from None


def _checked_output_path(path: str | Path, suffix: str, create_parent: bool) -> Path:
    text = str(path)
    if not text.strip():
        raise ArgumentError("-o/--output: the output path is empty; give a file name ending in " + suffix)
    out = Path(text)
    quoted = shown_text(text)
    if out.is_dir() or text.endswith(("/", os.sep)):
        raise ArgumentError(f"{quoted}: is a directory; give a file name ending in {suffix}")
    if out.suffix.lower() != suffix:
        raise ArgumentError(f"{quoted}: the output is a {suffix[1:].upper()}; give a path ending in {suffix}")
    if out.exists() and not out.is_file():
        raise ArgumentError(f"{quoted}: exists and is not a regular file")
    folder = out.parent
    if not folder.exists() and create_parent:
        folder = folder.parent
    if not folder.is_dir():
        raise ArgumentError(f"{quoted}: the directory {shown_text(out.parent)} does not exist (create it first)")
    probe = temp_path(folder / out.name, probe=True)
    try:  # the only sure test of writability (root, read-only file systems, /proc)
        probe.unlink(missing_ok=True)
        os.close(os.open(probe, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600))
        probe.unlink()
    except OSError as exc:
        raise ArgumentError(f"{quoted}: cannot write in the directory {shown_text(folder)}: "
                            f"{exc.strerror or shown_text(exc)}") from None
    return out


def write_atomically(target: Path, write: Callable[[Path], T], create_parent: bool = False) -> T:
    """Call ``write(temporary_path)`` and rename the result over ``target``; returns what ``write``
    returns.  On any failure or interrupt the temporary file is removed; an :class:`OSError`
    (disk full, permission denied) becomes one :class:`ArgumentError` line."""
    if create_parent:
        target.parent.mkdir(exist_ok=True)
    remove_temps(target.parent, target.suffix)
    tmp = temp_path(target)
    try:
        tmp.unlink(missing_ok=True)  # left by an earlier process with this id
        os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))  # the umask applies
        result = write(tmp)
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, target)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise ArgumentError(f"{shown_text(target)}: cannot write: {exc.strerror or shown_text(exc)}") from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return result


#: the folder of the default report paths, relative to the working directory (created when missing)
REPORTS_DIR = Path("reports")


def default_report_path(plant: Vehicle | str | Path) -> Path:
    """``reports/<stem>.pdf`` for the PLANT argument: a bundled name, or the stem of the vehicle file
    (for a :class:`Vehicle`, of the file it was loaded from).  The stem must be a safe name."""
    source = plant.path if isinstance(plant, Vehicle) else str(plant)
    stem = Path(source).stem if source else ""
    if identifier(stem) is not None:
        raise ArgumentError(f"{shown(stem)}: the file name gives no safe default report name "
                            f"(allowed: {IDENTIFIER_RULE}); give -o/--output FILE.pdf")
    return REPORTS_DIR / f"{stem}.pdf"


def report_path(plant: Vehicle | str | Path, path: str | Path | None = None) -> Path:
    """The checked output path of a report (:func:`check_output_path`), before any
    compute: ``path``, or :func:`default_report_path` whose folder ``reports/`` may yet be created."""
    if path is not None:
        return check_output_path(path, ".pdf")
    return check_output_path(default_report_path(plant), ".pdf", create_parent=True)


def report_targets(plant: str | None, all_plants: bool, output: str | None) -> list[tuple[str, Path]]:
    """(PLANT, checked output path) of each report of ``mavctl report [PLANT | --all] [-o FILE]``."""
    if all_plants and plant:
        raise ArgumentError("give a PLANT or --all, not both")
    if not all_plants and not plant:
        raise ArgumentError("give a PLANT (bundled name or vehicle file) or --all")
    if all_plants and output is not None:
        raise ArgumentError("-o/--output names one file; with --all the reports go to reports/<plant>.pdf")
    plants = bundled_vehicles() if all_plants else [plant]
    return [(p, report_path(p, output)) for p in plants]


def remove_outputs(outputs: list[Path], new_dirs: set[Path], child: int) -> None:
    """After process ``child`` was killed: remove its temporaries beside ``outputs``, and the
    directories of ``new_dirs`` (``reports/``, created by it) when empty."""
    for path in outputs:
        remove_temps(path.parent, path.suffix, pid=child)
    for folder in new_dirs:
        try:
            folder.rmdir()  # only succeeds when empty
        except OSError:
            pass
