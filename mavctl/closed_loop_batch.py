"""Scenarios that share a plant and a linear controller, simulated together.

:func:`simulate_many` runs a list of scenarios in lock-step: each beat, the law runs for
every scenario still flying at once (on (N, ·) arrays, one matrix product; each scenario
keeps its own integrators and filtered reference), then one call advances all of them —
one mapped CasADi call (``f.map(N)`` of the beat) at the averaged and resolved
fidelities, one matrix product at the linear one
(:meth:`mavctl.simulators.AveragedStepper.many` …).  Each run is that of :func:`mavctl.closed_loop.simulate` of its scenario: the same saturation, rate
limit, delay, noise and divergence, to round-off.  A scenario that diverges or ends drops
out; the others go on.

Only a law that is linear in the state (:func:`is_linear_law`: a
:class:`mavctl.controllers.base.Controller` with the base ``step`` — LQR, pole placement,
a gain from elsewhere) is batched; any other (MPC, NMPC, a user's law) runs scenario by
scenario through :func:`~mavctl.closed_loop.simulate`.
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from .closed_loop import (_ATTITUDE, Run, SimulationOptions, _divergence, _name, _sample_wingbeats, _simulated_plant,
                          simulate)
from .controllers.base import _INTEGRATED_INDEX, _IPSI, _IX, _IY, INTEGRATED, STATE_LIMIT, Controller
from .frames import to_heading_frame, wrap_angle
from .plant import Plant
from .scales import noise_scales, state_scales
from .scenarios import Scenario
from .signals import STATES
from .simulators import Stepper, stepper

__all__ = ["is_linear_law", "simulate_many"]


#: the methods that make up Controller's linear law (a subclass that replaces one is not batched)
_LAW_METHODS = ("step", "reset", "_augmented_error", "_filtered_reference", "_advance_integrators")


def is_linear_law(controller: Any) -> bool:
    """True for a :class:`~mavctl.controllers.base.Controller` whose law is the base class's
    (u = −K·[x − r; ξ]: LQR, pole placement, ``from_gain``, open loop)."""
    return isinstance(controller, Controller) and all(
        getattr(type(controller), name) is getattr(Controller, name) for name in _LAW_METHODS)


class _LinearLaws:
    """:meth:`mavctl.controllers.base.Controller.step` of one linear law for N vehicles at once,
    each with its own integrators and filtered reference (from :meth:`~Controller.reset`):
    the reference filter, the heading-frame position error and wrapped heading error,
    u = −K·[e; ξ], and the conditional integration, on (N, ·) arrays."""

    def __init__(self, controller: Controller, n: int):
        self.K = np.asarray(controller.K, dtype=float)
        self.integral, self.alpha = controller.integral, controller.reference_filter_gain
        self.sample_time, self.limits = controller.sample_time, controller.plant.limits
        self.xi = np.zeros((n, len(INTEGRATED)))
        self.reference = np.zeros((n, len(STATES)))

    def step(self, lanes: np.ndarray, X: np.ndarray, R: np.ndarray) -> np.ndarray:
        """Inputs (len(lanes), m) for states X and references R of the vehicles ``lanes``."""
        if self.alpha != 1.0:
            d = R - self.reference[lanes]
            d[:, _IPSI] = wrap_angle(d[:, _IPSI])
            R = self.reference[lanes] = self.reference[lanes] + self.alpha * d
        E = X - R
        E[:, _IPSI] = wrap_angle(E[:, _IPSI])
        E[:, _IX], E[:, _IY] = to_heading_frame(E[:, _IX], E[:, _IY], X[:, _IPSI])
        if not self.integral:
            return -(E @ self.K.T)
        U = -(np.hstack([E, self.xi[lanes]]) @ self.K.T)
        inside = ~(np.any(U > self.limits.upper, axis=1) | np.any(U < self.limits.lower, axis=1))
        self.xi[lanes[inside]] += self.sample_time * E[inside][:, _INTEGRATED_INDEX]
        return U


class _Lanes:
    """N scenarios' runs in lock-step: their arrays and loop state (what the loop of
    :func:`mavctl.closed_loop.simulate` keeps for one run, here for N, on (N, ·) arrays)."""

    def __init__(self, controller: Controller, scenarios: list[Scenario], plant: Plant, options: SimulationOptions,
                 every: int):
        n, m, v = len(scenarios), len(plant.inputs), plant.vehicle
        self.scenarios, self.options, self.every, self.plant = scenarios, options, every, plant
        self.law = _LinearLaws(controller, n)
        self.beats = np.array([s.beats for s in scenarios], dtype=int)
        self.rate = plant.limits.per_beat(plant.dt)
        self.rngs = [np.random.default_rng(options.seed) for _ in scenarios]
        self.noise = noise_scales(v, plant.flap_frequency)
        self.bounds = state_scales(v, plant.flap_frequency)
        self.wind = [s.wind(v) for s in scenarios]
        self.refs = [np.array([s.reference(v, k) for k in range(s.beats + 1)]) for s in scenarios]
        self.x = [np.full((s.beats + 1, len(STATES)), np.nan) for s in scenarios]
        self.x_mean = [np.full((s.beats, len(STATES)), np.nan) for s in scenarios]
        self.u_cmd = [np.full((s.beats, m), np.nan) for s in scenarios]
        self.u_app = [np.full((s.beats, m), np.nan) for s in scenarios]
        self.sat = [np.zeros(s.beats, dtype=bool) for s in scenarios]
        self.held, self.previous, self.pending = np.zeros((n, m)), np.zeros((n, m)), np.zeros((n, m))
        self.samples = np.zeros(n, dtype=int)
        self.divergence: list[str | None] = []
        for x, s in zip(self.x, scenarios):
            x[0] = s.initial_state(plant)
            self.divergence.append(_divergence(x[0], self.bounds, 0))

    def flying(self, k: int) -> np.ndarray:
        """The lanes still running at beat ``k``."""
        return np.array([i for i, d in enumerate(self.divergence) if d is None and k < self.beats[i]], dtype=int)

    def beat(self, k: int, lanes: np.ndarray, step: Stepper) -> None:
        """Beat ``k`` of ``lanes``: the law when it samples, delay and limits, one batched beat."""
        opts, limits = self.options, self.plant.limits
        X = np.array([self.x[i][k] for i in lanes])
        if k % self.every == 0:
            measured = X
            if opts.sensor_noise > 0:
                measured = X + np.array([opts.sensor_noise * self.noise * self.rngs[i].standard_normal(len(STATES))
                                         for i in lanes])
            self.held[lanes] = self.law.step(lanes, measured, np.array([self.refs[i][k] for i in lanes]))
            self.samples[lanes] += 1
        held = self.held[lanes]
        wanted = self.pending[lanes] if opts.input_delay else held
        self.pending[lanes] = held
        previous = self.previous[lanes]
        U = np.clip(np.clip(wanted, limits.lower, limits.upper), previous - self.rate, previous + self.rate)
        sat = np.any(np.abs(U - wanted) > 1e-12 * np.maximum(1.0, np.abs(wanted)), axis=1)
        self.previous[lanes] = U
        X_next, X_mean = step.many(X, U, np.array([self.wind[i][k] for i in lanes]))
        # a cheap test that passes every state _divergence would pass; the rest it decides
        calm = (np.all(np.abs(X_next) <= 0.5 * STATE_LIMIT * self.bounds, axis=1)
                & np.all(np.abs(X_next[:, _ATTITUDE]) <= 0.99 * np.pi / 2, axis=1))
        for j, i in enumerate(lanes):
            self.u_cmd[i][k], self.u_app[i][k], self.sat[i][k] = held[j], U[j], sat[j]
            self.x_mean[i][k] = X_mean[j]
            if not calm[j]:
                self.divergence[i] = _divergence(X_next[j], self.bounds, k + 1)
            if self.divergence[i] is None:
                self.x[i][k + 1] = X_next[j]

    def runs(self, controller: Controller, fidelity: str) -> list[Run]:
        plant = self.plant
        return [Run(scenario=s, fidelity=fidelity, controller=_name(controller),
                    t=np.arange(s.beats + 1) * plant.dt, x=self.x[i], x_mean=self.x_mean[i],
                    u_command=self.u_cmd[i], u=self.u_app[i], saturated=self.sat[i], reference=self.refs[i],
                    wind=self.wind[i], diverged=self.divergence[i] is not None, inputs=tuple(plant.inputs),
                    sample_wingbeats=self.every, options=self.options, samples=int(self.samples[i]),
                    fallbacks={}, divergence=self.divergence[i])
                for i, s in enumerate(self.scenarios)]


def simulate_many(controller: Any, scenarios: Sequence[Scenario], fidelity: str = "linear",
                  plant: Plant | None = None, options: SimulationOptions = SimulationOptions()) -> list[Run]:
    """:func:`mavctl.closed_loop.simulate` of each of ``scenarios`` (same arguments), the
    scenarios simulated together when the law is linear (:func:`is_linear_law`) and the vehicle
    has no actuator dynamics, else one after the other.  Returns the runs in the order of ``scenarios``; the controller itself
    is left reset."""
    scenarios = list(scenarios)
    if not is_linear_law(controller) or getattr(_simulated_plant(controller, plant).vehicle,
                                                "actuator_dynamics", None) is not None:
        return [simulate(controller, s, fidelity, plant, options) for s in scenarios]
    plant = _simulated_plant(controller, plant)
    step = stepper(plant, fidelity, options.resolved_steps_per_beat)
    lanes = _Lanes(controller, scenarios, plant, options, _sample_wingbeats(controller, plant))
    controller.reset()
    for k in range(max((s.beats for s in scenarios), default=0)):
        flying = lanes.flying(k)
        if not len(flying):
            break
        lanes.beat(k, flying, step)
    return lanes.runs(controller, fidelity)
