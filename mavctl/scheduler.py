"""Dask schedulers for distributed Monte Carlo campaigns: the address, TLS, and a check before any compute.

A scheduler is given as ``tcp://HOST:PORT`` or ``tls://HOST:PORT``.  For ``tls://`` the client uses
Dask's configured security (:class:`distributed.security.Security` reads ``distributed.comm.tls``
of the Dask configuration, e.g. from the environment variables
``DASK_DISTRIBUTED__COMM__TLS__CA_FILE``, ``DASK_DISTRIBUTED__COMM__TLS__CLIENT__CERT`` and
``DASK_DISTRIBUTED__COMM__TLS__CLIENT__KEY``).  A scheduler must be trusted: the campaign and its
results travel to and from it by pickle, so whoever runs the scheduler (or its workers) can run
code in this process.
"""

from __future__ import annotations

import re
import warnings
from typing import Any

from ._schema import shown, shown_text
from .errors import ArgumentError

__all__ = ["MAX_SAMPLES", "check_scheduler", "distributed_module", "parse_scheduler_address", "scheduler_security"]

#: the most Monte Carlo samples one campaign may draw (checked before any compute)
MAX_SAMPLES: int = 100_000

#: the address forms of a Dask scheduler that :func:`check_scheduler` takes
_SCHEDULER = re.compile(r"(tcp|tls)://(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9]([A-Za-z0-9.-]{0,252}[A-Za-z0-9])?):([0-9]{1,5})")


def scheduler_security(address: str):
    """Dask's :class:`distributed.security.Security` for ``address``: for ``tls://`` the TLS files of
    the Dask configuration (``distributed.comm.tls.*``, e.g. the environment variables
    ``DASK_DISTRIBUTED__COMM__TLS__CA_FILE``, ``…__CLIENT__CERT``, ``…__CLIENT__KEY``); None for ``tcp://``."""
    if not address.startswith("tls://"):
        return None
    from distributed.security import Security

    security = Security()
    if not security.tls_ca_file or not security.tls_client_cert:
        raise ArgumentError(f"scheduler {address}: a tls:// address needs Dask's TLS settings: set "
                            "DASK_DISTRIBUTED__COMM__TLS__CA_FILE, DASK_DISTRIBUTED__COMM__TLS__CLIENT__CERT "
                            "(and __CLIENT__KEY) or distributed.comm.tls in the Dask configuration")
    return security


def distributed_module():
    """The ``distributed`` package, or a one-line :class:`ArgumentError` naming the extra to install."""
    try:
        import distributed
    except ImportError:
        raise ArgumentError("a Dask scheduler was given but dask.distributed is not installed "
                            "(pip install 'mavctl[dask]')") from None
    return distributed


def parse_scheduler_address(address: Any) -> str:
    """``address`` if it is ``tcp://HOST:PORT`` or ``tls://HOST:PORT`` (port 1-65535), else a
    one-line :class:`ArgumentError`.  Only the syntax: :func:`check_scheduler` also connects."""
    m = _SCHEDULER.fullmatch(address) if isinstance(address, str) else None
    if m is None or not 1 <= int(m.group(4)) <= 65535:
        raise ArgumentError(f"scheduler address {shown(address)} is not tcp://HOST:PORT or tls://HOST:PORT "
                            "(port 1-65535)")
    return address


def check_scheduler(address: Any, timeout: float = 5.0) -> None:
    """Check a Dask scheduler before any compute: the address is ``tcp://host:port`` or
    ``tls://host:port`` (Dask's TLS settings, :func:`scheduler_security`), and a client connects
    within ``timeout`` [s]; else one-line :class:`ArgumentError`.  The scheduler must be trusted:
    the campaign and its results travel to and from it by pickle."""
    text = shown(parse_scheduler_address(address))
    distributed = distributed_module()
    security = scheduler_security(address)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            distributed.Client(address, timeout=timeout, security=security, set_as_default=False).close()
    except Exception as exc:  # noqa: BLE001 - any failure to connect is the one-line answer
        reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ArgumentError(f"scheduler {text} is not reachable within {timeout:g} s ({shown_text(reason)})") from None
