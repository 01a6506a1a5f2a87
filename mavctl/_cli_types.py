"""The argument types of the ``mavctl`` command line: every range is checked when the command
line is parsed, before any compute, and a bad value is argparse's one-line usage error (exit 2).
"""

from __future__ import annotations

import argparse
import math
import os
import re
from typing import Callable

from ._schema import shown

#: the most worker processes a Monte Carlo may start: min(64, 4 × the machine's cores)
MAX_WORKERS = min(64, 4 * (os.cpu_count() or 1))
#: the most Monte Carlo samples one run may draw
MAX_SAMPLES = 100_000
#: seconds to wait for a Dask scheduler before giving up
SCHEDULER_TIMEOUT = 10.0
_SCHEDULER = re.compile(r"(tcp|tls)://(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9](?:[A-Za-z0-9.-]{0,252}))(?::(\d{1,5}))")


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
    m = _SCHEDULER.fullmatch(text)
    if not m or not 1 <= int(m.group(3)) <= 65535:
        raise argparse.ArgumentTypeError(f"{shown(text)} is not a scheduler address "
                                         "(expected tcp://HOST:PORT or tls://HOST:PORT, port 1 … 65535)")
    return text


def check_scheduler(address: str | None) -> None:
    """Connect to the Dask scheduler before any compute (:func:`mavctl.robustness.check_scheduler`)."""
    if address is None:
        return
    from . import robustness

    check = getattr(robustness, "check_scheduler", None)  # the Dask work of issue 11 adds it
    if check is not None:
        check(address, SCHEDULER_TIMEOUT)
