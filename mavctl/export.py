"""Placeholder on the exportmpc branch: the package writer is exportlin's (issue 15).

Only the contract's :class:`CSources` is defined here, exactly as in the shared contract, so
that :mod:`mavctl.export_mpc` can be written and tested before the branches merge.  At the
merge exportlin's ``mavctl/export.py`` replaces this file.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class CSources:
    """C sources of one exported law.

    files : relative path -> text, written into the package directory
    sources : the .c files to compile (relative paths)
    include_dirs : relative include directories
    cflags : extra compiler flags
    """

    files: dict[str, str]
    sources: tuple[str, ...]
    include_dirs: tuple[str, ...]
    cflags: tuple[str, ...] = ()
