"""Modal analysis of the hover dynamics (the paper's Tables IV and V).

Each subsystem's eigenvalues are reported dimensional [1/s] and divided by the flap
frequency n; eigenvectors are nondimensional (velocities ÷ U = 2ΦnR r̂2, rates ÷ n,
angles in rad) and normalised to a unit attitude angle with zero phase, or to a unit
largest component where the attitude does not take part (the heave mode).  Modes are
numbered as in the paper where the structure matches (names:
:data:`mavctl.signals.MODE_NAMES`): 1 fast longitudinal subsidence, 2 longitudinal
oscillation, 3 heave subsidence; 4 fast lateral subsidence, 5 lateral oscillation, 6 slow
lateral subsidence.

:func:`pbh` tests the controllability of each eigenvalue of a plant (Popov–Belevitch–Hautus)
and names it by the paper's mode it matches.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.linalg

from . import linear
from .scales import state_scales
from .signals import MODE_NAMES, STATE_INDEX, STATES, SUBSYSTEMS
from .vehicle import Vehicle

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
    scale = state_scales(vehicle)[[STATE_INDEX[s] for s in states]]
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


# -- controllability of each mode (the PBH test) ----------------------------------------

@dataclass(frozen=True)
class ModeControllability:
    """PBH test of one eigenvalue (or a cluster of equal ones) of A.

    name : str — the paper's mode ("mode 2: longitudinal oscillation") or the states it moves
    eigenvalue : complex
    multiplicity : int
    uncontrollable_dimension : int — 0 when the mode is controllable
    stable : bool
    """

    name: str
    eigenvalue: complex
    multiplicity: int
    uncontrollable_dimension: int
    stable: bool

    @property
    def controllable(self) -> bool:
        return self.uncontrollable_dimension == 0

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "eigenvalue": [self.eigenvalue.real, self.eigenvalue.imag],
                "multiplicity": self.multiplicity, "controllable": self.controllable,
                "uncontrollable_dimension": self.uncontrollable_dimension, "stable": self.stable}


def pbh(A: np.ndarray, B: np.ndarray, state_scale: np.ndarray, input_scale: np.ndarray,
        vehicle: Vehicle, rtol: float = 1e-9) -> list[ModeControllability]:
    """Popov–Belevitch–Hautus test per distinct eigenvalue, in scaled coordinates."""
    T = np.diag(1.0 / state_scale)
    As = T @ A @ np.linalg.inv(T)
    Bs = T @ B @ np.diag(input_scale)
    n = A.shape[0]
    values = np.linalg.eigvals(As)
    clusters: list[list[complex]] = []
    for z in values:
        for c in clusters:
            if abs(z - c[0]) <= 1e-6 * max(1.0, abs(c[0])):
                c.append(z)
                break
        else:
            clusters.append([z])
    names = _mode_names(A, vehicle)
    out = []
    for c in clusters:
        lam = complex(np.mean(c))
        if lam.imag < -1e-9 * max(1.0, abs(lam)):
            continue  # report one of each conjugate pair
        M = np.hstack([lam * np.eye(n) - As, Bs])
        s = scipy.linalg.svdvals(M)
        scale = max(s.max(), 1.0)
        rank = int(np.sum(s > rtol * scale))
        out.append(ModeControllability(name=names(lam, As, M, n - rank), eigenvalue=lam, multiplicity=len(c),
                                       uncontrollable_dimension=n - rank, stable=lam.real < 0))
    out.sort(key=lambda m: (-m.eigenvalue.real, m.name))
    return out


def _mode_names(A: np.ndarray, vehicle: Vehicle):
    """A function naming an eigenvalue: the paper's mode when it matches one, else its states."""
    known: list[tuple[complex, str]] = []
    for sub in SUBSYSTEMS:
        for m in modal_analysis(linear.submatrix(A, sub), sub, vehicle):
            if m.number is not None:
                known.append((m.eigenvalue, f"mode {m.number}: {MODE_NAMES[m.number]}"))

    def name(lam: complex, As: np.ndarray, M: np.ndarray, uncontrollable: int) -> str:
        for z, label in known:
            if abs(z - lam) <= 1e-6 * max(1.0, abs(z)) or abs(np.conj(z) - lam) <= 1e-6 * max(1.0, abs(z)):
                return label
        n = As.shape[0]
        # right eigenvectors V of the cluster (the states the eigenvalue moves)
        ul, sv, vh = np.linalg.svd(lam * np.eye(n) - As)
        k = max(1, int(np.sum(sv < 1e-9 * max(sv.max(), 1.0))))
        vecs = vh.conj().T[:, -k:]
        if uncontrollable:
            # modal coordinates η = Wᴴx (Wᴴ V = I, W the left eigenvectors, wᴴ(λI − A) = 0):
            # the uncontrollable combinations cᴴη have cᴴ Wᴴ B = 0, and move the state along V c
            W = ul[:, -k:]
            W = W @ np.linalg.inv(W.conj().T @ vecs).conj().T
            Bs = M[:, n:]
            cu, _cs, _ = np.linalg.svd(W.conj().T @ Bs)
            vecs = vecs @ cu[:, k - uncontrollable:]
        weight = np.abs(vecs).sum(axis=1)
        dominant = [STATES[i] for i in np.argsort(-weight) if weight[i] > 0.1 * weight.max()]
        kind = "integrator" if abs(lam) < 1e-9 else "mode"
        return f"{kind} of {', '.join(dominant[:4])}"

    return name
