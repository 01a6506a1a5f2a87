"""Elementwise maths that works on numpy arrays and CasADi expressions alike.

The kinematics and the force coefficients are written once against this module so
the same formulas serve numerical averages (numpy) and the symbolic blade-element
model (CasADi), whose exact derivatives the plants and controllers use.
"""

from __future__ import annotations

import sys

import numpy as np


def _casadi():
    return sys.modules["casadi"]  # imported by whoever built the symbolic argument


def is_symbolic(*args) -> bool:
    """Whether any argument is a CasADi object (none can be before CasADi is imported, so
    this module does not import it: ``mavctl --help`` should not wait for CasADi)."""
    ca = sys.modules.get("casadi")
    return ca is not None and any(isinstance(a, (ca.SX, ca.MX, ca.DM)) for a in args)


def sin(x):
    return _casadi().sin(x) if is_symbolic(x) else np.sin(x)


def cos(x):
    return _casadi().cos(x) if is_symbolic(x) else np.cos(x)


def sqrt(x):
    return _casadi().sqrt(x) if is_symbolic(x) else np.sqrt(x)


def fabs(x):
    return _casadi().fabs(x) if is_symbolic(x) else np.abs(x)


def atan2(y, x):
    return _casadi().atan2(y, x) if is_symbolic(y, x) else np.arctan2(y, x)


def where(cond, a, b):
    """``a`` where ``cond`` holds, else ``b`` (both branches are evaluated; a plain bool
    ``cond`` picks one)."""
    if isinstance(cond, bool):
        return a if cond else b
    if is_symbolic(cond, a, b):
        return _casadi().if_else(cond, a, b)
    return np.where(cond, a, b)


def tan(x):
    return _casadi().tan(x) if is_symbolic(x) else np.tan(x)
