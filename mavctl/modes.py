"""Modal analysis of the hover dynamics (the paper's Tables IV and V).

Each subsystem's eigenvalues are reported dimensional [1/s] and divided by the flap
frequency n; eigenvectors are nondimensional (velocities ÷ U = 2ΦnR r̂2, rates ÷ n,
angles in rad) and normalised to a unit attitude angle with zero phase, or to a unit
largest component where the attitude does not take part (the heave mode).  Modes are
numbered as in the paper where the structure matches: 1 fast longitudinal subsidence,
2 longitudinal oscillation, 3 heave subsidence; 4 fast lateral subsidence, 5 lateral
oscillation, 6 slow lateral subsidence.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .signals import SUBSYSTEMS
from .vehicle import Vehicle

_VELOCITIES = {"u", "v", "w"}
_RATES = {"p", "q", "r"}
_ATTITUDE = {"longitudinal": "theta_b", "lateral": "phi_b"}


@dataclass(frozen=True)
class Mode:
    """One natural mode (a complex pair counts once, with Im λ > 0).

    number : int | None — the paper's mode number, None where the structure differs
    subsystem : str — "longitudinal" or "lateral"
    eigenvalue : complex — λ [1/s]
    eigenvalue_nondimensional : complex — λ/n [-]
    kind : str — "subsidence", "divergence" or "oscillation"
    stable : bool — Re λ < 0
    time_to_half : float | None — ln 2 / |Re λ| for a stable mode [s]
    time_to_double : float | None — ln 2 / Re λ for an unstable mode [s]
    period : float | None — 2π / Im λ for an oscillation [s]
    damping_ratio : float — −Re λ / |λ| [-]
    eigenvector : dict[str, complex] — nondimensional, normalised (see module doc)
    """

    number: int | None
    subsystem: str
    eigenvalue: complex
    eigenvalue_nondimensional: complex
    kind: str
    stable: bool
    time_to_half: float | None
    time_to_double: float | None
    period: float | None
    damping_ratio: float
    eigenvector: dict[str, complex]

    def to_dict(self) -> dict:
        pair = lambda z: [float(z.real), float(z.imag)]  # noqa: E731
        return {
            "number": self.number,
            "subsystem": self.subsystem,
            "eigenvalue": pair(self.eigenvalue),
            "eigenvalue_nondimensional": pair(self.eigenvalue_nondimensional),
            "kind": self.kind,
            "stable": self.stable,
            "time_to_half": self.time_to_half,
            "time_to_double": self.time_to_double,
            "period": self.period,
            "damping_ratio": self.damping_ratio,
            "eigenvector": {k: {"magnitude": abs(v), "phase_deg": phase_deg(v)} for k, v in self.eigenvector.items()},
        }


def phase_deg(z: complex) -> float:
    """Phase of z in degrees in (−180, 180]; 0 for a (numerically) zero component."""
    if abs(z) < 1e-12:
        return 0.0
    deg = math.degrees(np.angle(z))
    return 180.0 if deg <= -180.0 + 1e-9 else deg


def _state_scale(state: str, vehicle: Vehicle) -> float:
    if state in _VELOCITIES:
        return vehicle.mean_flapping_speed
    if state in _RATES:
        return vehicle.flap_frequency
    return 1.0


def modal_analysis(A_sub: np.ndarray, subsystem: str, vehicle: Vehicle) -> list[Mode]:
    """The natural modes of a longitudinal or lateral 4×4 block, numbered as in the paper.

    Parameters
    ----------
    A_sub : (4, 4) array — the block, states in the order of :data:`mavctl.signals.SUBSYSTEMS`
    subsystem : str — "longitudinal" or "lateral"
    vehicle : Vehicle — for the nondimensionalising scales (U, n)
    """
    states = SUBSYSTEMS[subsystem]
    values, vectors = np.linalg.eig(np.asarray(A_sub, dtype=float))
    scale = np.array([_state_scale(s, vehicle) for s in states])
    attitude = states.index(_ATTITUDE[subsystem])
    n = vehicle.flap_frequency
    raw: list[tuple[complex, np.ndarray]] = []
    tol = 1e-9 * max(1.0, float(np.abs(values).max()))
    for lam, vec in zip(values, vectors.T):
        if lam.imag < -tol:
            continue  # keep one of each conjugate pair
        lam = complex(lam.real, 0.0) if abs(lam.imag) <= tol else complex(lam)
        v = vec / scale
        if abs(v[attitude]) > 1e-6 * np.abs(v).max():
            v = v / v[attitude]
        else:
            big = int(np.argmax(np.abs(v)))
            v = v / v[big]
        raw.append((lam, v))
    numbers = _paper_numbers(raw, subsystem, states)
    modes = []
    for (lam, v), number in zip(raw, numbers):
        stable = lam.real < 0
        oscillation = lam.imag != 0.0
        kind = "oscillation" if oscillation else ("subsidence" if stable else "divergence")
        rate = abs(lam.real)
        modes.append(Mode(
            number=number, subsystem=subsystem, eigenvalue=lam, eigenvalue_nondimensional=lam / n,
            kind=kind, stable=bool(stable),
            time_to_half=math.log(2) / rate if stable and rate > 0 else None,
            time_to_double=math.log(2) / rate if not stable and rate > 0 else None,
            period=2 * math.pi / lam.imag if oscillation else None,
            damping_ratio=float(-lam.real / abs(lam)) if abs(lam) > 0 else 0.0,
            eigenvector={s: complex(x) for s, x in zip(states, v)},
        ))
    order = sorted(range(len(modes)), key=lambda k: (modes[k].number is None, modes[k].number or 0,
                                                      -modes[k].eigenvalue.real))
    return [modes[k] for k in order]


def _paper_numbers(raw: list[tuple[complex, np.ndarray]], subsystem: str, states) -> list[int | None]:
    """The paper's numbering when the block has one oscillatory pair and two real modes."""
    complex_idx = [k for k, (lam, _) in enumerate(raw) if lam.imag != 0]
    real_idx = [k for k, (lam, _) in enumerate(raw) if lam.imag == 0]
    numbers: list[int | None] = [None] * len(raw)
    if len(complex_idx) != 1 or len(real_idx) != 2:
        return numbers
    if subsystem == "longitudinal":
        numbers[complex_idx[0]] = 2
        w = states.index("w")
        share = lambda k: abs(raw[k][1][w]) / np.abs(raw[k][1]).max()  # noqa: E731
        heave, other = sorted(real_idx, key=share, reverse=True)
        numbers[heave], numbers[other] = 3, 1
    else:
        numbers[complex_idx[0]] = 5
        fast, slow = sorted(real_idx, key=lambda k: raw[k][0].real)
        numbers[fast], numbers[slow] = 4, 6
    return numbers
