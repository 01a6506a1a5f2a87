"""Elementwise maths that works on numpy arrays and CasADi expressions alike.

The kinematics and the force coefficients are written once against this module so
the same formulas serve numerical averages (numpy) and the symbolic blade-element
model (CasADi), whose exact derivatives the plants and controllers use.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

_CASADI_TYPES = (ca.SX, ca.MX, ca.DM)


def is_symbolic(*args) -> bool:
    return any(isinstance(a, _CASADI_TYPES) for a in args)


def sin(x):
    return ca.sin(x) if is_symbolic(x) else np.sin(x)


def cos(x):
    return ca.cos(x) if is_symbolic(x) else np.cos(x)


def sqrt(x):
    return ca.sqrt(x) if is_symbolic(x) else np.sqrt(x)


def fabs(x):
    return ca.fabs(x) if is_symbolic(x) else np.abs(x)


def atan2(y, x):
    return ca.atan2(y, x) if is_symbolic(y, x) else np.arctan2(y, x)


def where(cond, a, b):
    """``a`` where ``cond`` holds, else ``b`` (both branches are evaluated; a plain bool
    ``cond`` picks one)."""
    if isinstance(cond, bool):
        return a if cond else b
    if is_symbolic(cond, a, b):
        return ca.if_else(cond, a, b)
    return np.where(cond, a, b)


def tan(x):
    return ca.tan(x) if is_symbolic(x) else np.tan(x)
