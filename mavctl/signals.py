"""Signal names shared by every step (model conventions §5)."""

from __future__ import annotations

#: The 12 states of the full hover model, in order: body velocities [m/s], body rates
#: [rad/s], Z-Y-X Euler angles [rad] (theta_b positive nose-down), world position [m],
#: world z up.
STATES: tuple[str, ...] = ("u", "v", "w", "p", "q", "r", "phi_b", "theta_b", "psi_b", "x", "y", "z")

#: The decoupled subsystems of the paper's eq. (27).
LONGITUDINAL: tuple[str, ...] = ("u", "w", "q", "theta_b")
LATERAL: tuple[str, ...] = ("v", "p", "r", "phi_b")
SUBSYSTEMS: dict[str, tuple[str, ...]] = {"longitudinal": LONGITUDINAL, "lateral": LATERAL}

#: Units of each state, for tables and plots.
STATE_UNITS: dict[str, str] = {
    "u": "m/s", "v": "m/s", "w": "m/s", "p": "rad/s", "q": "rad/s", "r": "rad/s",
    "phi_b": "rad", "theta_b": "rad", "psi_b": "rad", "x": "m", "y": "m", "z": "m",
}

#: Control inputs (perturbations of the wing kinematics from trim) and their units.
INPUTS: tuple[str, ...] = ("stroke_amplitude", "stroke_amplitude_differential", "stroke_offset",
                           "split_cycle_differential")
INPUT_UNITS: dict[str, str] = {"stroke_amplitude": "rad", "stroke_amplitude_differential": "rad",
                               "stroke_offset": "rad", "split_cycle_differential": "-", "flap_frequency": "Hz"}
