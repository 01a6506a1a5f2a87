"""The argument types of the ``mavctl`` command line: every range is checked when the command
line is parsed, before any compute, and a bad value is argparse's one-line usage error (exit 2).
"""

from __future__ import annotations

import argparse
import math
from typing import Callable

from ._schema import shown
from .errors import ArgumentError
from .jobs import MAX_WORKERS  # noqa: F401 - the parser's bound on --workers
from .scheduler import MAX_SAMPLES, check_scheduler as _connect, parse_scheduler_address

#: seconds to wait for a Dask scheduler before giving up
SCHEDULER_TIMEOUT = 10.0


def integer(lo: int, hi: int, what: str = "") -> Callable[[str], int]:
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be an integer in {lo} … {hi}{what}, got {shown(text)}") from None
        if not lo <= value <= hi:
            raise argparse.ArgumentTypeError(f"must be in {lo} … {hi}{what}, got {value}")
        return value
    return parse


def real(lo: float, hi: float, hi_open: bool = False) -> Callable[[str], float]:
    bound = f"in [{lo:g}, {hi:g}{')' if hi_open else ']'}" if math.isfinite(hi) else f">= {lo:g} and finite"

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be a number {bound}, got {shown(text)}") from None
        if not (math.isfinite(value) and lo <= value and (value < hi if hi_open else value <= hi)):
            raise argparse.ArgumentTypeError(f"must be a number {bound}, got {shown(text)}")
        return value
    return parse


def scheduler_address(text: str) -> str:
    """``tcp://host:port`` or ``tls://host:port`` (the syntax; the connection is checked later)."""
    try:
        return parse_scheduler_address(text)
    except ArgumentError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def check_scheduler(address: str | None) -> None:
    """Connect to the Dask scheduler before any compute (:func:`mavctl.scheduler.check_scheduler`)."""
    if address is not None:
        _connect(address, SCHEDULER_TIMEOUT)
