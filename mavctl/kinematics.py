"""Wing kinematics of model conventions §2, per wing, in their general form.

Phase ``t̂ = n·t mod 1``.  A wing's downstroke (dorsal → ventral, sweeping forward)
takes the share ``σ`` (split cycle) of the beat::

    θ = π t̂ / σ                      for t̂ < σ     (stroke phase angle)
    θ = π + π (t̂ − σ)/(1 − σ)        otherwise
    φ = φ0 + (Φ/2) cos θ             (stroke angle; positive toward dorsal, −x)
    α = π/2 − η |sin θ|              (geometric angle of attack, leading edge up)

All functions accept numpy arrays and CasADi expressions for the phase and for the
kinematic parameters, so they serve the numerical averages and the symbolic
blade-element model alike.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Iterator

import numpy as np

from . import _ops
from .vehicle import Vehicle, unit_gauss_legendre

#: Wing sides and the sign s of their span's y component: left wing at +y.
SIDES: tuple[tuple[str, int], ...] = (("left", +1), ("right", -1))


@dataclass(frozen=True)
class WingKinematics:
    """Kinematic parameters of one wing.

    stroke_amplitude : float — Φ, peak to peak [rad]
    stroke_offset : float — φ0, mean stroke angle [rad]
    split_cycle : float — σ, downstroke share of the beat [-]
    rotation_amplitude : float — η [rad]
    """

    stroke_amplitude: float
    stroke_offset: float = 0.0
    split_cycle: float = 0.5
    rotation_amplitude: float = math.radians(60.0)


@dataclass(frozen=True)
class Kinematics:
    """Kinematics of the wing pair: a shared flap frequency and per-wing parameters."""

    flap_frequency: float  # n [Hz]
    left: WingKinematics
    right: WingKinematics

    @classmethod
    def symmetric(cls, flap_frequency: float, wing: WingKinematics) -> "Kinematics":
        return cls(flap_frequency, wing, wing)

    def wings(self) -> Iterator[tuple[str, int, WingKinematics]]:
        """(side, sign of y, kinematics) for the left then the right wing."""
        for side, s in SIDES:
            yield side, s, getattr(self, side)

    def replace_wing(self, side: str, **changes) -> "Kinematics":
        return replace(self, **{side: replace(getattr(self, side), **changes)})

    @property
    def is_symmetric(self) -> bool:
        return self.left == self.right


def from_vehicle(vehicle: Vehicle) -> Kinematics:
    """The vehicle file's hover kinematics (same on both wings)."""
    wing = WingKinematics(
        stroke_amplitude=vehicle.stroke_amplitude,
        stroke_offset=vehicle.stroke_offset,
        split_cycle=vehicle.split_cycle,
        rotation_amplitude=vehicle.rotation_amplitude,
    )
    return Kinematics.symmetric(vehicle.flap_frequency, wing)


def stroke_phase_angle(phase, split_cycle, down=None):
    """θ(t̂) [rad] for phase t̂ ∈ [0, 1).

    down : which half-stroke's formula to use (default: the one t̂ is in, t̂ < σ); given
        explicitly (a bool or an expression), the formula is continued smoothly past the
        reversal, so one integration step can keep one half-stroke throughout
    """
    if down is None:
        down = phase < split_cycle
    return _ops.where(down, math.pi * phase / split_cycle,
                      math.pi + math.pi * (phase - split_cycle) / (1.0 - split_cycle))


def stroke_phase_rate(phase, split_cycle, down=None):
    """dθ/dt̂ [rad per beat]: π/σ on the downstroke, π/(1 − σ) on the upstroke (``down`` as
    in :func:`stroke_phase_angle`)."""
    if down is None:
        down = phase < split_cycle
    return _ops.where(down, math.pi / split_cycle + 0 * phase, math.pi / (1.0 - split_cycle) + 0 * phase)


def stroke_angle_at(theta, wing: WingKinematics):
    """φ = φ0 + (Φ/2) cos θ [rad] at stroke phase angle θ [rad]."""
    return wing.stroke_offset + 0.5 * wing.stroke_amplitude * _ops.cos(theta)


def normalised_stroke_rate_at(theta, theta_rate):
    """dφ̂/dt̂ = −sin θ · dθ/dt̂ [-] at stroke phase angle θ [rad] and rate dθ/dt̂ [rad per beat]."""
    return -_ops.sin(theta) * theta_rate


def stroke_rate_at(theta, theta_rate, wing: WingKinematics, flap_frequency):
    """dφ/dt [rad/s] at stroke phase angle θ [rad] and rate dθ/dt̂ [rad per beat]."""
    return 0.5 * wing.stroke_amplitude * flap_frequency * normalised_stroke_rate_at(theta, theta_rate)


def angle_of_attack_at(theta, wing: WingKinematics, down):
    """α = π/2 − η|sin θ| [rad] at stroke phase angle θ on the half-stroke ``down`` (True:
    downstroke, sin θ ≥ 0; False: upstroke, sin θ ≤ 0), continued smoothly past the reversal."""
    s = _ops.sin(theta)
    return 0.5 * math.pi - wing.rotation_amplitude * _ops.where(down, s, -s)


def stroke_angle(phase, wing: WingKinematics):
    """φ(t̂) = φ0 + (Φ/2) cos θ [rad]."""
    return stroke_angle_at(stroke_phase_angle(phase, wing.split_cycle), wing)


def normalised_stroke_rate(phase, wing: WingKinematics):
    """dφ̂/dt̂ with φ̂ = 2(φ − φ0)/Φ ∈ [−1, 1] [-]; its |·| averages to 4 over a beat."""
    return normalised_stroke_rate_at(stroke_phase_angle(phase, wing.split_cycle),
                                     stroke_phase_rate(phase, wing.split_cycle))


def stroke_rate(phase, wing: WingKinematics, flap_frequency):
    """dφ/dt [rad/s] (negative on the downstroke, which sweeps forward)."""
    return 0.5 * wing.stroke_amplitude * flap_frequency * normalised_stroke_rate(phase, wing)


def angle_of_attack(phase, wing: WingKinematics):
    """Geometric angle of attack α(t̂) = π/2 − η|sin θ| [rad]."""
    return 0.5 * math.pi - wing.rotation_amplitude * _ops.fabs(_ops.sin(stroke_phase_angle(phase, wing.split_cycle)))


def stroke_quadrature(split_cycle: float, points_per_halfstroke: int = 64) -> tuple[np.ndarray, np.ndarray]:
    """Nodes t̂ and weights (summing to 1) for averages over one beat of a wing.

    Gauss–Legendre on each half-stroke separately: the integrands are smooth inside a
    half-stroke and have kinks at the reversals, which this puts on interval ends.
    """
    x01, w01 = unit_gauss_legendre(points_per_halfstroke)
    nodes = np.concatenate([split_cycle * x01, split_cycle + (1.0 - split_cycle) * x01])
    weights = np.concatenate([split_cycle * w01, (1.0 - split_cycle) * w01])
    return nodes, weights
