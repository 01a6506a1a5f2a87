"""The controller API: the ControlLaw protocol, designs apart from runtime state, gains designed
elsewhere (``Controller.from_gain``), the design model, and the laws as python-control systems."""

from __future__ import annotations

import dataclasses

import control
import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

from mavctl.closed_loop import simulate
from mavctl.controllers import ControlLaw, Controller, Design, design
from mavctl.controllers import lqr as lqr_module
from mavctl.controllers.base import bryson_weights, design_matrices
from mavctl.controllers.lqr import lqr_gain
from mavctl.scales import noise_scales
from mavctl.scenarios import load_scenarios
from mavctl.controllers.spec import parse_spec
from mavctl.controllers.mpc import design_mpc
from mavctl.controllers.nmpc import design_nmpc
from mavctl.controllers.spec import MPCOptions, NMPCOptions, PoleSpec, Weights, load_spec
from mavctl.errors import ArgumentError, NotStabilizableError, SpecFileError
from mavctl.signals import STATES

TIMES = ["continuous", "discrete"]


def lqr_spec(time="discrete", integral=False, **fields):
    return parse_spec({"name": "t", "type": "lqr", "time": time, "integral_action": integral, **fields}, "<t>")


def pp_spec(time="discrete", integral=False):
    return parse_spec({"name": "t", "type": "pole_placement", "time": time, "integral_action": integral}, "<t>")


def assert_same_poles(a, b, rtol=1e-9):
    a, b = np.asarray(a), np.asarray(b)
    assert a.shape == b.shape
    cost = np.abs(a[:, None] - b[None, :])
    i, j = linear_sum_assignment(cost)
    assert np.all(cost[i, j] <= rtol * np.maximum(1.0, np.abs(b[j]))), (a[i], b[j])


def sample_state():
    x = np.zeros(len(STATES))
    x[[0, 3, 6, 7, 9, 11]] = [0.01, 0.5, 0.02, -0.03, 1e-3, -2e-3]
    return x


# -- the protocol and the design -----------------------------------------------------------

@pytest.mark.parametrize("kind", ["lqr", "pole_placement", "mpc"])
def test_every_controller_is_a_control_law(plants, kind):
    c = design(plants("fruit_fly"), kind)
    assert isinstance(c, ControlLaw) and isinstance(c.design, Design)
    for attr in ("name", "kind", "plant", "spec", "dt", "K", "closed_loop_eigenvalues", "integral", "stable",
                 "states", "inputs", "sample_time", "sample_wingbeats"):
        getattr(c, attr)
    with pytest.raises(dataclasses.FrozenInstanceError):
        c.design.K = np.zeros_like(c.K)


def test_replace_changes_the_design_not_the_original(plants):
    c = design(plants("fruit_fly"), "lqr")
    big = dataclasses.replace(c, K=2 * c.K)
    np.testing.assert_array_equal(big.K, 2 * c.K)
    np.testing.assert_array_equal(big.step(sample_state()), 2 * c.step(sample_state()))


@pytest.mark.parametrize("integral", [False, True], ids=["plain", "integral"])
@pytest.mark.parametrize("time", TIMES)
def test_design_model_is_the_specs_design_matrices(plants, time, integral):
    plant = plants("bumblebee")
    spec = lqr_spec(time, integral, sample_wingbeats=2)
    c = design(plant, spec)
    A, B, dt = c.design_model()
    A0, B0, dt0 = design_matrices(plant, spec)
    np.testing.assert_array_equal(A, A0)
    np.testing.assert_array_equal(B, B0)
    assert dt == dt0 and c.sample_wingbeats == (2 if time == "discrete" else 1)


# -- gains designed elsewhere --------------------------------------------------------------

def _dlqr_pair(plant):
    """(mavctl's discrete LQR, the same weights' control.dlqr gain wrapped with from_gain)."""
    spec = lqr_spec("discrete")
    own = design(plant, spec)
    Q, R = bryson_weights(plant, spec)
    sysd = plant.discrete()
    K, _S, _E = control.dlqr(np.asarray(sysd.A), np.asarray(sysd.B), Q, R)
    return own, Controller.from_gain(plant, K, dt=plant.dt)


@pytest.mark.parametrize("species", ["fruit_fly", "hawkmoth"])
def test_from_gain_dlqr_equals_mavctls_discrete_lqr(plants, species):
    plant = plants(species)
    own, c = _dlqr_pair(plant)
    assert c.kind == "from_gain" and c.spec is None and c.dt == own.dt and not c.integral
    # column by column: the states' scales span many decades
    np.testing.assert_allclose(c.K, own.K, rtol=1e-9, atol=1e-9 * np.abs(own.K).max())
    assert_same_poles(c.closed_loop_eigenvalues, own.closed_loop_eigenvalues)
    for x in (sample_state(), -3 * sample_state()):
        u, u_own = c.step(x), own.step(x)
        np.testing.assert_allclose(u, u_own, rtol=1e-9, atol=1e-9 * np.abs(u_own).max())


@pytest.mark.parametrize("time", TIMES)
def test_from_gain_with_integrators_has_the_designs_poles(plants, time):
    plant = plants("fruit_fly")
    own = design(plant, lqr_spec(time, True))
    c = Controller.from_gain(plant, own.K, dt=own.dt, name="copy")
    assert c.integral and c.name == "copy" and c.stable and c.states == own.states
    assert_same_poles(c.closed_loop_eigenvalues, own.closed_loop_eigenvalues)
    x = sample_state()
    for _ in range(3):
        np.testing.assert_array_equal(c.step(x), own.step(x))
    assert c.to_dict()["type"] == "from_gain" and c.to_dict()["integral_action"]


@pytest.mark.parametrize("shape", [(4, 13), (3, 12), (12, 4), (4,)])
def test_from_gain_rejects_a_wrong_shape(plants, shape):
    with pytest.raises(ArgumentError, match=r"\(4, 12\) or \(4, 15\).*got shape " + repr(shape).replace("(", r"\(")
                       .replace(")", r"\)")):
        Controller.from_gain(plants("fruit_fly"), np.zeros(shape))


@pytest.mark.parametrize("beats", [0.5, 1.5, 0.0, -1.0, float("nan")])
def test_from_gain_needs_whole_wingbeats(plants, beats):
    plant = plants("fruit_fly")
    with pytest.raises(ArgumentError, match="whole number of wingbeats"):
        Controller.from_gain(plant, np.zeros((4, 12)), dt=beats * plant.dt)


def test_from_gain_two_beats(plants):
    plant = plants("fruit_fly")
    c = Controller.from_gain(plant, np.zeros((4, 12)), dt=2 * plant.dt)
    assert c.sample_wingbeats == 2 and c.sample_time == 2 * plant.dt
    assert_same_poles(c.closed_loop_eigenvalues, np.linalg.eigvals(np.asarray(plant.discrete(2 * plant.dt).A)))


# -- python-control systems ----------------------------------------------------------------

@pytest.mark.parametrize("integral", [False, True], ids=["plain", "integral"])
@pytest.mark.parametrize("time", TIMES)
@pytest.mark.parametrize("make", [lqr_spec, pp_spec], ids=["lqr", "pole_placement"])
def test_interconnected_law_has_the_closed_loop_eigenvalues(plants, make, time, integral):
    plant = plants("hawkmoth")
    c = design(plant, make(time, integral))
    law = c.as_iosystem()
    assert law.input_labels == list(STATES) and law.output_labels == list(plant.inputs)
    open_loop = plant.continuous() if c.dt is None else plant.discrete(c.dt)
    closed = control.interconnect([open_loop, law], inputs=[], outputs=list(STATES))
    assert closed.nstates == len(c.states)
    assert_same_poles(np.linalg.eigvals(np.asarray(closed.A)), c.closed_loop_eigenvalues)


def test_linear_law_output_is_step_at_zero_heading(plants):
    c = design(plants("fruit_fly"), lqr_spec("discrete", True))
    law = c.as_iosystem()
    x = sample_state()
    np.testing.assert_allclose(law.output(0, np.zeros(3), x), c.step(x), rtol=1e-12, atol=1e-15)


def test_mpc_iosystem_output_is_step_with_inactive_constraints(plants):
    mpc = design(plants("fruit_fly"), "mpc")
    law = mpc.as_iosystem()
    assert law.isdtime() and law.dt == mpc.dt
    assert law.input_labels == list(STATES) and law.output_labels == list(mpc.inputs)
    x = 0.05 * sample_state()
    s0 = np.zeros(law.nstates)
    u1 = law.output(0, s0, x)
    u2 = law.output(0, s0, x)                    # no side effects: the same again
    np.testing.assert_array_equal(u1, u2)
    assert mpc.last is None and mpc.solves == 0  # the controller is untouched
    u = mpc.step(x)
    assert mpc.last.fallback is None and mpc.last.max_slack < 1e-9
    scale = 0.5 * (mpc.plant.limits.upper - mpc.plant.limits.lower)
    np.testing.assert_allclose(u1 / scale, u / scale, atol=1e-4)
    nxt = law.dynamics(0, s0, x)  # integrators advance as step() advances them
    np.testing.assert_allclose(nxt[:3], mpc._xi, rtol=1e-12)


# -- typed options and errors ----------------------------------------------------------------

def test_spec_tables_are_typed():
    s = load_spec("mpc")
    assert isinstance(s.weights, Weights) and isinstance(s.poles, PoleSpec)
    assert isinstance(s.mpc, MPCOptions) and isinstance(s.nmpc, NMPCOptions)
    assert s.mpc.horizon == 20 and s.weights.velocity == 0.1 and s.poles.values is None
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.mpc.horizon = 3


@pytest.mark.parametrize("designer", [design_mpc, design_nmpc], ids=["mpc", "nmpc"])
def test_predictive_designs_refuse_a_continuous_spec_alike(plants, designer):
    with pytest.raises(SpecFileError, match="discrete plant; got 'continuous'"):
        designer(plants("fruit_fly"), lqr_spec("continuous"))


# -- synthesis errors ------------------------------------------------------------------------

def test_lqr_relabels_only_synthesis_failures(plants, monkeypatch):
    plant = plants("fruit_fly")
    A, B, dt = design_matrices(plant, lqr_spec("discrete"))
    Q, R = bryson_weights(plant, lqr_spec("discrete"))

    def fails_with(exc):
        def dlqr(*args, **kwargs):
            raise exc
        return dlqr

    monkeypatch.setattr(lqr_module.control, "dlqr", fails_with(np.linalg.LinAlgError("singular")))
    with pytest.raises(NotStabilizableError, match="singular"):
        lqr_gain(A, B, Q, R, dt)
    monkeypatch.setattr(lqr_module.control, "dlqr", fails_with(TypeError("a programming error")))
    with pytest.raises(TypeError, match="a programming error"):
        lqr_gain(A, B, Q, R, dt)


@pytest.mark.parametrize("fidelity", ["linear", "averaged"])
def test_from_gain_dlqr_runs_like_mavctls_lqr_in_closed_loop(plants, fidelity):
    """A gain from control.dlqr wrapped with from_gain gives mavctl's own discrete LQR's
    closed-loop run (same Bryson weights) to 1e-9 of each state's scale."""
    plant = plants("fruit_fly")
    own, mine = _dlqr_pair(plant)
    scale = noise_scales(plant.vehicle, plant.flap_frequency)
    for scenario in (s for s in load_scenarios() if s.name in ("gust_side", "step_x")):
        a, b = simulate(mine, scenario, fidelity), simulate(own, scenario, fidelity)
        assert not a.diverged and not b.diverged
        assert np.max(np.abs(a.x - b.x) / scale) < 1e-9, scenario.name
        np.testing.assert_allclose(a.u, b.u, rtol=0, atol=1e-9 * np.abs(b.u).max())
