"""Finding bundled data (vehicle files, controller specs) and reading TOML files.

Bundled files live at the top of the source tree (``plants/``, ``controllers/``) and
are copied into the wheel as ``mavctl/_bundled/<kind>/``; both places are searched,
so names resolve from a checkout and after ``pip install .`` alike.
"""

from __future__ import annotations

import tomllib
from importlib import resources
from pathlib import Path

from ._schema import shown, shown_text
from .errors import MavctlError

_PACKAGE_DIR = Path(__file__).resolve().parent


def bundled_dir(kind: str) -> Path | None:
    """The folder holding the bundled files of ``kind`` ("plants", "controllers"), or None."""
    for candidate in (_PACKAGE_DIR / "_bundled" / kind, _PACKAGE_DIR.parent / kind):
        if candidate.is_dir():
            return candidate
    return None


def bundled_names(kind: str) -> list[str]:
    """Names (file stems) of the bundled TOML files of ``kind``, sorted."""
    folder = bundled_dir(kind)
    return sorted(p.stem for p in folder.glob("*.toml")) if folder else []


def resolve(spec: str | Path, kind: str, error: type[MavctlError]) -> Path:
    """Turn a bundled name or a path into the path of an existing TOML file.

    A string that names an existing file, ends in ``.toml`` or contains a path
    separator is taken as a path; anything else is looked up among the bundled
    files of ``kind``.
    """
    text = str(spec)
    path = Path(text)
    if path.is_file():
        return path
    if text.endswith(".toml") or "/" in text or "\\" in text:
        raise error(f"{shown_text(text)}: no such file")
    folder = bundled_dir(kind)
    if folder is not None and (folder / f"{text}.toml").is_file():
        return folder / f"{text}.toml"
    names = ", ".join(bundled_names(kind)) or "none"
    raise error(f"{shown(text)} is neither a file nor a bundled {kind[:-1]} name (bundled: {names})")


def read_toml(path: Path, error: type[MavctlError]) -> dict:
    """Parse a TOML file, turning read and syntax errors into ``error`` (one line, quoting at most
    :data:`~mavctl._schema.SHOWN_LENGTH` characters of what it cites)."""
    try:
        with open(path, "rb") as handle:
            return tomllib.load(handle)
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{shown_text(path)}: not valid TOML: {shown_text(exc)}") from None
    except ValueError as exc:  # e.g. an integer of more than sys.get_int_max_str_digits() digits
        raise error(f"{shown_text(path)}: not valid TOML: {shown_text(exc)}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise error(f"{shown_text(path)}: cannot read file: {shown_text(exc)}") from None


def read_toml_or_packaged(path: str | Path | None, packaged: str, label: str,
                          error: type[MavctlError]) -> tuple[dict, str]:
    """(parsed TOML, its name for messages): the file ``path``, or (``path`` None) the file
    ``packaged`` shipped in ``mavctl/data``, named ``label`` in messages (e.g. "<default scenarios>")."""
    if path is None:
        with resources.as_file(resources.files("mavctl.data").joinpath(packaged)) as p:
            return read_toml(Path(p), error), label
    p = Path(path)
    if not p.is_file():
        raise error(f"{shown_text(p)}: no such file")
    return read_toml(p, error), str(p)
