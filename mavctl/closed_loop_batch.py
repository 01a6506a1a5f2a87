"""Scenarios that share a plant and a linear controller, simulated together.

:func:`simulate_many` runs a list of scenarios in lock-step: each beat, the law runs for
every scenario still flying (one copy of the controller per scenario, so each keeps its
own integrators and reference filter), then one call advances all of them — one mapped
CasADi call (``f.map(N)`` of the beat) at the averaged and resolved fidelities, one matrix
product at the linear one (:meth:`mavctl.simulators.AveragedStepper.many` …).  Each run is
that of :func:`mavctl.closed_loop.simulate` of its scenario: the same saturation, rate
limit, delay, noise and divergence, to round-off.  A scenario that diverges or ends drops
out; the others go on.

Only a law that is linear in the state (:func:`is_linear_law`: a
:class:`mavctl.controllers.base.Controller` with the base ``step`` — LQR, pole placement,
a gain from elsewhere) is batched; any other (MPC, NMPC, a user's law) runs scenario by
scenario through :func:`~mavctl.closed_loop.simulate`.
"""

from __future__ import annotations

import copy
from typing import Any, Sequence

import numpy as np

from .closed_loop import Run, SimulationOptions, _divergence, _name, _sample_wingbeats, _simulated_plant, simulate
from .controllers.base import Controller
from .plant import Plant
from .scales import noise_scales, state_scales
from .scenarios import Scenario
from .signals import STATES
from .simulators import stepper

__all__ = ["is_linear_law", "simulate_many"]


def is_linear_law(controller: Any) -> bool:
    """True for a :class:`~mavctl.controllers.base.Controller` whose ``step`` and ``reset`` are
    the base class's (u = −K·[x − r; ξ]: LQR, pole placement, ``from_gain``, open loop)."""
    return (isinstance(controller, Controller) and type(controller).step is Controller.step
            and type(controller).reset is Controller.reset)


class _Lane:
    """One scenario's run in the lock-step: its arrays, its controller copy and its loop state
    (the body of :func:`mavctl.closed_loop.simulate`'s loop, split at the beat call)."""

    def __init__(self, controller: Controller, scenario: Scenario, plant: Plant, options: SimulationOptions,
                 every: int):
        self.controller = copy.copy(controller)
        self.controller.reset()
        self.scenario, self.options, self.every = scenario, options, every
        K, m, v = scenario.beats, len(plant.inputs), plant.vehicle
        self.K = K
        self.lower, self.upper = plant.limits.lower, plant.limits.upper
        self.rate = plant.limits.per_beat(plant.dt)
        self.rng = np.random.default_rng(options.seed)
        self.noise = noise_scales(v, plant.flap_frequency)
        self.wind = scenario.wind(v)
        self.x = np.full((K + 1, len(STATES)), np.nan)
        self.x_mean = np.full((K, len(STATES)), np.nan)
        self.refs = np.array([scenario.reference(v, k) for k in range(K + 1)])
        self.u_cmd = np.full((K, m), np.nan)
        self.u_app = np.full((K, m), np.nan)
        self.sat = np.zeros(K, dtype=bool)
        self.x[0] = scenario.initial_state(plant)
        self.held, self.previous, self.pending = np.zeros(m), np.zeros(m), np.zeros(m)
        self.bounds = state_scales(v, plant.flap_frequency)
        self.divergence = _divergence(self.x[0], self.bounds, 0)
        self.samples = 0

    def flying(self, k: int) -> bool:
        return self.divergence is None and k < self.K

    def command(self, k: int) -> np.ndarray:
        """The input applied in beat ``k`` (the law when it samples, then delay and limits)."""
        opts = self.options
        if k % self.every == 0:
            measured = self.x[k] + (opts.sensor_noise * self.noise * self.rng.standard_normal(len(STATES))
                                    if opts.sensor_noise > 0 else 0.0)
            self.held = np.asarray(self.controller.step(measured, self.refs[k]), dtype=float)
            self.samples += 1
        self.u_cmd[k] = self.held
        wanted = self.pending if opts.input_delay else self.held
        self.pending = self.held
        u = np.clip(wanted, self.lower, self.upper)
        u = np.clip(u, self.previous - self.rate, self.previous + self.rate)
        self.sat[k] = bool(np.any(np.abs(u - wanted) > 1e-12 * np.maximum(1.0, np.abs(wanted))))
        self.u_app[k] = u
        self.previous = u
        return u

    def advance(self, k: int, x_next: np.ndarray, x_mean: np.ndarray) -> None:
        self.x_mean[k] = x_mean
        self.divergence = _divergence(x_next, self.bounds, k + 1)
        if self.divergence is None:
            self.x[k + 1] = x_next

    def run(self, fidelity: str, plant: Plant) -> Run:
        c = self.controller
        return Run(scenario=self.scenario, fidelity=fidelity, controller=_name(c),
                   t=np.arange(self.K + 1) * plant.dt, x=self.x, x_mean=self.x_mean, u_command=self.u_cmd,
                   u=self.u_app, saturated=self.sat, reference=self.refs, wind=self.wind,
                   diverged=self.divergence is not None, inputs=tuple(plant.inputs), sample_wingbeats=self.every,
                   options=self.options, samples=self.samples, fallbacks=dict(c.fallback_counts),
                   divergence=self.divergence)


def simulate_many(controller: Any, scenarios: Sequence[Scenario], fidelity: str = "linear",
                  plant: Plant | None = None, options: SimulationOptions = SimulationOptions()) -> list[Run]:
    """:func:`mavctl.closed_loop.simulate` of each of ``scenarios`` (same arguments), the
    scenarios simulated together when the law is linear (:func:`is_linear_law`), else one
    after the other.  Returns the runs in the order of ``scenarios``; the controller itself
    is left reset (each scenario runs on its own copy)."""
    scenarios = list(scenarios)
    if not is_linear_law(controller):
        return [simulate(controller, s, fidelity, plant, options) for s in scenarios]
    plant = _simulated_plant(controller, plant)
    step = stepper(plant, fidelity, options.resolved_steps_per_beat)
    every = _sample_wingbeats(controller, plant)
    lanes = [_Lane(controller, s, plant, options, every) for s in scenarios]
    controller.reset()
    for k in range(max((lane.K for lane in lanes), default=0)):
        active = [lane for lane in lanes if lane.flying(k)]
        if not active:
            break
        U = np.array([lane.command(k) for lane in active])
        X = np.array([lane.x[k] for lane in active])
        W = np.array([lane.wind[k] for lane in active])
        X_next, X_mean = step.many(X, U, W)
        for lane, x_next, x_mean in zip(active, X_next, X_mean):
            lane.advance(k, x_next, x_mean)
    return [lane.run(fidelity, plant) for lane in lanes]
