"""The closed-loop simulator: determinism, saturation and delay, the physics of each fidelity
(the linear fidelity is the exact zero-order hold of (A, B); wind acts only through the
airspeed; the averaged nonlinear model agrees with the blade-element linearization to
first order; the periodic orbit is a fixed point of the resolved beat map), and any
duck-typed control law runs."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import scipy.linalg

from mavctl import dynamics as dyn
from mavctl.closed_loop import SimulationOptions, open_loop, simulate
from mavctl.errors import ArgumentError
from mavctl.frames import to_heading_frame, wrap_angle
from mavctl.metrics import compute_metrics
from mavctl.scenarios import InitialScenario, ModeScenario, Scaled, WindStepScenario
from mavctl.simulators import periodic_orbit

from closed_loop_support import (I, FixedLaw, assert_saturation_respected, controllers,  # noqa: F401
                                 default_scenarios, feasible_schedule, scales)


# -- determinism, saturation, delay ---------------------------------------------------------------

def test_turbulence_is_seeded(controllers, default_scenarios):
    c = controllers("fruit_fly")
    sc = default_scenarios["turbulence"]
    a, b = simulate(c, sc, "linear"), simulate(c, sc, "linear")
    assert np.array_equal(a.wind, b.wind) and np.array_equal(a.x, b.x) and np.array_equal(a.u, b.u)
    other = simulate(c, dataclasses.replace(sc, seed=sc.seed + 1), "linear")
    assert not np.allclose(other.wind, a.wind) and not np.allclose(other.x, a.x)
    assert np.abs(a.wind).max() > 0


def test_sensor_noise_is_seeded(controllers, default_scenarios):
    c = controllers("fruit_fly")
    sc = default_scenarios["step_x"]
    opts = SimulationOptions(sensor_noise=0.05, seed=3)
    a, b = simulate(c, sc, "linear", options=opts), simulate(c, sc, "linear", options=opts)
    assert np.array_equal(a.x, b.x) and np.array_equal(a.u_command, b.u_command)
    other = simulate(c, sc, "linear", options=dataclasses.replace(opts, seed=4))
    clean = simulate(c, sc, "linear")
    assert not np.allclose(other.x, a.x) and not np.allclose(clean.x, a.x)


@pytest.mark.parametrize("fidelity", ["linear", "averaged"])
def test_saturation_applies_even_with_a_huge_gain(controllers, default_scenarios, fidelity):
    c = controllers("hawkmoth")
    huge = dataclasses.replace(c, K=1e3 * c.K)
    p = c.plant
    for name in ("step_x", "gust_side", "mode2_pitch_oscillation"):
        run = simulate(huge, dataclasses.replace(default_scenarios[name], beats=60), fidelity)
        assert_saturation_respected(run, p)
        ok = np.isfinite(run.u).all(axis=1)
        assert run.saturated[ok].any()
        assert np.abs(run.u_command[ok]).max() > np.abs(p.limits.upper).max()   # the commands were wild
        unsat = ok & ~run.saturated
        assert np.allclose(run.u[unsat], run.u_command[unsat], rtol=1e-12, atol=0)


def test_input_delay_shifts_the_applied_input_by_one_beat(plants):
    p = plants("fruit_fly")
    beats = 30
    schedule = feasible_schedule(p, beats, seed=2)
    sc = ModeScenario(name="mode2", beats=beats, mode=2, amplitude=Scaled(math.radians(2)))
    now = simulate(FixedLaw(p, schedule), sc, "linear")
    late = simulate(FixedLaw(p, schedule), sc, "linear", options=SimulationOptions(input_delay=True))
    assert np.array_equal(now.u, schedule)                  # feasible: applied as commanded
    assert np.array_equal(late.u_command, now.u_command)
    assert np.all(late.u[0] == 0) and np.array_equal(late.u[1:], now.u[:-1])
    # the delayed run is the undelayed run of the shifted schedule
    shifted = simulate(FixedLaw(p, np.vstack([np.zeros(len(p.inputs)), schedule[:-1]])), sc, "linear")
    assert np.allclose(late.x / scales(p), shifted.x / scales(p), rtol=0, atol=1e-12)
    assert not np.allclose(late.x / scales(p), now.x / scales(p), rtol=0, atol=1e-6)


def test_input_delay_in_closed_loop(controllers, default_scenarios):
    """With the delay, u[k] = the saturated u_command[k − 1] (range, then rate from u[k − 1])."""
    c = controllers("bumblebee")
    p = c.plant
    run = simulate(c, default_scenarios["step_z"], "linear", options=SimulationOptions(input_delay=True))
    assert np.all(run.u[0] == 0)
    rate = p.limits.per_beat(p.dt)
    for k in range(1, run.scenario.beats):
        expected = np.clip(np.clip(run.u_command[k - 1], p.limits.lower, p.limits.upper),
                           run.u[k - 1] - rate, run.u[k - 1] + rate)
        assert np.array_equal(run.u[k], expected)
    assert compute_metrics(run, p).settling_beats is not None   # the delayed loop still settles


# -- physics of the simulator -----------------------------------------------------------------------

@pytest.mark.parametrize("species", ["fruit_fly", "hawkmoth"])
def test_linear_fidelity_is_the_zero_order_hold(plants, species):
    p = plants(species)
    beats = 20
    schedule = feasible_schedule(p, beats, seed=5)
    sc = ModeScenario(name="mode5", beats=beats, mode=5, amplitude=Scaled(math.radians(3)))
    run = simulate(FixedLaw(p, schedule), sc, "linear")
    assert np.array_equal(run.u, schedule)
    sysd = p.discrete()                   # python-control's ZOH over one beat
    Ad, Bd = np.asarray(sysd.A), np.asarray(sysd.B)
    x = run.x[0].copy()
    assert np.abs(x).max() > 0
    for k in range(beats):
        x = Ad @ x + Bd @ schedule[k]
        assert np.allclose(run.x[k + 1] / scales(p), x / scales(p), rtol=0, atol=1e-10)
    # the wingbeat mean is (1/dt)∫ x(s) ds over the beat: Gauss–Legendre on the exact solution
    n, m = p.B.shape
    nodes, weights = np.polynomial.legendre.leggauss(12)
    big = np.block([[p.A, p.B], [np.zeros((m, n + m))]])
    for k in (0, 7, beats - 1):
        mean = np.zeros(n)
        for s, w in zip(0.5 * (nodes + 1) * p.dt, 0.5 * weights):
            E = scipy.linalg.expm(big * s)
            mean += w * (E[:n, :n] @ run.x[k] + E[:n, n:] @ schedule[k])
        assert np.allclose(run.x_mean[k] / scales(p), mean / scales(p), rtol=0, atol=1e-10)


AXIS_WIND = [("u", (-1.0, 0.0, 0.0)), ("v", (0.0, -1.0, 0.0)), ("w", (0.0, 0.0, -1.0))]


def _moving_and_windy(p, state, direction, V, beats, fidelity):
    ol = open_loop(p)
    moving = simulate(ol, InitialScenario(name="moving", beats=beats, state=state,
                                   amplitude=Scaled(V)), fidelity)
    windy = simulate(ol, WindStepScenario(name="windy", beats=beats, speed=Scaled(V),
                                  direction=direction, start_beat=0), fidelity)
    return moving.x - moving.x[0], windy.x - windy.x[0]


@pytest.mark.parametrize("state, direction", AXIS_WIND, ids=[a for a, _ in AXIS_WIND])
def test_wind_enters_the_linear_model_through_the_airspeed(plants, state, direction):
    """Moving at V in still air changes the state as hovering in a wind −V does (the same
    airspeed); only the position differs, by V·t."""
    p = plants("hawkmoth")
    V = 0.05 * p.vehicle.mean_flapping_speed
    beats = 3
    d_moving, d_windy = _moving_and_windy(p, state, direction, V, beats, "linear")
    sc = scales(p)
    assert np.allclose(d_moving[:, :9] / sc[:9], d_windy[:, :9] / sc[:9], rtol=0, atol=1e-12)
    drift = np.outer(np.arange(beats + 1) * p.dt * V, -np.asarray(direction))
    assert np.allclose((d_moving[:, 9:] - d_windy[:, 9:]) / sc[9:], drift / sc[9:], rtol=0, atol=1e-12)
    assert d_moving[1, I[state]] < 0            # drag: the airspeed decays
    assert np.abs(d_windy[1, :9] / sc[:9]).max() > 1e-3


@pytest.mark.parametrize("state, direction", AXIS_WIND, ids=[a for a, _ in AXIS_WIND])
def test_wind_enters_the_averaged_model_through_the_airspeed(plants, state, direction):
    """Nonlinear: the same to first order in V over one beat (the difference, from the
    attitude change and ω × ν, is of second order: halving V quarters it)."""
    p = plants("hawkmoth")
    U = p.vehicle.mean_flapping_speed
    sc = scales(p)
    mismatch, response = [], []
    for V in (0.05 * U, 0.025 * U):
        d_moving, d_windy = _moving_and_windy(p, state, direction, V, 1, "averaged")
        mismatch.append(np.abs((d_moving - d_windy)[:, :9] / sc[:9]).max())
        response.append(np.abs(d_windy[:, :9] / sc[:9]).max())
    assert mismatch[1] < 0.02 * response[1]
    assert mismatch[1] < 1e-12 or 3.5 < mismatch[0] / mismatch[1] < 4.5


@pytest.mark.parametrize("state", ["u", "v", "w", "p", "q", "r", "phi_b", "theta_b"])
def test_averaged_model_linearizes_to_the_blade_element_plant(plants, state):
    """Over 5 beats from a small perturbation, averaged − linear(blade-element A) is second
    order: halving the perturbation quarters it."""
    p = plants("fruit_fly")
    pb = plants("fruit_fly", "blade-element")
    ol = open_loop(p)
    sc = scales(p)
    beats = 5
    rest = simulate(ol, InitialScenario(name="rest", beats=beats, state=state, amplitude=Scaled(0.0)),
                    "averaged").x                 # the trim's own (tiny) drift under this quadrature
    mismatch, response = [], []
    for eps in (0.5, 0.25):                       # × the state's scale (0.05 U, 0.025 rad/beat, 5°)
        sc_run = InitialScenario(name="kick", beats=beats, state=state,
                          amplitude=Scaled(eps * sc[I[state]]))
        averaged = simulate(ol, sc_run, "averaged").x - rest
        linear = simulate(ol, sc_run, "linear", plant=pb).x
        mismatch.append(np.abs((averaged - linear) / sc).max())
        response.append(np.abs(linear / sc).max())
    assert mismatch[1] < 0.05 * response[1]
    assert 3.5 < mismatch[0] / mismatch[1] < 4.5


@pytest.mark.parametrize("species", ["fruit_fly", "bumblebee"])
def test_periodic_orbit_is_a_fixed_point_of_the_resolved_beat(plants, species):
    p = plants(species)
    beat = dyn.ResolvedDynamics(p.model).beat       # the resolved fidelity's default map
    params = p.trim_params
    orbit = periodic_orbit(beat, params)
    sc = scales(p)
    image = np.array(beat(orbit, params, np.zeros(3))[0]).ravel()
    assert np.abs((image[:8] - orbit[:8]) / sc[:8]).max() < 1e-10
    assert np.all(orbit[8:] == 0)
    # the hover is an orbit, not a point: the all-zero state is not mapped onto itself
    zero_image = np.array(beat(np.zeros(12), params, np.zeros(3))[0]).ravel()
    assert np.abs(zero_image[:8] / sc[:8]).max() > 1e-3
    assert np.abs(orbit[:8] / sc[:8]).max() > 0.1          # e.g. the pitch-rate swing


# -- any duck-typed control law runs ------------------------------------------------------------------

class MyLQR:
    """A user's own control law: only ``inputs``, ``dt``, ``step`` and ``reset``, applying the
    gain of mavctl's LQR (with its position integrators and conditional integration)."""

    def __init__(self, lqr):
        self.inputs = tuple(lqr.inputs)
        self.dt = lqr.dt
        self._K, self._integral, self._limits = np.asarray(lqr.K), lqr.integral, lqr.plant.limits
        self._beat = lqr.sample_time
        self.reset()

    def reset(self):
        self._xi = np.zeros(3)

    def step(self, x, reference=None):
        e = np.asarray(x, float) - (0.0 if reference is None else np.asarray(reference, float))
        e[I["psi_b"]] = wrap_angle(e[I["psi_b"]])
        e[I["x"]], e[I["y"]] = to_heading_frame(e[I["x"]], e[I["y"]], x[I["psi_b"]])
        full = np.concatenate([e, self._xi]) if self._integral else e
        u = -self._K @ full
        if self._integral and not (np.any(u > self._limits.upper) or np.any(u < self._limits.lower)):
            self._xi = self._xi + self._beat * e[[I["x"], I["y"], I["z"]]]
        return u


@pytest.mark.parametrize("fidelity", ["linear", "averaged"])
def test_a_users_duck_typed_law_runs_like_the_lqr_it_wraps(controllers, default_scenarios, fidelity):
    lqr = controllers("fruit_fly", "lqr")
    mine = MyLQR(lqr)
    assert not hasattr(mine, "plant") and not hasattr(mine, "name")
    for name in ("step_x", "gust_side"):
        sc = dataclasses.replace(default_scenarios[name], beats=80)
        theirs = simulate(lqr, sc, fidelity)
        ours = simulate(mine, sc, fidelity, plant=lqr.plant)
        assert ours.controller == "MyLQR" and ours.sample_wingbeats == theirs.sample_wingbeats == 1
        assert np.array_equal(ours.x, theirs.x, equal_nan=True)
        assert np.array_equal(ours.u, theirs.u, equal_nan=True)
        assert np.array_equal(ours.u_command, theirs.u_command, equal_nan=True)
        assert np.abs(ours.u).max() > 0 and np.abs(ours.x[:, :9]).max() > 0   # the loop did act


def test_a_duck_typed_law_without_a_plant_or_with_a_bad_sample_time_fails_clearly(plants, default_scenarios):
    p = plants("fruit_fly")
    sc = dataclasses.replace(default_scenarios["step_x"], beats=5)
    law = FixedLaw(p, np.zeros((5, len(p.inputs))))
    del law.plant
    with pytest.raises(ArgumentError, match="no plant"):
        simulate(law, sc)
    law.dt = 1.5 * p.dt
    with pytest.raises(ArgumentError, match="whole number of wingbeats"):
        simulate(law, sc, plant=p)
    law.dt = 2 * p.dt
    assert simulate(law, sc, plant=p).sample_wingbeats == 2
    law.inputs = tuple(p.inputs[:2])
    with pytest.raises(ArgumentError, match="differ from the plant") as err:
        simulate(law, sc, plant=p)
    assert str(tuple(p.inputs[:2])) in str(err.value) and str(tuple(p.inputs)) in str(err.value)
