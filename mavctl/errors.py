"""The exception family of mavctl.

Every error that a user's input can cause is a :class:`MavctlError`; the CLI turns
any of them into one line on stderr and exit status 2.  The subclasses say which
step of the pipeline refused the input.
"""

from __future__ import annotations


class MavctlError(Exception):
    """Base class of all errors caused by user input or an impossible request."""


class VehicleFileError(MavctlError, ValueError):
    """A vehicle file is missing, not TOML, or holds a key or value that is not allowed."""


class SpecFileError(MavctlError, ValueError):
    """A controller spec or scenario file is malformed."""


class TrimError(MavctlError, ValueError):
    """The hover cannot be trimmed within the vehicle's limits."""


class NotStabilizableError(MavctlError, ValueError):
    """The chosen inputs leave an unstable mode uncontrollable."""


class ArgumentError(MavctlError, ValueError):
    """A function or CLI argument is outside what is allowed."""


class ExportError(MavctlError, ValueError):
    """An exported controller cannot be written, built or loaded, or was made from another spec or vehicle."""
