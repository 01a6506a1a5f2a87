"""Periodic hover trim: the hover orbit of the wingbeat-resolved model.

The averaged trim (:mod:`mavctl.trim`) balances the *cycle-averaged* wrench; started from
it, the wingbeat-resolved model (:class:`mavctl.dynamics.ResolvedDynamics`) has a
periodic orbit in its body states, but its beat-mean velocity is not zero (it climbs or
sinks slowly).  :func:`periodic_trim` instead solves for the kinematics and the phase-0
body state together, on the one-beat map ``F`` of the resolved model::

    unknowns   z = (trim variable, stroke offset φ0, u v w p q r φ_b θ_b at t̂ = 0)   (10)
    equations  (F(x0) − x0)/scale for the 8 body states       one beat returns the state
               Δ(x, y, z)·n/U                                 zero beat-mean velocity
               Δψ_b [rad]                                     no mean yaw rate          (12)

with Gauss–Newton steps on the exact CasADi Jacobian of ``F`` (the twelve equations are
consistent: the lateral ones hold by symmetry at symmetric kinematics).  The mean
velocity is the world-frame displacement over the beat divided by the period, the
quantity the position integrates.  The stroke offset is always solved (it zeroes the
mean pitch moment, as in the averaged trim); the trim variable is the vehicle file's
(``[trim] variable``: stroke amplitude of both wings, or flap frequency).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import casadi as ca
import numpy as np

from . import blade_element as be
from . import dynamics as dyn
from .errors import TrimError
from .plant import Plant, build_plant
from .scales import state_scales
from .signals import STATES
from .vehicle import Vehicle

#: The states the one-beat map depends on (the vector field ignores ψ_b and position).
BODY_STATES: tuple[str, ...] = STATES[:8]
#: The neutral states: heading and position (Floquet multipliers exactly 1).
NEUTRAL_STATES: tuple[str, ...] = STATES[8:]
#: The largest accepted scaled residual of a periodic trim.
RESIDUAL_TOLERANCE: float = 1e-9

_BODY = slice(0, 8)


@dataclass(frozen=True)
class InBeatTrajectory:
    """The body motion over one beat of the periodic orbit, at the RK4 nodes.

    phases : (M+1,) array — t̂ from 0 to 1 [-]
    states : (M+1, 12) array — :data:`mavctl.signals.STATES`, SI
    """

    phases: np.ndarray
    states: np.ndarray


@dataclass(frozen=True)
class PeriodicTrim:
    """A periodic hover orbit of the wingbeat-resolved model.

    vehicle : str — the vehicle's name
    variable : str — the trim variable ("stroke_amplitude" or "flap_frequency")
    value : float — its periodic-trim value [rad or Hz]
    averaged_value : float — its value at the averaged trim [rad or Hz]
    stroke_offset : float — φ0 of both wings at the periodic trim [rad]
    averaged_stroke_offset : float — φ0 at the averaged trim [rad]
    params : (9,) array — the kinematic parameters :data:`mavctl.blade_element.PARAMETERS`, SI
    orbit_state : (12,) array — the state at t̂ = 0 (heading and position zero), SI
    residual : float — the largest scaled residual (state ÷ U, n, 1 rad; mean velocity ÷ U) [-]
    residual_vector : (12,) array — all scaled residuals (8 body states, 3 mean velocities, Δψ)
    mean_state : (12,) array — the state averaged over the beat (trapezoidal), SI
    peak_to_peak : dict[str, float] — in-beat swing of each body state [m/s, rad/s, rad]
    in_beat : InBeatTrajectory
    steps_per_beat : int — RK4 steps per beat of the resolved model solved
    iterations : int — Gauss–Newton iterations
    """

    vehicle: str
    variable: str
    value: float
    averaged_value: float
    stroke_offset: float
    averaged_stroke_offset: float
    params: np.ndarray
    orbit_state: np.ndarray
    residual: float
    residual_vector: np.ndarray
    mean_state: np.ndarray
    peak_to_peak: dict[str, float]
    in_beat: InBeatTrajectory
    steps_per_beat: int
    iterations: int

    @property
    def delta(self) -> float:
        """value − averaged_value [rad or Hz]."""
        return self.value - self.averaged_value

    @property
    def flap_frequency(self) -> float:
        """n at the periodic trim [Hz]."""
        return float(self.params[0])

    def to_dict(self) -> dict[str, Any]:
        return {"variable": self.variable, "value": self.value, "averaged_value": self.averaged_value,
                "delta": self.delta, "stroke_offset": self.stroke_offset,
                "averaged_stroke_offset": self.averaged_stroke_offset, "residual": self.residual,
                "steps_per_beat": self.steps_per_beat, "iterations": self.iterations,
                "orbit_state": dict(zip(STATES, map(float, self.orbit_state))),
                "peak_to_peak": dict(self.peak_to_peak),
                "params": dict(zip(be.PARAMETERS, map(float, self.params)))}


def as_plant(plant_or_vehicle: Plant | Vehicle | str) -> Plant:
    """A plant as given, or the default plant of a vehicle (object, bundled name or path)."""
    return plant_or_vehicle if isinstance(plant_or_vehicle, Plant) else build_plant(plant_or_vehicle)


def resolved_dynamics(plant: Plant, steps_per_beat: int | None = None) -> dyn.ResolvedDynamics:
    """The plant's wingbeat-resolved model (its strip model; ``steps_per_beat`` None: the default)."""
    if steps_per_beat is None:
        return dyn.ResolvedDynamics(plant.model)
    return dyn.ResolvedDynamics(plant.model, steps_per_beat=steps_per_beat)


def _trim_columns(variable: str) -> tuple[list[int], list[int]]:
    """Indices in :data:`mavctl.blade_element.PARAMETERS` of the trim variable and the stroke offset."""
    names = list(be.PARAMETERS)
    if variable == "stroke_amplitude":
        cols = [names.index("left_stroke_amplitude"), names.index("right_stroke_amplitude")]
    else:
        cols = [names.index("flap_frequency")]
    return cols, [names.index("left_stroke_offset"), names.index("right_stroke_offset")]


def gauss_newton(F: ca.Function, z0: np.ndarray, tol: float = 1e-13,
                 max_iterations: int = 30) -> tuple[np.ndarray, np.ndarray, int]:
    """Solve r(z) = 0 with ``F(z) -> (r, ∂r/∂z)`` by Gauss–Newton steps; returns (z, r, iterations)."""
    z = np.array(z0, dtype=float)
    for iteration in range(1, max_iterations + 1):
        r, J = F(z)
        r, J = np.array(r).ravel(), np.array(J)
        if not np.all(np.isfinite(J)) or not np.all(np.isfinite(r)):
            raise TrimError(f"periodic orbit: the one-beat map is not finite at iteration {iteration}")
        if np.max(np.abs(r)) <= tol:
            break
        z = z - np.linalg.lstsq(J, r, rcond=None)[0]
    return z, r, iteration


def beat_start_guess(d: dyn.ResolvedDynamics, params: np.ndarray) -> np.ndarray:
    """Phase-0 body state to start Newton from: minus the beat mean of a beat started at rest.

    (At rest the strip velocity vanishes at the stroke reversal, where the derivative of
    the wrench is 0/0 in CasADi: Newton must not start at the all-zero state.)
    """
    mean = np.array(d.beat(np.zeros(len(STATES)), params, np.zeros(3))[1]).ravel()
    return -mean[_BODY]


def in_beat_trajectory(d: dyn.ResolvedDynamics, x0: np.ndarray, params: np.ndarray) -> InBeatTrajectory:
    """The RK4 nodes of one beat from ``x0`` (no wind): the same steps as ``d.beat``."""
    M = d.steps_per_beat
    states = [np.asarray(x0, dtype=float)]
    for k in range(M):
        states.append(np.array(d.step(states[-1], k / M, params, np.zeros(3))).ravel())
    return InBeatTrajectory(phases=np.arange(M + 1) / M, states=np.array(states))


def periodic_trim(plant_or_vehicle: Plant | Vehicle | str, *, steps_per_beat: int | None = None,
                  tol: float = 1e-13, max_iterations: int = 30) -> PeriodicTrim:
    """The periodic hover orbit of the resolved model and the kinematics that hold it.

    Parameters
    ----------
    plant_or_vehicle : Plant, Vehicle or str — its strip model and averaged trim are the start
    steps_per_beat : int, optional — RK4 steps per beat (default: ``ResolvedDynamics``'s, the
        resolution of the resolved closed-loop fidelity)
    tol : float — Newton stops at this scaled residual [-]

    Raises
    ------
    TrimError — when the residual stays above :data:`RESIDUAL_TOLERANCE`.
    """
    plant = as_plant(plant_or_vehicle)
    v = plant.vehicle
    d = resolved_dynamics(plant, steps_per_beat)
    p0 = plant.trim_params
    cols, offset_cols = _trim_columns(plant.trim.trim_variable)
    scale = state_scales(v, plant.flap_frequency)
    U = v.mean_flapping_speed
    E = np.zeros((len(be.PARAMETERS), 2))
    E[cols, 0], E[offset_cols, 1] = 1.0, 1.0
    start = np.array([p0[cols[0]], p0[offset_cols[0]]])
    z = ca.MX.sym("z", 10)
    params = ca.DM(p0) + ca.DM(E) @ (z[0:2] - ca.DM(start))
    x0 = ca.vertcat(z[2:10], ca.DM.zeros(len(NEUTRAL_STATES)))
    x1 = d.beat(x0, params, ca.DM.zeros(3))[0]
    r = ca.vertcat((x1[_BODY] - x0[_BODY]) / ca.DM(scale[_BODY]), x1[9:12] * params[0] / U, x1[8])
    F = ca.Function("periodic_trim_residual", [z], [r, ca.jacobian(r, z)])
    guess = np.concatenate([start, beat_start_guess(d, p0)])
    zz, res, iterations = gauss_newton(F, guess, tol, max_iterations)
    worst = float(np.max(np.abs(res)))
    if not worst <= RESIDUAL_TOLERANCE:
        raise TrimError(f"{v.name}: periodic trim did not converge in {max_iterations} iterations "
                        f"(scaled residual {worst:.2e}, need <= {RESIDUAL_TOLERANCE:g})")
    p = p0 + E @ (zz[0:2] - start)
    orbit = np.concatenate([zz[2:], np.zeros(len(NEUTRAL_STATES))])
    traj = in_beat_trajectory(d, orbit, p)
    mean = np.array(d.beat(orbit, p, np.zeros(3))[1]).ravel()
    swing = traj.states.max(axis=0) - traj.states.min(axis=0)
    return PeriodicTrim(vehicle=v.name, variable=plant.trim.trim_variable, value=float(zz[0]),
                        averaged_value=float(start[0]), stroke_offset=float(zz[1]),
                        averaged_stroke_offset=float(start[1]), params=p, orbit_state=orbit, residual=worst,
                        residual_vector=res, mean_state=mean,
                        peak_to_peak={s: float(swing[i]) for i, s in enumerate(BODY_STATES)},
                        in_beat=traj, steps_per_beat=d.steps_per_beat, iterations=iterations)


def periodic_orbit(beat: Callable, guess: np.ndarray, scale: np.ndarray, tol: float = 1e-13,
                   max_iterations: int = 30) -> np.ndarray:
    """The phase-0 state of a periodic orbit of a one-beat map at fixed kinematics.

    beat : CasADi-callable ``x[N] -> x_next[N]`` (first output used)
    guess : (N,) array — start (not a point where the map has no derivative)
    scale : (N,) array — typical magnitudes; entries 0 mark neutral states, kept at their guess
    Returns the orbit's phase-0 state; raises :class:`TrimError` if the scaled residual
    stays above :data:`RESIDUAL_TOLERANCE`.
    """
    scale = np.asarray(scale, dtype=float)
    free = np.flatnonzero(scale > 0)
    z = ca.MX.sym("z", len(free))
    x = ca.MX(ca.DM(np.asarray(guess, dtype=float)))
    for k, i in enumerate(free):
        x[int(i)] = z[k]
    x1 = beat(x)
    x1 = x1[0] if isinstance(x1, (list, tuple)) else x1
    r = (x1[free.tolist()] - z) / ca.DM(scale[free])
    F = ca.Function("orbit_residual", [z], [r, ca.jacobian(r, z)])
    zz, res, _ = gauss_newton(F, np.asarray(guess, dtype=float)[free], tol, max_iterations)
    if not np.max(np.abs(res)) <= RESIDUAL_TOLERANCE:
        raise TrimError(f"periodic orbit did not converge (scaled residual {np.max(np.abs(res)):.2e})")
    out = np.array(guess, dtype=float)
    out[free] = zz
    return out


def orbit_scales(plant: Plant) -> np.ndarray:
    """(12,) scales of the body states (U, n, 1 rad) and 0 for the neutral heading and position."""
    s = state_scales(plant.vehicle, plant.flap_frequency)
    s[8:] = 0.0
    return s
