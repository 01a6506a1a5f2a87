"""Floquet analysis of the periodic hover, and when the averaged model can be trusted.

The wingbeat-resolved model linearized along its periodic hover orbit
(:func:`mavctl.periodic.periodic_trim`) is a linear time-periodic system.  Its
state-transition matrix over one beat, the *monodromy matrix* Φ = ∂F/∂x0 of the
one-beat map F, comes from CasADi's exact sensitivities of the RK4 beat.  Its
eigenvalues are the Floquet multipliers μ; the exponents λ = n·ln μ [1/s] (defined up
to multiples of 2πi·n; the branch nearest the averaged eigenvalue is taken) are what the
averaged model's eigenvalues approximate.  Each multiplier is matched to the averaged
mode it continues by eigenvector overlap (in state-scaled coordinates, one-to-one), so
it carries the paper's mode number and name.  ψ_b and x, y, z are neutral (multipliers
exactly 1): they stay in the 12-state plant but not in the matching.

Validity verdict per mode: the averaged eigenvalue λ_avg (the blade-element Jacobian of
the cycle-averaged strip model at the averaged trim, i.e. the same aerodynamics without
the wingbeat), the mode's speed |λ_avg|/n, the relative difference
|λ − λ_avg|/|λ_avg| and whether both agree on stability.  Averaging is taken as valid
for a mode when they agree on stability and differ by at most
:data:`VALIDITY_THRESHOLD`.  Why 10 %: the exponents are converged to < 0.1 % (in-beat
steps doubled, ``benchmarks/floquet.py``), so every difference above that is the
averaging itself; and the two averaged models mavctl offers (the paper's closed forms and
the strip-model Jacobian) already differ by up to ~6 % on these eigenvalues for the
bundled vehicles — an averaging error below 10 % is within the modelling choice a user
makes anyway, one above it is not.

:func:`floquet_plant` gives the once-per-beat discrete plant (monodromy and one-beat
input sensitivity at the periodic orbit) for design.
"""

from __future__ import annotations

import cmath
import math
from dataclasses import dataclass
from functools import cached_property
from typing import Any, Callable

import casadi as ca
import numpy as np
from scipy.optimize import linear_sum_assignment

from . import periodic as per
from .dynamics import _rk4
from .linear import submatrix
from .modes import modal_analysis
from .plant import Plant, mixer_matrix
from .signals import MODE_NAMES, STATES, SUBSYSTEMS
from .vehicle import Vehicle

#: RK4 steps per beat of the Floquet analysis: 36 → 72 changes every exponent by < 0.1 %.
FLOQUET_STEPS_PER_BEAT: int = 36
#: Largest relative difference |λ_floquet − λ_avg|/|λ_avg| at which averaging counts as valid.
VALIDITY_THRESHOLD: float = 0.10

_N_BODY = len(per.BODY_STATES)


@dataclass(frozen=True)
class PeriodicSystem:
    """A time-periodic system ẋ = rhs(x, t̂), t̂ = n·t mod 1, in the resolved model's form.

    rhs : callable (x [CasADi SX, n_states], phase t̂ [SX]) -> ẋ [per s]
    n_states : int
    frequency : float — n [Hz]; one beat lasts 1/n [s]
    steps_per_beat : int — RK4 steps in phase per beat, as :class:`mavctl.dynamics.ResolvedDynamics`
    one_sided : bool — evaluate each step's end stages just inside the step (offset 1e-10 of a
        step), so a switch of ``rhs`` on a step boundary (a stroke reversal) is taken from the
        side the step integrates; False (default) evaluates at the boundary itself — then such
        a switch costs first-order accuracy
    halfstroke : bool — ``rhs`` takes a third argument, the phase of the step's midpoint, and
        keeps its half-stroke throughout the step, exactly as ``ResolvedDynamics.beat`` does
        (``ResolvedDynamics.rhs_on_halfstroke``)
    """

    rhs: Callable
    n_states: int
    frequency: float
    steps_per_beat: int = 18
    one_sided: bool = False
    halfstroke: bool = False

    @cached_property
    def step(self) -> ca.Function:
        """One RK4 step in phase: (x, phase0) -> x_next."""
        x, t0 = ca.SX.sym("x", self.n_states), ca.SX.sym("phase0")
        h = 1.0 / self.steps_per_beat
        inset = 1e-10 if self.one_sided else 0.0
        at = lambda frac: t0 + min(max(frac, inset), 1 - inset) * h  # noqa: E731
        if self.halfstroke:
            f = lambda xx, frac: self.rhs(xx, at(frac), t0 + 0.5 * h) / self.frequency  # noqa: E731
        else:
            f = lambda xx, frac: self.rhs(xx, at(frac)) / self.frequency  # noqa: E731
        return ca.Function("periodic_step", [x, t0], [_rk4(f, x, h)])

    @cached_property
    def beat(self) -> ca.Function:
        """The one-beat map x -> x_next."""
        M = self.steps_per_beat
        x = ca.MX.sym("x", self.n_states)
        traj = self.step.mapaccum("periodic_steps", M)(x, ca.DM(np.arange(M) / M).T)
        return ca.Function("periodic_beat", [x], [traj[:, -1]])

    def monodromy(self, x0: np.ndarray) -> np.ndarray:
        """∂x_next/∂x0 at ``x0`` (exact sensitivities)."""
        x = ca.MX.sym("x", self.n_states)
        return np.array(ca.Function("monodromy", [x], [ca.jacobian(self.beat(x), x)])(x0))


def exponent(multiplier: complex, frequency: float, reference: complex | None = None) -> complex:
    """λ = n·ln μ [1/s], on the branch (Im λ + 2πn·j) nearest ``reference`` (default: principal)."""
    lam = frequency * cmath.log(complex(multiplier))
    if reference is None:
        return lam
    j = round((reference.imag - lam.imag) / (2 * math.pi * frequency))
    return complex(lam.real, lam.imag + 2 * math.pi * frequency * j)


@dataclass(frozen=True)
class FloquetMode:
    """One Floquet multiplier matched to the averaged mode it continues (pairs once, Im ≥ 0).

    number : int | None — the paper's mode number of the averaged mode
    name : str — its name (:data:`mavctl.signals.MODE_NAMES`) or, unnumbered, its subsystem
    subsystem : str — "longitudinal" or "lateral"
    multiplier : complex — μ [-]
    exponent : complex — λ = n ln μ [1/s]
    exponent_nondimensional : complex — λ/n [-]
    averaged_eigenvalue : complex — λ_avg of the averaged strip model [1/s]
    averaged_nondimensional : complex — λ_avg/n [-] (n of the periodic system throughout)
    speed : float — |λ_avg|/n, how fast the mode is against the wingbeat [-]
    relative_difference : float — |λ − λ_avg|/|λ_avg| [-]
    overlap : float — |cos| of the angle between the two eigenvectors (scaled states) [-]
    stable, averaged_stable : bool — |μ| < 1; Re λ_avg < 0
    threshold : float — :data:`VALIDITY_THRESHOLD` used [-]
    """

    number: int | None
    name: str
    subsystem: str
    multiplier: complex
    exponent: complex
    exponent_nondimensional: complex
    averaged_eigenvalue: complex
    averaged_nondimensional: complex
    speed: float
    relative_difference: float
    overlap: float
    stable: bool
    averaged_stable: bool
    threshold: float = VALIDITY_THRESHOLD

    @property
    def agrees(self) -> bool:
        """Both models give the same stability verdict."""
        return self.stable == self.averaged_stable

    @property
    def valid(self) -> bool:
        """Averaging is valid for this mode: same stability and within the threshold."""
        return self.agrees and self.relative_difference <= self.threshold

    @property
    def label(self) -> str:
        return f"mode {self.number} ({self.name})" if self.number is not None else f"{self.name} mode"

    def to_dict(self) -> dict[str, Any]:
        pair = lambda z: [float(z.real), float(z.imag)]  # noqa: E731
        return {"number": self.number, "name": self.name, "subsystem": self.subsystem,
                "multiplier": pair(self.multiplier), "exponent": pair(self.exponent),
                "exponent_nondimensional": pair(self.exponent_nondimensional),
                "averaged_eigenvalue": pair(self.averaged_eigenvalue),
                "averaged_nondimensional": pair(self.averaged_nondimensional), "speed": self.speed,
                "relative_difference": self.relative_difference, "overlap": self.overlap,
                "stable": self.stable, "averaged_stable": self.averaged_stable, "agrees": self.agrees,
                "valid": self.valid}


def _averaged_targets(A: np.ndarray, vehicle: Vehicle):
    """(mode, eigenvalue, scaled 8-state eigenvector) for every eigenvalue of the averaged body block."""
    body = list(per.BODY_STATES)
    targets = []
    for sub, states in SUBSYSTEMS.items():
        for m in modal_analysis(submatrix(A, sub), sub, vehicle):
            v = np.zeros(_N_BODY, dtype=complex)
            for s in states:
                v[body.index(s)] = m.eigenvector[s]
            targets.append((m, m.eigenvalue, v))
            if m.eigenvalue.imag != 0:
                targets.append((m, m.eigenvalue.conjugate(), v.conj()))
    return targets


def match_modes(monodromy: np.ndarray, frequency: float, A_averaged: np.ndarray, vehicle: Vehicle,
                threshold: float = VALIDITY_THRESHOLD) -> tuple[FloquetMode, ...]:
    """Match the body-state Floquet multipliers to the averaged model's modes.

    monodromy : (12, 12) or (8, 8) array — the one-beat state transition (body block used)
    frequency : n of the periodic system [Hz]
    A_averaged : (12, 12) array — the averaged hover matrix [1/s]
    vehicle : Vehicle — scales (U, and n of the file, as :func:`mavctl.modes.modal_analysis`)
    """
    mu, W = np.linalg.eig(np.asarray(monodromy)[:_N_BODY, :_N_BODY])
    scale = np.array([vehicle.mean_flapping_speed] * 3 + [vehicle.flap_frequency] * 3 + [1.0, 1.0])
    W = W / scale[:, None]
    targets = _averaged_targets(A_averaged, vehicle)
    V = np.array([t[2] for t in targets]).T
    overlap = np.abs(W.conj().T @ V) / np.outer(np.linalg.norm(W, axis=0), np.linalg.norm(V, axis=0))
    rows, cols = linear_sum_assignment(-overlap)
    out = []
    for i, j in zip(rows, cols):
        mode, lam_avg, _ = targets[j]
        if lam_avg.imag < 0:
            continue  # the conjugate of a pair reported once
        lam = exponent(mu[i], frequency, lam_avg)
        out.append(FloquetMode(
            number=mode.number, name=MODE_NAMES.get(mode.number, mode.subsystem), subsystem=mode.subsystem,
            multiplier=complex(mu[i]), exponent=lam, exponent_nondimensional=lam / frequency,
            averaged_eigenvalue=lam_avg, averaged_nondimensional=lam_avg / frequency,
            speed=float(abs(lam_avg) / frequency),
            relative_difference=float(abs(lam - lam_avg) / abs(lam_avg)) if lam_avg != 0 else float(abs(lam)),
            overlap=float(overlap[i, j]), stable=bool(abs(mu[i]) < 1.0), averaged_stable=bool(lam_avg.real < 0),
            threshold=threshold))
    out.sort(key=lambda m: (m.number is None, m.number or 0, -m.averaged_eigenvalue.real))
    return tuple(out)


@dataclass(frozen=True)
class FloquetAnalysis:
    """The Floquet analysis of a vehicle's periodic hover.

    vehicle : str
    periodic_trim : PeriodicTrim — the orbit the monodromy is taken along
    monodromy : (12, 12) array — ∂x(1/n)/∂x(0) along the orbit, states :data:`STATES` [-, SI ratios]
    multipliers : (12,) complex array — its eigenvalues (four neutral ones equal to 1)
    modes : tuple[FloquetMode] — the body-state multipliers, matched to the averaged modes
    flap_frequency : float — n of the orbit [Hz]
    steps_per_beat : int — RK4 steps per beat of the resolved model
    threshold : float — the relative difference above which averaging is not valid [-]
    """

    vehicle: str
    periodic_trim: per.PeriodicTrim
    monodromy: np.ndarray
    multipliers: np.ndarray
    modes: tuple[FloquetMode, ...]
    flap_frequency: float
    steps_per_beat: int
    threshold: float

    @property
    def averaging_valid(self) -> bool:
        """Every mode agrees on stability and lies within the threshold."""
        return all(m.valid for m in self.modes)

    @property
    def neutral_multipliers(self) -> np.ndarray:
        """The multipliers of the heading and position block (1: neutral)."""
        return np.linalg.eigvals(self.monodromy[_N_BODY:, _N_BODY:])

    def mode(self, number: int) -> FloquetMode:
        """The mode with the paper's number ``number``."""
        for m in self.modes:
            if m.number == number:
                return m
        raise KeyError(f"{self.vehicle}: no Floquet mode matched to mode {number}")

    @property
    def warnings(self) -> list[str]:
        """One line per mode where averaging fails: the mode, both answers, the fidelity to trust."""
        out = []
        for m in self.modes:
            if m.valid:
                continue
            verdict = lambda s: "stable" if s else "unstable"  # noqa: E731
            why = ("they disagree on stability" if not m.agrees else
                   f"they differ by {100 * m.relative_difference:.0f}% (> {100 * m.threshold:.0f}%)")
            out.append(f"{self.vehicle}: {m.label}: averaged model λ/n = {_fmt(m.averaged_nondimensional)} "
                       f"({verdict(m.averaged_stable)}), wingbeat-resolved Floquet exponent λ/n = "
                       f"{_fmt(m.exponent_nondimensional)} ({verdict(m.stable)}); {why}: "
                       "trust the resolved fidelity")
        return out

    def to_dict(self) -> dict[str, Any]:
        return {"periodic_trim": self.periodic_trim.to_dict(), "floquet": [m.to_dict() for m in self.modes],
                "averaging_valid": self.averaging_valid, "averaging_threshold": self.threshold,
                "flap_frequency": self.flap_frequency, "steps_per_beat": self.steps_per_beat,
                "neutral_multipliers": [[float(z.real), float(z.imag)] for z in self.neutral_multipliers],
                "warnings": self.warnings}


def _fmt(z: complex) -> str:
    return f"{z.real:.4g}{z.imag:+.4g}j" if z.imag != 0 else f"{z.real:.4g}"


def beat_sensitivities(d, x0: np.ndarray, params: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(∂x_next/∂x0 [12×12], ∂x_next/∂params [12×9]) of ``d.beat`` at (x0, params), no wind (exact)."""
    x = ca.MX.sym("x", len(STATES))
    p = ca.MX.sym("params", len(params))
    x1 = d.beat(x, p, ca.DM.zeros(3))[0]
    f = ca.Function("beat_sensitivities", [x, p], [ca.jacobian(x1, x), ca.jacobian(x1, p)])
    Phi, P = f(x0, params)
    return np.array(Phi), np.array(P)


def floquet_analysis(plant_or_vehicle: Plant | Vehicle | str, *, steps_per_beat: int | None = None,
                     periodic: per.PeriodicTrim | None = None,
                     threshold: float = VALIDITY_THRESHOLD) -> FloquetAnalysis:
    """Monodromy, multipliers and exponents of the periodic hover, matched to the averaged modes.

    Parameters
    ----------
    plant_or_vehicle : Plant, Vehicle or str
    steps_per_beat : int, optional — RK4 steps per beat (default: ``periodic``'s, else
        :data:`FLOQUET_STEPS_PER_BEAT`)
    periodic : PeriodicTrim, optional — reuse a periodic trim (solved again if its steps differ)
    threshold : float — relative difference above which a mode is flagged [-]
    """
    plant = per.as_plant(plant_or_vehicle)
    if steps_per_beat is None:
        steps_per_beat = periodic.steps_per_beat if periodic is not None else FLOQUET_STEPS_PER_BEAT
    if periodic is None or periodic.steps_per_beat != steps_per_beat:
        periodic = per.periodic_trim(plant, steps_per_beat=steps_per_beat)
    d = per.resolved_dynamics(plant, steps_per_beat)
    Phi, _P = beat_sensitivities(d, periodic.orbit_state, periodic.params)
    n = periodic.flap_frequency
    modes = match_modes(Phi, n, plant.A_blade_element, plant.vehicle, threshold)
    return FloquetAnalysis(vehicle=plant.vehicle.name, periodic_trim=periodic, monodromy=Phi,
                           multipliers=np.linalg.eigvals(Phi), modes=modes, flap_frequency=n,
                           steps_per_beat=steps_per_beat, threshold=threshold)


def floquet_plant(plant: Plant, inputs: tuple[str, ...] | None = None, *, steps_per_beat: int | None = None,
                  periodic: per.PeriodicTrim | None = None) -> tuple[np.ndarray, np.ndarray, float]:
    """The once-per-beat design plant at the periodic orbit: δx_{k+1} = Φ δx_k + Γ u_k.

    δx are the 12 states (:data:`STATES`) minus the orbit's phase-0 state; u are the
    input perturbations (``inputs``, default the plant's) held over the beat.

    Returns
    -------
    Phi : (12, 12) array — the monodromy matrix [-, SI ratios]
    Gamma : (12, m) array — ∂x_next/∂u over one beat [SI state per SI input]
    dt : float — one beat, 1/n [s]
    """
    inputs = tuple(plant.inputs if inputs is None else inputs)
    if periodic is None or (steps_per_beat is not None and periodic.steps_per_beat != steps_per_beat):
        periodic = per.periodic_trim(plant, steps_per_beat=steps_per_beat)
    d = per.resolved_dynamics(plant, periodic.steps_per_beat)
    Phi, P = beat_sensitivities(d, periodic.orbit_state, periodic.params)
    return Phi, P @ mixer_matrix(inputs), 1.0 / periodic.flap_frequency


def compressed_analysis(plant: Plant, factor: float, *, steps_per_beat: int = FLOQUET_STEPS_PER_BEAT,
                        threshold: float = VALIDITY_THRESHOLD) -> tuple[FloquetMode, ...]:
    """Floquet modes with the wingbeat ``factor`` times faster at the same mean dynamics.

    ẋ = f_resolved(x, t̂) with t̂ = factor·n·t: the same in-beat wrench at the averaged trim
    kinematics, swept ``factor`` times as fast, so the cycle average — and the averaged
    hover matrix — are unchanged.  The exponents tend to the averaged eigenvalues like
    1/factor (the period-compression limit).  Orbit at fixed kinematics (it may drift in
    position; the body-state exponents do not depend on that).
    """
    d = per.resolved_dynamics(plant, steps_per_beat)
    params = plant.trim_params
    system = PeriodicSystem(rhs=lambda x, t: d.rhs(x, t, params, np.zeros(3)), n_states=len(STATES),
                            frequency=factor * plant.flap_frequency, steps_per_beat=steps_per_beat)
    guess = np.zeros(len(STATES))
    guess[:_N_BODY] = per.beat_start_guess(d, params) / factor
    orbit = per.periodic_orbit(system.beat, guess, per.orbit_scales(plant))
    return match_modes(system.monodromy(orbit), system.frequency, plant.A_blade_element, plant.vehicle,
                       threshold)
