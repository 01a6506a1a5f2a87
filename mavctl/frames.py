"""The heading frame, defined once (numeric and CasADi-symbolic alike).

The linear laws are linearized about ψ_b = 0, so the horizontal position error is turned
into the frame of the current heading, Rz(−ψ_b), and the heading error is wrapped to
(−π, π]: the law then means the same at any heading.
"""

from __future__ import annotations

import math

from . import _ops


def to_heading_frame(ex, ey, psi):
    """World-frame horizontal error (ex, ey) [m] in the heading frame of yaw ``psi`` [rad]."""
    c, s = _ops.cos(psi), _ops.sin(psi)
    return c * ex + s * ey, -s * ex + c * ey


def wrap_angle(angle):
    """``angle`` [rad] wrapped to [−π, π) (numeric arrays and floats)."""
    return (angle + math.pi) % (2 * math.pi) - math.pi
