"""Reference scales, defined once: degrees, and the typical magnitude of each state.

Every step that scales states (LQR's Bryson weights, the PBH test, mode shapes, metrics,
noise, the NMPC's Taylor model, report heat maps) takes its magnitudes from here:
velocities by the mean flapping speed U = 2ΦnR r̂2 [m/s], body rates by the flapping
frequency n [1/s], angles by 1 rad, positions by the wing length R [m] (conventions §4).
"""

from __future__ import annotations

import numpy as np

from ._schema import DEG  # radians per degree, defined with the units of the file schema
from .vehicle import Vehicle

__all__ = ["DEG", "noise_scales", "state_scales"]


def state_scales(vehicle: Vehicle, flap_frequency: float | None = None) -> np.ndarray:
    """(12,) typical magnitudes of :data:`mavctl.signals.STATES`: U, U, U, n, n, n, 1, 1, 1, R, R, R.

    flap_frequency : n [Hz] (default: the vehicle file's; a plant passes its trimmed one)
    """
    U = vehicle.mean_flapping_speed
    n = vehicle.flap_frequency if flap_frequency is None else flap_frequency
    R = vehicle.wing_length
    return np.array([U, U, U, n, n, n, 1.0, 1.0, 1.0, R, R, R])


def noise_scales(vehicle: Vehicle, flap_frequency: float | None = None) -> np.ndarray:
    """(12,) the Bryson scale of each state used for sensor noise and normalised errors:
    0.1 U, 0.05 n [rad/s], 10°, 1 R."""
    return state_scales(vehicle, flap_frequency) * np.array([0.1] * 3 + [0.05] * 3 + [10 * DEG] * 3 + [1.0] * 3)
