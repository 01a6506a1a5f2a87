"""Pole placement: targets given directly or from per-axis specifications.

Specification: per axis — heave (w, z), longitudinal (u, q, θ_b, x) and lateral
(v, p, r, φ_b, y, ψ_b), each with one more pole under integral action — a damping
ratio ζ and a natural frequency ω_n in rad per wingbeat (or a 2% settling time
T_s in wingbeats, ω_n = 4/(ζ T_s)).  An axis with k poles gets ⌊k/2⌋ pairs at
ω_n, ρω_n, ρ²ω_n … (ρ = ``spread``) with damping ζ, and a real pole at the next
frequency if k is odd.  Discrete designs place z = exp(s·dt).  The gain comes from
python-control's ``place`` on the state-scaled plant (velocities ÷ U, rates ÷ n,
positions ÷ R), which keeps the problem well conditioned.
"""

from __future__ import annotations

import math
import warnings

import control
import numpy as np

from ..errors import ArgumentError, NotStabilizableError
from ..plant import Plant
from .base import Controller, design_matrices, is_stable
from .spec import ControllerSpec

#: Pole count of each axis without / with integral action.
AXES: dict[str, tuple[int, int]] = {"heave": (2, 3), "longitudinal": (4, 5), "lateral": (6, 7)}


def axis_poles(k: int, zeta: float, omega: float, spread: float) -> list[complex]:
    """k poles in the s-plane: pairs at ω, ρω, … with damping ζ, and a real pole if k is odd."""
    poles: list[complex] = []
    for j in range(k // 2):
        w = omega * spread**j
        poles += [complex(-zeta * w, w * math.sqrt(1 - zeta**2)), complex(-zeta * w, -w * math.sqrt(1 - zeta**2))]
    if k % 2:
        poles.append(complex(-omega * spread ** (k // 2), 0.0))
    return poles


def target_poles(plant: Plant, spec: ControllerSpec) -> tuple[np.ndarray, np.ndarray]:
    """(s-plane targets, targets in the design's plane) from the spec."""
    n = plant.flap_frequency
    integral = spec.integral_action
    size = 12 + (3 if integral else 0)
    if spec.poles["placement"] == "direct":
        given = spec.poles["values"]
        s = []
        for z in given:
            s.append(z * n)
            if z.imag != 0 and not any(abs(w - z.conjugate()) < 1e-12 for w in given):
                s.append(z.conjugate() * n)
        s = np.array(s)
        if len(s) != size:
            raise ArgumentError(f"pole placement needs {size} poles ({'with' if integral else 'without'} integral "
                                f"action) but the spec gives {len(s)} (counting conjugates)")
    else:
        s = []
        for axis, (k0, k1) in AXES.items():
            a = spec.axis(axis)
            omega = a.natural_frequency if a.natural_frequency is not None else 4.0 / (a.damping_ratio * a.settling_wingbeats)
            s += axis_poles(k1 if integral else k0, a.damping_ratio, omega * n, a.spread)
        s = np.array(s)
    if np.any(s.real >= 0):
        bad = [f"{z / n:.4g}" for z in s if z.real >= 0]
        raise ArgumentError(f"requested poles must be stable (Re < 0); got {', '.join(bad)} per wingbeat")
    if spec.discrete:
        dt = spec.sample_wingbeats * plant.dt
        return s, np.exp(s * dt)
    return s, s


def _check_multiplicity(poles: np.ndarray, rank: int) -> None:
    for z in poles:
        count = int(np.sum(np.abs(poles - z) <= 1e-9 * max(1.0, abs(z))))
        if count > rank:
            raise ArgumentError(f"pole {z:.6g} is requested {count} times but the plant has only {rank} independent "
                                f"inputs: a pole can be placed at most {rank} times")


def design_pole_placement(plant: Plant, spec: ControllerSpec) -> Controller:
    """State feedback placing the closed-loop poles at the spec's targets."""
    if not plant.controllable:
        names = "; ".join(m.name for m in plant.uncontrollable_modes)
        raise NotStabilizableError(f"{plant.vehicle.name}: pole placement needs a controllable plant; "
                                   f"the inputs {', '.join(plant.inputs)} leave uncontrollable: {names}")
    A, B, dt = design_matrices(plant, spec)
    s_targets, targets = target_poles(plant, spec)
    rank = int(np.linalg.matrix_rank(B))
    _check_multiplicity(targets, rank)
    scale = plant.state_scales()
    if spec.integral_action:
        scale = np.concatenate([scale, scale[9:12] / plant.flap_frequency])
    T = np.diag(1.0 / scale)
    Ti = np.diag(scale)
    try:
        with warnings.catch_warnings():
            # scipy's YT algorithm warns when its *robustness* iteration stops early; the
            # poles are placed all the same, and the placement error is checked below
            warnings.filterwarnings("ignore", message="Convergence was not reached")
            Ks = np.asarray(control.place(T @ A @ Ti, T @ B, targets))
    except Exception as exc:
        raise ArgumentError(f"pole placement failed: {exc}") from None
    K = Ks @ T
    cl = np.linalg.eigvals(A - B @ K)
    if not is_stable(cl, dt is not None):
        raise NotStabilizableError(f"pole placement gave an unstable closed loop: {np.round(cl, 4).tolist()}")
    err = max(np.min(np.abs(cl - z)) / max(abs(z), 1e-12) for z in targets)
    return Controller(name=spec.name, kind="pole_placement", plant=plant, spec=spec, dt=dt, K=K,
                      closed_loop_eigenvalues=cl, integral=spec.integral_action,
                      info={"target_poles": [[float(z.real), float(z.imag)] for z in targets],
                            "target_poles_per_wingbeat": [[float(z.real / plant.flap_frequency),
                                                           float(z.imag / plant.flap_frequency)] for z in s_targets],
                            "placement_error": float(err)})
