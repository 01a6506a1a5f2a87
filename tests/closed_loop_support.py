"""Shared helpers of the closed-loop tests (test_closed_loop_*, test_verify, test_robustness):
designed controllers, the default scenarios, an open-loop input schedule posing as a
controller, and the saturation check."""

from __future__ import annotations

import numpy as np
import pytest

from mavctl.controllers import design
from mavctl.scales import noise_scales
from mavctl.scenarios import load_scenarios
from mavctl.signals import STATE_INDEX

I = STATE_INDEX
POSITION = [I["x"], I["y"], I["z"]]


@pytest.fixture(scope="module")
def controllers(plants):
    """``controllers(species, spec)``: the bundled spec designed on the analytical plant."""
    cache = {}

    def get(species, spec="lqr"):
        if (species, spec) not in cache:
            cache[(species, spec)] = design(plants(species), spec)
        return cache[(species, spec)]

    return get


@pytest.fixture(scope="module")
def default_scenarios():
    return {s.name: s for s in load_scenarios()}


class FixedLaw:
    """An open-loop input schedule posing as a controller: u_k = schedule[k] whatever the state."""

    name = "schedule"

    def __init__(self, plant, schedule):
        self.plant = plant
        self.inputs = plant.inputs
        self.dt = None
        self.schedule = np.asarray(schedule, dtype=float)
        self.reset()

    def reset(self):
        self._k = 0

    def step(self, x, reference=None):
        u = self.schedule[self._k]
        self._k += 1
        return u


def feasible_schedule(plant, beats, seed, size=0.05):
    """Small random inputs: inside ``size`` × the actuator range, each beat's change within
    ``size`` × the rate limit (small, so the open-loop vehicle stays near hover)."""
    rng = np.random.default_rng(seed)
    rate = plant.limits.per_beat(plant.dt)
    u = np.cumsum(rng.uniform(-size, size, (beats, len(plant.inputs))) * rate, axis=0)
    return np.clip(u, size * plant.limits.lower, size * plant.limits.upper)



def scales(plant):
    """Typical magnitudes of the 12 states (0.1 U, 0.05 rad/beat, 10°, R) for comparisons."""
    return noise_scales(plant.vehicle, plant.flap_frequency)


def assert_saturation_respected(run, plant):
    """Applied inputs inside the range, and no change larger than the rate limit per beat."""
    u = run.u[np.isfinite(run.u).all(axis=1)]
    lim = plant.limits
    tol = 1e-12 * np.maximum(np.abs(lim.lower), np.abs(lim.upper))
    assert np.all(u <= lim.upper + tol) and np.all(u >= lim.lower - tol)
    steps = np.diff(np.vstack([np.zeros(len(plant.inputs)), u]), axis=0)  # from trim (0) at beat 0
    assert np.all(np.abs(steps) <= lim.per_beat(plant.dt) * (1 + 1e-9))
