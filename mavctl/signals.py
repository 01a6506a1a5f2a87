"""Signal names shared by every step (model conventions §5)."""

from __future__ import annotations

from .errors import ArgumentError

#: The 12 states of the full hover model, in order: body velocities [m/s], body rates
#: [rad/s], Z-Y-X Euler angles [rad] (theta_b positive nose-down), world position [m],
#: world z up.
STATES: tuple[str, ...] = ("u", "v", "w", "p", "q", "r", "phi_b", "theta_b", "psi_b", "x", "y", "z")

#: SI unit of each state (perturbations from the hover trim).
STATE_UNITS: dict[str, str] = {**dict.fromkeys(("u", "v", "w"), "m/s"), **dict.fromkeys(("p", "q", "r"), "rad/s"),
                               **dict.fromkeys(("phi_b", "theta_b", "psi_b"), "rad"), **dict.fromkeys("xyz", "m")}

#: The decoupled subsystems of the paper's eq. (27).
LONGITUDINAL: tuple[str, ...] = ("u", "w", "q", "theta_b")
LATERAL: tuple[str, ...] = ("v", "p", "r", "phi_b")
SUBSYSTEMS: dict[str, tuple[str, ...]] = {"longitudinal": LONGITUDINAL, "lateral": LATERAL}

#: Index of each state in :data:`STATES`.
STATE_INDEX: dict[str, int] = {s: i for i, s in enumerate(STATES)}

#: Control inputs (perturbations of the wing kinematics from trim) and their units.
INPUTS: tuple[str, ...] = ("stroke_amplitude", "stroke_amplitude_differential", "stroke_offset",
                           "split_cycle_differential")
INPUT_UNITS: dict[str, str] = {"stroke_amplitude": "rad", "stroke_amplitude_differential": "rad",
                               "stroke_offset": "rad", "split_cycle_differential": "-", "flap_frequency": "Hz"}

#: What ``mavctl export`` writes (C sources and controller.json, or controller.json only), and the C
#: type of the exported arithmetic.
EXPORT_FORMATS: tuple[str, ...] = ("c", "json")
PRECISIONS: tuple[str, ...] = ("double", "single")

#: Where the hover matrix A comes from: the paper's closed forms or the strip model.
METHODS: tuple[str, ...] = ("analytical", "blade-element")

#: Closed-loop model fidelities, cheapest first.
FIDELITIES: tuple[str, ...] = ("linear", "averaged", "resolved")

#: The paper's mode numbers and names (conventions §4).
MODE_NAMES: dict[int, str] = {1: "fast longitudinal subsidence", 2: "longitudinal oscillation",
                              3: "heave subsidence", 4: "fast lateral subsidence", 5: "lateral oscillation",
                              6: "slow lateral subsidence"}


def parse_fidelities(text: str) -> tuple[str, ...]:
    """A comma-separated list of fidelities (or "all") as a tuple of :data:`FIDELITIES`; else a
    one-line :class:`~mavctl.errors.ArgumentError` naming the allowed ones."""
    if text == "all":
        return FIDELITIES
    out = tuple(t.strip() for t in text.split(",") if t.strip())
    for f in out:
        if f not in FIDELITIES:
            raise ArgumentError(f"--fidelity: {f!r} is not known (allowed: {', '.join(FIDELITIES)}, all)")
    if not out:
        raise ArgumentError("--fidelity: give at least one fidelity")
    return out
