"""Scenarios simulated together (mavctl.closed_loop_batch.simulate_many) are the scenarios
simulated one by one (mavctl.closed_loop.simulate): every state within 1e-12 of its scale,
the same inputs, saturation flags, divergence and sample counts — for LQR and pole placement
at every fidelity, for runs of different lengths, with one run diverging, with delay and
noise; any other law falls back to simulate."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from mavctl.closed_loop import SimulationOptions, simulate
from mavctl.closed_loop_batch import is_linear_law, simulate_many
from mavctl.controllers import design_for
from mavctl.scales import state_scales
from mavctl.scenarios import InitialScenario, Scaled, load_scenarios

from closed_loop_support import FixedLaw

#: the criterion: relative to each state's scale
TOLERANCE = 1e-12


def _mismatch(a, b, scales) -> float:
    """The largest difference of two runs' states (NaN where both are NaN), per state scale;
    inf where one run has a state the other has not."""
    both = np.isnan(a.x) & np.isnan(b.x)
    if not np.array_equal(np.isnan(a.x), np.isnan(b.x)):
        return np.inf
    d = np.where(both, 0.0, np.abs(a.x - b.x)) / scales
    dm = np.where(np.isnan(a.x_mean) & np.isnan(b.x_mean), 0.0, np.abs(a.x_mean - b.x_mean)) / scales
    return float(max(d.max(), dm.max(initial=0.0)))


def _assert_same(one, many, plant):
    scales = state_scales(plant.vehicle, plant.flap_frequency)
    assert len(one) == len(many)
    for a, b in zip(one, many):
        assert b.scenario is a.scenario
        assert _mismatch(a, b, scales) <= TOLERANCE, a.scenario.name
        np.testing.assert_allclose(b.u, a.u, rtol=0, atol=1e-12 * np.max(plant.limits.upper))
        np.testing.assert_allclose(b.u_command, a.u_command, rtol=1e-9, atol=1e-15)
        assert np.array_equal(b.saturated, a.saturated), a.scenario.name
        assert (b.diverged, b.divergence, b.samples) == (a.diverged, a.divergence, a.samples)
        assert np.array_equal(b.reference, a.reference) and np.array_equal(b.wind, a.wind)
        assert (b.fidelity, b.controller, b.inputs, b.sample_wingbeats) == (a.fidelity, a.controller, a.inputs,
                                                                             a.sample_wingbeats)


@pytest.mark.parametrize("fidelity", ["linear", "averaged",
                                      "resolved"])
@pytest.mark.parametrize("spec", ["lqr", "pole_placement"])
def test_default_scenarios_together_are_the_scenarios_one_by_one(spec, fidelity):
    c = design_for("fruit_fly", spec)
    assert is_linear_law(c)
    scenarios = load_scenarios()
    one = [simulate(c, s, fidelity) for s in scenarios]
    _assert_same(one, simulate_many(c, scenarios, fidelity), c.plant)


def _kicks():
    """Runs of different lengths, one of which diverges (a 1.5 rad pitch: past 90° at once
    for the fruit fly's saturated inputs), one that saturates (0.1 m/s forward) and one of none."""
    return [InitialScenario(name="short", beats=7, state="theta_b", amplitude=Scaled(0.05)),
            InitialScenario(name="diverges", beats=60, state="theta_b", amplitude=Scaled(1.5)),
            InitialScenario(name="long", beats=40, state="u", amplitude=Scaled(0.1)),
            InitialScenario(name="none", beats=0, state="u", amplitude=Scaled(0.0))]


@pytest.mark.parametrize("fidelity", ["linear", "averaged"])
def test_runs_of_different_lengths_and_a_divergence(fidelity):
    c = design_for("fruit_fly", "lqr")
    scenarios = _kicks()
    one = [simulate(c, s, fidelity) for s in scenarios]
    assert one[1].diverged and not one[0].diverged and not one[2].diverged
    assert one[2].saturated.any()
    _assert_same(one, simulate_many(c, scenarios, fidelity), c.plant)


def test_delay_and_noise_are_those_of_simulate():
    c = design_for("fruit_fly", "pole_placement")
    options = SimulationOptions(input_delay=True, sensor_noise=0.05, seed=11)
    scenarios = _kicks()[:3]
    one = [simulate(c, s, "averaged", options=options) for s in scenarios]
    many = simulate_many(c, scenarios, "averaged", options=options)
    _assert_same(one, many, c.plant)
    assert all(r.options == options for r in many)


def test_the_criterion_fails_for_another_run():
    """The failing case of the criterion: a run with another noise seed is not the run."""
    c = design_for("fruit_fly", "lqr")
    s = _kicks()[2]
    a = simulate(c, s, "averaged", options=SimulationOptions(sensor_noise=0.05, seed=1))
    b, = simulate_many(c, [s], "averaged", options=SimulationOptions(sensor_noise=0.05, seed=2))
    assert _mismatch(a, b, state_scales(c.plant.vehicle, c.plant.flap_frequency)) > TOLERANCE


def test_other_laws_run_one_by_one():
    """A user's law and a wrapped law are not batched; their runs are simulate's."""
    c = design_for("fruit_fly", "lqr")
    law = FixedLaw(c.plant, 1e-3 * np.ones((40, len(c.plant.inputs))))
    assert not is_linear_law(law)

    class Wrapped(type(c)):
        def step(self, x, reference=None):
            return 0.5 * super().step(x, reference)

    wrapped = Wrapped(dataclasses.replace(c.design))
    assert not is_linear_law(wrapped)
    scenarios = _kicks()[:3]
    for ctrl in (law, wrapped):
        one = [simulate(ctrl, s, "averaged", plant=c.plant) for s in scenarios]
        _assert_same(one, simulate_many(ctrl, scenarios, "averaged", plant=c.plant), c.plant)
