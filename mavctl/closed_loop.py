"""Closed-loop simulation of a plant with a controller, at three model fidelities.

The fidelities (:data:`FIDELITIES`; the one-beat maps are in :mod:`mavctl.simulators`):

1. ``linear``: the linear plant (by default the controller's design plant), exact
   zero-order hold over each wingbeat, wind entering through the airspeed derivatives;
2. ``averaged``: the nonlinear 6-DOF model with the cycle-averaged blade-element wrench;
3. ``resolved``: the nonlinear 6-DOF model with the wingbeat-resolved (time-periodic)
   wrench.

The controller samples once per wingbeat (or every whole number of beats) and its
output is held for the beat(s) — the wing kinematics change once per beat.  Actuator
saturation (range and rate limits of the vehicle file) always applies, and so do the vehicle's
actuator dynamics (``Vehicle.actuator_dynamics``, :mod:`mavctl.actuators`: a law not already
behind :class:`~mavctl.actuators.WithActuators` is put behind them); one beat of
input delay and sensor noise are options.  States are perturbations from the hover
trim (the trim state is zero: body aligned with the stroke plane, at rest).

Any object with ``inputs`` (names), ``dt`` (sample time [s], or None for one wingbeat),
``step(x, reference=None) -> u`` and ``reset()`` runs as a controller.  A law that also has
``preview_samples`` = N > 0 (MPC, NMPC) is called ``step(x, reference, preview=…)`` with the
reference at its next N samples, (N, 12) (the scenario's reference beyond the run's end
included), so it can plan along a moving reference; every other law sees the current point.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .actuators import behind_vehicle_actuators
from .controllers.base import Controller, Design, state_problem
from .errors import ArgumentError
from .plant import Plant
from .scales import noise_scales, state_scales
from .scenarios import Scenario
from .signals import FIDELITIES, STATE_INDEX, STATES
from .simulators import stepper

__all__ = ["FIDELITIES", "Run", "SimulationOptions", "open_loop", "simulate"]

_ATTITUDE = [STATE_INDEX["phi_b"], STATE_INDEX["theta_b"]]


@dataclass(frozen=True)
class SimulationOptions:
    """input_delay : apply each command one wingbeat late
    sensor_noise : std of the state measurement noise, as a fraction of each state's
        Bryson scale (0.1 U, 0.05 n, 10°, 1 R; :func:`mavctl.scales.noise_scales`) [-]
    seed : random seed of the noise
    resolved_steps_per_beat : RK4 steps per beat of the resolved model (None: its default)
    """

    input_delay: bool = False
    sensor_noise: float = 0.0
    seed: int = 0
    resolved_steps_per_beat: int | None = None


@dataclass(frozen=True)
class Run:
    """One closed-loop run.  Arrays are per wingbeat; K = scenario.beats.

    t : (K+1,) — beat start times [s]
    x : (K+1, 12) — states at beat starts (NaN after a divergence)
    x_mean : (K, 12) — wingbeat-averaged states
    u_command : (K, m) — controller outputs;  u : (K, m) — inputs applied after saturation
    saturated : (K,) bool — any input at its range or rate limit
    reference : (K+1, 12); wind : (K, 3) world frame [m/s]
    diverged : bool — the attitude passed 90°, or the state became non-finite or passed
        :data:`mavctl.controllers.base.STATE_LIMIT` × its scale; ``divergence`` says which, and when
    inputs : names of the m inputs
    sample_wingbeats : the controller sampled every this many beats
    options : the SimulationOptions of the run (input delay, sensor noise, seed)
    samples : how many times the controller ran
    fallbacks : samples in which the controller fell back from its solver's answer, per kind
        (the controller's ``fallback_counts``; empty for a linear law)
    """

    scenario: Scenario
    fidelity: str
    controller: str
    t: np.ndarray
    x: np.ndarray
    x_mean: np.ndarray
    u_command: np.ndarray
    u: np.ndarray
    saturated: np.ndarray
    reference: np.ndarray
    wind: np.ndarray
    diverged: bool
    inputs: tuple[str, ...]
    sample_wingbeats: int = 1
    options: SimulationOptions = SimulationOptions()
    samples: int = 0
    fallbacks: dict[str, int] = field(default_factory=dict)
    divergence: str | None = None

    @property
    def fallback_share(self) -> float:
        """Share of the controller's samples that fell back [-] (0 for a run without samples)."""
        return sum(self.fallbacks.values()) / self.samples if self.samples else 0.0


def _simulated_plant(controller: Any, plant: Plant | None) -> Plant:
    """The plant argument, else the controller's own; its inputs must be the controller's."""
    if plant is None:
        plant = getattr(controller, "plant", None)
        if plant is None:
            raise ArgumentError(f"controller {_name(controller)!r} has no plant: pass the plant to simulate")
    if tuple(plant.inputs) != tuple(controller.inputs):
        raise ArgumentError(f"controller inputs {tuple(controller.inputs)} differ from the plant's {tuple(plant.inputs)}")
    return plant


def _name(controller: Any) -> str:
    return getattr(controller, "name", type(controller).__name__)


def _sample_wingbeats(controller: Any, plant: Plant) -> int:
    """The controller's sample time in whole wingbeats (``dt`` None: one beat)."""
    if controller.dt is None:
        return 1
    every = int(round(controller.dt / plant.dt))
    if every < 1 or abs(every * plant.dt - controller.dt) > 1e-9 * plant.dt:
        raise ArgumentError(f"controller {_name(controller)!r}: sample time dt = {controller.dt:g} s is not a whole "
                            f"number of wingbeats (one wingbeat is {plant.dt:g} s)")
    return every


def simulate(controller: Any, scenario: Scenario, fidelity: str = "linear", plant: Plant | None = None,
             options: SimulationOptions = SimulationOptions()) -> Run:
    """Run ``scenario`` in closed loop with ``controller`` at ``fidelity``.

    Parameters
    ----------
    controller : a control law — ``inputs``, ``dt`` [s] (None: one wingbeat; else a whole
        number of wingbeats), ``step(x, reference)``, ``reset()``; reset before the run.
        Optional ``name`` (default: its class name), ``plant`` and ``preview_samples`` (see the
        module docstring).
    scenario : Scenario
    fidelity : str — "linear", "averaged" or "resolved"
    plant : Plant, optional — the simulated plant (default: ``controller.plant``, the
        design plant; the nonlinear fidelities use its blade-element model and trim)
    options : SimulationOptions

    The simulated vehicle's actuator dynamics apply to the law's commands, unless the law is
    already behind :class:`~mavctl.actuators.WithActuators` (an explicit actuator model replaces
    the vehicle's); ``Run.u_command`` is then the actuators' output.
    """
    plant = _simulated_plant(controller, plant)
    controller = behind_vehicle_actuators(controller, plant)
    step = stepper(plant, fidelity, options.resolved_steps_per_beat)
    every = _sample_wingbeats(controller, plant)
    K, m, v = scenario.beats, len(plant.inputs), plant.vehicle
    dt = plant.dt
    lower, upper = plant.limits.lower, plant.limits.upper
    rate = plant.limits.per_beat(dt)
    rng = np.random.default_rng(options.seed)
    scales = noise_scales(v, plant.flap_frequency)
    wind = scenario.wind(v)
    x = np.full((K + 1, len(STATES)), np.nan)
    x_mean = np.full((K, len(STATES)), np.nan)
    preview = int(getattr(controller, "preview_samples", 0) or 0)
    ahead = np.array([scenario.reference(v, k) for k in range(K + 1 + preview * every)])
    refs = ahead[:K + 1]
    u_cmd = np.full((K, m), np.nan)
    u_app = np.full((K, m), np.nan)
    sat = np.zeros(K, dtype=bool)
    x[0] = scenario.initial_state(plant)
    controller.reset()
    held = np.zeros(m)
    previous = np.zeros(m)   # the input applied in the previous beat (trim = 0)
    pending = np.zeros(m)    # for the one-beat delay
    bounds = state_scales(v, plant.flap_frequency)
    divergence = _divergence(x[0], bounds, 0)
    samples = 0
    for k in range(K if divergence is None else 0):
        if k % every == 0:
            measured = x[k] + (options.sensor_noise * scales * rng.standard_normal(len(STATES))
                               if options.sensor_noise > 0 else 0.0)
            if preview > 0:
                future = ahead[k + every * np.arange(1, preview + 1)]
                held = np.asarray(controller.step(measured, refs[k], preview=future), dtype=float)
            else:
                held = np.asarray(controller.step(measured, refs[k]), dtype=float)
            samples += 1
        u_cmd[k] = held
        wanted = pending if options.input_delay else held
        pending = held
        # np.clip's values, without its wrapper's overhead (a few µs a call, twice a beat)
        u = np.minimum(np.maximum(np.minimum(np.maximum(wanted, lower), upper), previous - rate), previous + rate)
        sat[k] = bool(np.any(np.abs(u - wanted) > 1e-12 * np.maximum(1.0, np.abs(wanted))))
        u_app[k] = u
        previous = u
        x_next, xm = step(x[k], u, wind[k])
        x_mean[k] = xm
        divergence = _divergence(x_next, bounds, k + 1)
        if divergence:
            break
        x[k + 1] = x_next
    return Run(scenario=scenario, fidelity=fidelity, controller=_name(controller),
               t=np.arange(K + 1) * dt, x=x, x_mean=x_mean, u_command=u_cmd, u=u_app, saturated=sat,
               reference=refs, wind=wind, diverged=divergence is not None, inputs=tuple(plant.inputs),
               sample_wingbeats=every, options=options, samples=samples,
               fallbacks=dict(getattr(controller, "fallback_counts", {})), divergence=divergence)


def _divergence(x: np.ndarray, scales: np.ndarray, beat: int) -> str | None:
    """Why the state ``x`` at ``beat`` ends a run — non-finite, beyond ``STATE_LIMIT`` × its
    scale (``scales``), or an attitude past 90° — or None."""
    problem = state_problem(x, scales)
    if problem is None and np.abs(x[_ATTITUDE]).max() > np.pi / 2:
        problem = f"the attitude reached {np.degrees(np.abs(x[_ATTITUDE]).max()):.0f}° (past 90°)"
    return None if problem is None else f"at beat {beat}: {problem}"


def open_loop(plant: Plant) -> Controller:
    """A controller that does nothing (u = 0): the open-loop vehicle, for comparison."""
    return Controller(Design(name="open_loop", kind="open_loop", plant=plant, spec=None, dt=plant.dt,
                             K=np.zeros((len(plant.inputs), len(STATES))),
                             closed_loop_eigenvalues=np.linalg.eigvals(np.asarray(plant.discrete().A)),
                             integral=False))
