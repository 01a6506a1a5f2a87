"""Quasi-steady force coefficients of a revolving insect wing (Dickinson et al. 1999).

The fits take the angle of attack in degrees inside the trigonometric functions
(model conventions §3); these functions take it in radians and return derivatives
per radian.  They accept numpy arrays and CasADi expressions.
"""

from __future__ import annotations

from . import _ops
from .scales import DEG

_D = 1.0 / DEG  # degrees per radian


def lift_coefficient(alpha):
    """C_L(α) = 0.225 + 1.58 sin(2.13α − 7.20°).  alpha [rad] → [-]."""
    return 0.225 + 1.58 * _ops.sin((2.13 * alpha * _D - 7.20) / _D)


def drag_coefficient(alpha):
    """C_D(α) = 1.92 − 1.55 cos(2.04α − 9.82°).  alpha [rad] → [-]."""
    return 1.92 - 1.55 * _ops.cos((2.04 * alpha * _D - 9.82) / _D)


def lift_coefficient_slope(alpha):
    """dC_L/dα [1/rad]."""
    return 1.58 * 2.13 * _ops.cos((2.13 * alpha * _D - 7.20) / _D)


def drag_coefficient_slope(alpha):
    """dC_D/dα [1/rad]."""
    return 1.55 * 2.04 * _ops.sin((2.04 * alpha * _D - 9.82) / _D)


def normal_coefficient(alpha):
    """C_N = sqrt(C_L² + C_D²) [-]."""
    return _ops.sqrt(lift_coefficient(alpha) ** 2 + drag_coefficient(alpha) ** 2)


def normal_coefficient_slope(alpha):
    """dC_N/dα [1/rad]."""
    cl, cd = lift_coefficient(alpha), drag_coefficient(alpha)
    return (cl * lift_coefficient_slope(alpha) + cd * drag_coefficient_slope(alpha)) / _ops.sqrt(cl**2 + cd**2)
