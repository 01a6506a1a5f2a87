"""Closed-loop verification: simulation, scenarios, metrics, margins, Monte Carlo, `mavctl verify`.

The assertions are the issue's acceptance points and physical or mathematical facts: the
default controllers pass the default step and gust scenarios and the open-loop vehicle
fails them; the linear fidelity is the exact zero-order hold of (A, B); wind acts only
through the airspeed; the averaged nonlinear model agrees with the blade-element
linearisation to first order; the periodic orbit is a fixed point of the resolved beat
map; the turbulence has its stated intensity and correlation; margins are boundaries of
closed-loop stability; Monte Carlo results do not depend on the workers.  Metrics are
checked on hand-made runs whose answers are known.  Nothing is compared with stored
output.  Each vehicle is built once per module (~2 s each).
"""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys

import numpy as np
import pytest
import scipy.linalg

from mavctl import closed_loop as cl
from mavctl import dynamics as dyn
from mavctl.closed_loop import Run, SimulationOptions, open_loop, simulate
from mavctl.controllers import design
from mavctl.errors import SpecFileError
from mavctl.metrics import compute_metrics, verdict
from mavctl.plant import build_plant
from mavctl.robustness import loop_margins, monte_carlo
from mavctl.scenarios import Criteria, Scaled, Scenario, dryden_turbulence, load_scenarios
from mavctl.signals import STATES
from mavctl.vehicle import load_vehicle
from mavctl.verify import verify

from conftest import ROOT, SPECIES

I = {s: k for k, s in enumerate(STATES)}
STEPS_AND_GUSTS = ("step_x", "step_y", "step_z", "step_heading", "gust_head_on", "gust_side", "gust_vertical")
MODES_AND_GUSTS = ("mode2_pitch_oscillation", "mode5_roll_oscillation", "gust_head_on", "gust_side", "gust_vertical")
POSITION = [I["x"], I["y"], I["z"]]


# -- fixtures and helpers ------------------------------------------------------------------

@pytest.fixture(scope="module")
def plants():
    """``plants(species, method="analytical")``: one strip model and trim per species."""
    cache = {}

    def get(species, method="analytical"):
        if species not in cache:
            a = build_plant(species)
            cache[species] = {"analytical": a}
        if method not in cache[species]:
            a = cache[species]["analytical"]
            cache[species][method] = build_plant(a.vehicle, method=method, model=a.model, trim=a.trim)
        return cache[species][method]

    return get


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
        self.sample_time = plant.dt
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
    return cl.noise_scales(plant)


def design_plant(plant, discrete, integral):
    """(A, B) of the design model built here (ZOH by one expm; integrators by hand)."""
    A, B = plant.A, plant.B
    n, m = B.shape
    dt = plant.dt
    if discrete:
        M = scipy.linalg.expm(np.block([[A, B], [np.zeros((m, n + m))]]) * dt)
        A, B = M[:n, :n], M[:n, n:]
    if integral:
        C = np.zeros((3, n))
        C[[0, 1, 2], POSITION] = 1.0
        lower = [dt * C, np.eye(3)] if discrete else [C, np.zeros((3, 3))]
        A = np.block([[A, np.zeros((n, 3))], lower])
        B = np.vstack([B, np.zeros((3, m))])
    return A, B


def assert_saturation_respected(run, plant):
    """Applied inputs inside the range, and no change larger than the rate limit per beat."""
    u = run.u[np.isfinite(run.u).all(axis=1)]
    lim = plant.limits
    tol = 1e-12 * np.maximum(np.abs(lim.lower), np.abs(lim.upper))
    assert np.all(u <= lim.upper + tol) and np.all(u >= lim.lower - tol)
    steps = np.diff(np.vstack([np.zeros(len(plant.inputs)), u]), axis=0)  # from trim (0) at beat 0
    assert np.all(np.abs(steps) <= lim.per_beat(plant.dt) * (1 + 1e-9))


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "mavctl", *args], capture_output=True, text=True, cwd=ROOT)


# -- the default controllers pass, the open loop fails -----------------------------------------

def _pass_cases():
    for species in SPECIES:
        for spec, fidelities in (("lqr", ("linear", "averaged", "resolved")),
                                 ("pole_placement", ("linear", "averaged")),
                                 ("mpc", ("linear", "averaged")), ("nmpc", ("linear", "averaged"))):
            for fidelity in fidelities:
                marks = [pytest.mark.slow] if fidelity != "linear" else []
                yield pytest.param(species, spec, fidelity, marks=marks, id=f"{species}-{spec}-{fidelity}")


@pytest.mark.parametrize("species, spec, fidelity", list(_pass_cases()))
def test_default_controllers_pass_steps_and_gusts(controllers, default_scenarios, species, spec, fidelity):
    c = controllers(species, spec)
    result = verify(c, [default_scenarios[n] for n in STEPS_AND_GUSTS], [fidelity], margins=False)
    assert [r.scenario for r in result.runs] == list(STEPS_AND_GUSTS)
    failures = {r.scenario: r.failures for r in result.runs if not r.passed}
    assert result.passed and not failures, failures
    for r in result.runs:
        assert not r.metrics.diverged and r.metrics.settling_beats is not None
        assert_saturation_respected(r.run, c.plant)


@pytest.mark.parametrize("fidelity", ["linear", pytest.param("averaged", marks=pytest.mark.slow)])
@pytest.mark.parametrize("species", SPECIES)
def test_open_loop_fails_mode_and_gust_scenarios(plants, default_scenarios, species, fidelity):
    p = plants(species)
    ol = open_loop(p)
    assert np.all(ol.K == 0)
    assert np.abs(ol.closed_loop_eigenvalues).max() > 1   # unstable modes (2 and 5)
    result = verify(ol, [default_scenarios[n] for n in MODES_AND_GUSTS], [fidelity], margins=False)
    for r in result.runs:
        assert not r.passed, f"{r.scenario} passed open loop"
        u = r.run.u[np.isfinite(r.run.u).all(axis=1)]
        assert len(u) and np.all(u == 0)
    for r in result.runs[:2]:  # an initial 5° along an unstable mode grows
        assert r.metrics.diverged or r.metrics.peak_attitude > math.radians(10)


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
    sc = Scenario(name="mode2", kind="mode", beats=beats, mode=2, amplitude=Scaled(math.radians(2)))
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
    sc = Scenario(name="mode5", kind="mode", beats=beats, mode=5, amplitude=Scaled(math.radians(3)))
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
    moving = simulate(ol, Scenario(name="moving", kind="initial", beats=beats, state=state,
                                   amplitude=Scaled(V)), fidelity)
    windy = simulate(ol, Scenario(name="windy", kind="wind_step", beats=beats, speed=Scaled(V),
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
def test_averaged_model_linearises_to_the_blade_element_plant(plants, state):
    """Over 5 beats from a small perturbation, averaged − linear(blade-element A) is second
    order: halving the perturbation quarters it."""
    p = plants("fruit_fly")
    pb = plants("fruit_fly", "blade-element")
    ol = open_loop(p)
    sc = scales(p)
    beats = 5
    rest = simulate(ol, Scenario(name="rest", kind="initial", beats=beats, state=state, amplitude=Scaled(0.0)),
                    "averaged").x                 # the trim's own (tiny) drift under this quadrature
    mismatch, response = [], []
    for eps in (0.5, 0.25):                       # × the state's scale (0.05 U, 0.025 rad/beat, 5°)
        sc_run = Scenario(name="kick", kind="initial", beats=beats, state=state,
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
    orbit = cl.periodic_orbit(beat, params)
    sc = scales(p)
    image = np.array(beat(orbit, params, np.zeros(3))[0]).ravel()
    assert np.abs((image[:8] - orbit[:8]) / sc[:8]).max() < 1e-10
    assert np.all(orbit[8:] == 0)
    # the hover is an orbit, not a point: the all-zero state is not mapped onto itself
    zero_image = np.array(beat(np.zeros(12), params, np.zeros(3))[0]).ravel()
    assert np.abs(zero_image[:8] / sc[:8]).max() > 1e-3
    assert np.abs(orbit[:8] / sc[:8]).max() > 0.1          # e.g. the pitch-rate swing


# -- scenarios ----------------------------------------------------------------------------------

def _autocorrelation(x, lag):
    x = x - x.mean()
    return float(np.mean(x[:-lag] * x[lag:]) / np.var(x))


@pytest.mark.slow
def test_dryden_turbulence_intensity_and_correlation():
    sigma, tau = 0.3, 20.0
    series = dryden_turbulence(200_000, sigma, tau, seed=11)
    assert series.shape == (200_000, 3)
    assert np.allclose(series.std(axis=0), sigma, rtol=0.03)
    assert np.all(np.abs(series.mean(axis=0)) < 0.05 * sigma)
    along, cross1, cross2 = series.T
    # along-wind 1/(1 + τs): R(t) = σ² e^{−t/τ}
    assert _autocorrelation(along, int(tau)) == pytest.approx(math.exp(-1), abs=0.03)
    assert _autocorrelation(along, int(2 * tau)) == pytest.approx(math.exp(-2), abs=0.03)
    # cross-wind (1 + √3 τs)/(1 + τs)²: R(t) = σ² (1 − t/2τ) e^{−t/τ}
    for c in (cross1, cross2):
        assert _autocorrelation(c, int(tau)) == pytest.approx(0.5 * math.exp(-1), abs=0.03)
        assert _autocorrelation(c, int(2 * tau)) == pytest.approx(0.0, abs=0.03)
    # the three components are independent
    assert abs(np.corrcoef(series.T)[np.triu_indices(3, 1)]).max() < 0.03
    short = dryden_turbulence(1000, sigma, tau, seed=11)
    assert np.array_equal(short, dryden_turbulence(1000, sigma, tau, seed=11))
    assert not np.allclose(short, dryden_turbulence(1000, sigma, tau, seed=12))


def test_turbulence_scenario_maps_the_series_onto_the_direction():
    v = load_vehicle("fruit_fly")
    U = v.mean_flapping_speed
    sc = Scenario(name="t", kind="turbulence", beats=300, speed=Scaled(0.02, "U"), direction=(0.0, 3.0, 4.0),
                  correlation_beats=15.0, start_beat=40, seed=4)
    wind = sc.wind(v)
    series = dryden_turbulence(300, 0.02 * U, 15.0, 4)
    d = np.array([0.0, 0.6, 0.8])
    assert np.all(wind[:40] == 0)
    tol = 1e-12 * 0.02 * U
    assert np.allclose(wind[40:] @ d, series[40:, 0], rtol=0, atol=tol)
    assert np.allclose(np.linalg.norm(wind[40:] - np.outer(wind[40:] @ d, d), axis=1),
                       np.linalg.norm(series[40:, 1:], axis=1), rtol=0, atol=tol)


def test_gust_is_one_minus_cosine():
    v = load_vehicle("hawkmoth")
    U = v.mean_flapping_speed
    sc = Scenario(name="g", kind="gust", beats=60, speed=Scaled(0.1, "U"), direction=(0.0, 3.0, 4.0),
                  duration_beats=20.0, start_beat=10)
    wind = sc.wind(v)
    k = np.arange(60)
    t = (k - 10) / 20
    shape = np.where((k >= 10) & (k <= 30), 0.5 * (1 - np.cos(2 * np.pi * t)), 0.0)
    assert np.allclose(wind, np.outer(0.1 * U * shape, [0.0, 0.6, 0.8]), rtol=1e-12, atol=0)
    assert np.linalg.norm(wind[20]) == pytest.approx(0.1 * U, rel=1e-12)        # the peak, mid-gust
    assert np.all(np.linalg.norm(wind, axis=1) <= 0.1 * U * (1 + 1e-12))
    assert np.all(wind[:11] == 0) and np.all(wind[30:] == 0)


def test_speeds_in_U_and_lengths_in_R_scale_with_the_vehicle(tmp_path):
    path = tmp_path / "scaled.toml"
    path.write_text("""
[[scenario]]
name = "gust"
kind = "gust"
speed = { value = 0.1, unit = "U" }
direction = [-1, 0, 0]
beats = 80

[[scenario]]
name = "gust_si"
kind = "gust"
speed = { value = 0.2, unit = "m/s" }
beats = 80

[[scenario]]
name = "climb"
kind = "position_step"
axis = "z"
distance = { value = 2, unit = "R" }
beats = 80
""")
    gust, gust_si, climb = load_scenarios(path)
    fly, moth = load_vehicle("fruit_fly"), load_vehicle("hawkmoth")
    assert fly.mean_flapping_speed != pytest.approx(moth.mean_flapping_speed, rel=0.1)
    wf, wm = gust.wind(fly), gust.wind(moth)
    assert np.allclose(wf / fly.mean_flapping_speed, wm / moth.mean_flapping_speed, rtol=1e-12, atol=0)
    assert np.abs(wf).max() == pytest.approx(0.1 * fly.mean_flapping_speed, rel=1e-12)
    assert np.array_equal(gust_si.wind(fly), gust_si.wind(moth))
    assert np.abs(gust_si.wind(fly)).max() == pytest.approx(0.2, rel=1e-12)
    rf, rm = climb.reference(fly, 79), climb.reference(moth, 79)
    assert rf[I["z"]] == pytest.approx(2 * fly.wing_length, rel=1e-12)
    assert rm[I["z"]] == pytest.approx(2 * moth.wing_length, rel=1e-12)


GUST = '[[scenario]]\nname = "g"\nkind = "gust"\nspeed = { value = 0.1, unit = "U" }\nbeats = 100\n'
BAD_SCENARIOS = {
    "unknown_key": (GUST + 'colour = "red"\n', ["scenario[0].colour", "unknown key"]),
    "unknown_top_level_key": ('colour = "red"\n' + GUST, ["colour"]),
    "unknown_kind": (GUST.replace('"gust"', '"storm"'), ["kind", "'storm'", "gust", "turbulence"]),
    "missing_speed": ('[[scenario]]\nname = "g"\nkind = "gust"\nbeats = 100\n', ["'g'.speed", "missing", "gust"]),
    "missing_mode": ('[[scenario]]\nname = "m"\nkind = "mode"\namplitude = { value = 5, unit = "deg" }\nbeats = 100\n',
                     ["'m'.mode", "missing"]),
    "missing_distance": ('[[scenario]]\nname = "p"\nkind = "position_step"\naxis = "x"\nbeats = 100\n',
                         ["'p'.distance", "missing"]),
    "bad_unit": (GUST.replace('unit = "U"', 'unit = "furlong"'), ["'g'.speed", "'furlong'", "U", "m/s"]),
    "length_unit_for_speed": (GUST.replace('unit = "U"', 'unit = "R"'), ["'g'.speed", "'R'"]),
    "bad_direction": (GUST + "direction = [0, 0, 0]\n", ["'g'.direction", "three"]),
    "short_direction": (GUST + "direction = [1, 0]\n", ["'g'.direction"]),
    "start_after_end": (GUST + "start_beat = 150\n", ["'g'.start_beat", "150", "100"]),
    "duplicate_name": (GUST + GUST, ["'g'", "twice"]),
    "bad_criterion": (GUST + "[scenario.criteria]\nsettle_wingbeats = -1\n", ["criteria.settle_wingbeats", "> 0"]),
}


STEP = ('[[scenario]]\nname = "late"\nkind = "position_step"\naxis = "x"\ndistance = { value = 1, unit = "R" }\n'
        'start_beat = 500\nbeats = 300\n')
BAD_SCENARIOS["step_start_after_end"] = (STEP, ["'late'.start_beat", "500", "300"])

@pytest.mark.parametrize("case", list(BAD_SCENARIOS))
def test_bad_scenario_file(tmp_path, case):
    text, needles = BAD_SCENARIOS[case]
    path = tmp_path / f"{case}.toml"
    path.write_text(text)
    with pytest.raises(SpecFileError) as err:
        load_scenarios(path)
    msg = str(err.value)
    assert msg.startswith(str(path))
    for needle in needles:
        assert needle in msg, f"{needle!r} not in {msg!r}"


# -- metrics and verdicts on hand-made runs -----------------------------------------------------------

BEATS, ONSET = 100, 5


def hand_made_run(plant, criteria=Criteria(), *, settle_at=25, overshoot=0.3, theta_deg=0.5,
                  saturated_beats=7, command_ratio=0.5, diverge_at=None):
    """A 1-R step in x at beat 5: x̄ = 0 until beat 15, (1 + overshoot)·R until ``settle_at``,
    then R; pitch ``theta_deg`` at beat 30; input 0 = ``command_ratio`` × its limit at beat 40."""
    v = plant.vehicle
    R = v.wing_length
    sc = Scenario(name="hand_made", kind="position_step", beats=BEATS, axis="x", distance=Scaled(1.0, "R"),
                  start_beat=ONSET, criteria=criteria)
    ref = np.array([sc.reference(v, k) for k in range(BEATS + 1)])
    xm = np.zeros((BEATS, 12))
    xm[15:settle_at, I["x"]] = (1 + overshoot) * R
    xm[settle_at:, I["x"]] = R
    xm[30, I["theta_b"]] = math.radians(theta_deg)
    x = np.vstack([np.zeros(12), xm])              # beat-start states, one beat behind the means
    m = len(plant.inputs)
    u = np.zeros((BEATS, m))
    limit = np.maximum(np.abs(plant.limits.lower), np.abs(plant.limits.upper))
    u[40, 0] = command_ratio * limit[0]
    sat = np.zeros(BEATS, dtype=bool)
    sat[50:50 + saturated_beats] = True
    diverged = diverge_at is not None
    if diverged:
        x[diverge_at + 1:] = np.nan
        xm[diverge_at:] = np.nan
        u[diverge_at:] = np.nan
    return Run(scenario=sc, fidelity="linear", controller="hand", t=np.arange(BEATS + 1) * plant.dt, x=x,
               x_mean=xm, u_command=u.copy(), u=u, saturated=sat, reference=ref, wind=np.zeros((BEATS, 3)),
               diverged=diverged, inputs=tuple(plant.inputs))


def test_metrics_of_a_hand_made_step(plants):
    p = plants("fruit_fly")
    run = hand_made_run(p)
    m = compute_metrics(run, p)
    assert m.settling_beats == 25 - ONSET                  # counted from the onset
    assert m.settling_time == pytest.approx((25 - ONSET) * p.dt, rel=1e-12)
    assert m.overshoot == pytest.approx(0.3, rel=1e-12)
    assert m.saturation_fraction == pytest.approx(7 / BEATS, rel=1e-12)
    assert m.peak_attitude == pytest.approx(math.radians(0.5), rel=1e-12)
    assert m.peak_input == pytest.approx(0.5, rel=1e-12) and m.peak_command == pytest.approx(0.5, rel=1e-12)
    assert m.peak_position_deviation == pytest.approx(p.vehicle.wing_length, rel=1e-12)
    assert m.final_position_error == pytest.approx(0.0, abs=1e-15) and m.final_error == pytest.approx(0.0, abs=1e-12)
    assert not m.diverged
    assert verdict(m, run).passed


def test_metrics_settling_and_overshoot_variants(plants):
    p = plants("fruit_fly")
    no_overshoot = compute_metrics(hand_made_run(p, overshoot=0.0, settle_at=40), p)
    assert no_overshoot.overshoot == 0.0
    assert no_overshoot.settling_beats == 15 - ONSET      # within tolerance from beat 15 on
    small = compute_metrics(hand_made_run(p, overshoot=0.05, settle_at=40), p)
    assert small.overshoot == pytest.approx(0.05, rel=1e-9) and small.settling_beats == 15 - ONSET
    never = hand_made_run(p, settle_at=BEATS)              # still 30% over at the end
    m = compute_metrics(never, p)
    assert m.settling_beats is None and m.settling_time is None
    v = verdict(m, never)
    assert not v.passed and any("did not settle" in f for f in v.failures)


VERDICT_CASES = {
    "attitude": (dict(theta_deg=35.0), {}, "peak attitude"),
    "settling": (dict(), dict(settle_wingbeats=10.0), "settled after 20 wingbeats"),
    "saturation": (dict(saturated_beats=30), {}, "saturated"),
    "input_excess": (dict(command_ratio=1.5), dict(input_excess=0.2), "commanded input"),
    "diverged": (dict(diverge_at=60), {}, "diverged"),
}


@pytest.mark.parametrize("case", list(VERDICT_CASES))
def test_verdict_fails_each_criterion(plants, case):
    p = plants("fruit_fly")
    run_args, criteria, needle = VERDICT_CASES[case]
    base = hand_made_run(p)
    assert verdict(compute_metrics(base, p), base).passed
    if criteria:   # the run alone passes the default criteria: the tightened one decides
        alone = hand_made_run(p, **run_args)
        assert verdict(compute_metrics(alone, p), alone).passed
    run = hand_made_run(p, Criteria(**criteria), **run_args)
    v = verdict(compute_metrics(run, p), run)
    assert not v.passed
    assert needle in v.failures[0], v.failures
    if case != "diverged":
        assert len(v.failures) == 1, v.failures


def test_criteria_defaults_and_overrides_from_a_file(tmp_path, plants):
    path = tmp_path / "criteria.toml"
    path.write_text("""
[criteria]
settle_wingbeats = 150
max_saturation_fraction = 0.5

[[scenario]]
name = "lenient"
kind = "position_step"
axis = "x"
distance = { value = 1, unit = "R" }
start_beat = 5
beats = 100

[[scenario]]
name = "strict"
kind = "position_step"
axis = "x"
distance = { value = 1, unit = "R" }
start_beat = 5
beats = 100
[scenario.criteria]
settle_wingbeats = 10
attitude_limit = { value = 0.25, unit = "deg" }

[[scenario]]
name = "turb"
kind = "turbulence"
speed = { value = 0.01, unit = "U" }
beats = 100
""")
    lenient, strict, turb = load_scenarios(path)
    assert lenient.criteria.settle_wingbeats == 150 and lenient.criteria.max_saturation_fraction == 0.5
    assert lenient.criteria.attitude_limit == pytest.approx(math.radians(30))
    assert strict.criteria.settle_wingbeats == 10 and strict.criteria.max_saturation_fraction == 0.5
    assert strict.criteria.attitude_limit == pytest.approx(math.radians(0.25))
    assert turb.criteria.settle_wingbeats is None        # turbulence needs no settling unless asked
    p = plants("fruit_fly")
    for scenario, passes in ((lenient, True), (strict, False)):
        run = dataclasses.replace(hand_made_run(p), scenario=scenario)
        v = verdict(compute_metrics(run, p), run)
        assert v.passed is passes
        if not passes:
            assert any("settled after" in f for f in v.failures) and any("attitude" in f for f in v.failures)


# -- margins --------------------------------------------------------------------------------------

def _spectral_radius(A, B, K, factors):
    return float(np.abs(np.linalg.eigvals(A - (B * np.asarray(factors)) @ K)).max())


@pytest.fixture(scope="module")
def margins(controllers):
    cache = {}

    def get(species, spec):
        if (species, spec) not in cache:
            cache[(species, spec)] = loop_margins(controllers(species, spec))
        return cache[(species, spec)]

    return get


MARGIN_CASES = [("hawkmoth", "lqr"), ("hawkmoth", "pole_placement"), ("fruit_fly", "lqr"),
                ("bumblebee", "pole_placement")]


@pytest.mark.parametrize("species, spec", MARGIN_CASES)
def test_loop_at_a_time_margins_are_stability_boundaries(controllers, margins, species, spec):
    c = controllers(species, spec)
    m = margins(species, spec)
    A, B = design_plant(c.plant, True, c.integral)
    K = c.K
    m_in = len(c.inputs)
    assert set(m.loops) == set(c.inputs)
    assert _spectral_radius(A, B, K, np.ones(m_in)) < 1

    def rho(j, f):
        d = np.ones(m_in, dtype=complex)
        d[j] = f
        return _spectral_radius(A, B, K, d)

    for j, name in enumerate(c.inputs):
        loop = m.loops[name]
        gm, gr, pm = loop["gain_margin"], loop["gain_reduction_margin"], loop["phase_margin_deg"]
        assert gm > 1 and 0 <= gr < 1 and pm > 0
        if math.isfinite(gm):
            assert rho(j, 0.99 * gm) < 1 < rho(j, 1.01 * gm), name
        if gr > 0:
            assert rho(j, 1.01 * gr) < 1 < rho(j, 0.99 * gr), name
        else:
            assert rho(j, 1e-6) < 1                  # the loop may be opened altogether
        if math.isfinite(pm):
            for sign in (1, -1):
                assert rho(j, np.exp(1j * sign * math.radians(0.99 * pm))) < 1, name
            assert max(rho(j, np.exp(1j * sign * math.radians(1.01 * pm))) for sign in (1, -1)) > 1, name


def _disk_interval(alpha):
    return (1 - alpha / 2) / (1 + alpha / 2), (1 + alpha / 2) / (1 - alpha / 2)


@pytest.mark.parametrize("species, spec", MARGIN_CASES)
def test_disk_margin_is_conservative(controllers, margins, species, spec):
    """The (balanced) disk margin α guarantees every loop — one at a time or all at once —
    any gain in [(1 − α/2)/(1 + α/2), (1 + α/2)/(1 − α/2)] and any phase within ±2·atan(α/2)."""
    c = controllers(species, spec)
    m = margins(species, spec)
    alpha = m.disk_margin
    assert 0 < alpha < 2
    lo, hi = _disk_interval(alpha)
    phase = math.degrees(2 * math.atan(alpha / 2))
    assert m.disk_phase_margin == pytest.approx(phase, rel=1e-9)
    # the margin is the minimum over a (refined) frequency grid: allow its resolution
    slack = 1e-4
    for name, loop in m.loops.items():
        assert loop["gain_margin"] >= hi * (1 - slack), name
        assert loop["gain_reduction_margin"] <= lo * (1 + slack), name
        assert loop["phase_margin_deg"] >= phase * (1 - slack), name
    A, B = design_plant(c.plant, True, c.integral)
    m_in = len(c.inputs)
    for f in (0.98 * hi, 1.02 * lo, np.exp(0.98j * math.radians(phase)), np.exp(-0.98j * math.radians(phase))):
        assert _spectral_radius(A, B, c.K, np.full(m_in, f)) < 1, f


def test_disk_gain_margin_is_the_factor(margins):
    m = margins("hawkmoth", "lqr")
    assert m.disk_gain_margin == pytest.approx(_disk_interval(m.disk_margin)[1], rel=1e-9)


# -- Monte Carlo ------------------------------------------------------------------------------------

@pytest.mark.parametrize("spec", ["lqr", "pole_placement"])
def test_monte_carlo_without_spread_is_the_nominal_loop(controllers, plants, spec):
    c = controllers("hawkmoth", spec)
    nominal = float(np.abs(c.closed_loop_eigenvalues).max())
    r = monte_carlo(c, samples=10, spread=0.0, workers=1)
    assert r.fraction_stable == 1.0 and r.measure == "spectral radius"
    assert r.worst == pytest.approx(nominal, rel=1e-9)
    assert np.allclose(r.values, nominal, rtol=1e-9, atol=0)
    # on the blade-element plant (what `verify` perturbs): the nominal gain on that plant
    pb = plants("hawkmoth", "blade-element")
    A, B = design_plant(pb, True, c.integral)
    truth = monte_carlo(c, pb, samples=5, spread=0.0, workers=1)
    assert truth.worst == pytest.approx(_spectral_radius(A, B, c.K, np.ones(len(c.inputs))), rel=1e-9)


def test_monte_carlo_does_not_depend_on_the_workers(controllers):
    c = controllers("fruit_fly")
    kwargs = dict(samples=120, spread=0.4, seed=7, batch_size=20)
    serial = monte_carlo(c, workers=1, **kwargs)
    pooled = monte_carlo(c, workers=2, **kwargs)
    assert np.array_equal(serial.values, pooled.values)
    assert serial.fraction_stable == pooled.fraction_stable and serial.worst == pooled.worst
    assert serial.worst_factors == pooled.worst_factors
    other = monte_carlo(c, workers=1, **{**kwargs, "seed": 8})
    assert not np.array_equal(other.values, serial.values)


def test_monte_carlo_large_spread(controllers):
    c = controllers("hawkmoth")
    s = 0.9
    r = monte_carlo(c, samples=200, spread=s, seed=3, workers=1)
    assert 0.0 <= r.fraction_stable <= 1.0
    assert r.fraction_stable == pytest.approx(np.mean(r.values < 1.0), abs=1e-12)
    assert r.fraction_stable < 1.0                    # ±90 % on every parameter breaks some samples
    assert r.worst == r.values.max() and r.worst > 1.0
    f = r.worst_factors
    assert set(f) >= {"mass", "inertia", "stability_derivatives", "control_derivatives_max_deviation"}
    assert 1 - s <= f["mass"] <= 1 + s
    assert len(f["inertia"]) == 4 and all(1 - s <= x <= 1 + s for x in f["inertia"])
    assert len(f["stability_derivatives"]) == 8       # the closed forms' eight nonzero derivatives
    assert all(1 - s <= x <= 1 + s for x in f["stability_derivatives"])
    assert 0 <= f["control_derivatives_max_deviation"] <= s


# -- mavctl verify ------------------------------------------------------------------------------------

def test_verify_cli_json(default_scenarios):
    proc = run_cli("verify", "hawkmoth", "lqr", "--fidelity", "linear", "--no-margins", "--json")
    assert proc.returncode == 0, proc.stderr
    data = json.loads(proc.stdout)
    assert data["passed"] is True and data["margins"] is None
    assert [r["scenario"] for r in data["runs"]] == list(default_scenarios)
    for r in data["runs"]:
        assert {"scenario", "fidelity", "passed", "metrics"} <= set(r)
        assert r["fidelity"] == "linear" and r["passed"] is True
        assert r["metrics"]["diverged"] is False and r["metrics"]["peak_attitude"] < math.radians(30)


def test_verify_cli_runs_a_users_scenario_file(tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text("""
[[scenario]]
name = "my_gust"
kind = "gust"
speed = { value = 0.05, unit = "U" }
direction = [0, 0, -1]
beats = 200

[[scenario]]
name = "impatient_step"
kind = "position_step"
axis = "y"
distance = { value = 0.5, unit = "R" }
beats = 200
[scenario.criteria]
settle_wingbeats = 1
""")
    proc = run_cli("verify", "hawkmoth", "lqr", "--fidelity", "linear", "--no-margins", "--json",
                   "--scenarios", str(path))
    assert proc.returncode == 1, proc.stderr
    data = json.loads(proc.stdout)
    runs = {r["scenario"]: r for r in data["runs"]}
    assert list(runs) == ["my_gust", "impatient_step"]
    assert runs["my_gust"]["passed"] is True
    assert runs["impatient_step"]["passed"] is False
    assert any("settled after" in f for f in runs["impatient_step"]["failures"])
    assert data["passed"] is False


@pytest.mark.parametrize("case", ["fidelity", "scenario_file", "missing_file"])
def test_verify_cli_bad_input(tmp_path, case):
    args = ["verify", "hawkmoth", "lqr", "--no-margins", "--json"]
    path = tmp_path / "bad.toml"
    if case == "fidelity":
        args += ["--fidelity", "linear,exact"]
        needle = "exact"
    elif case == "scenario_file":
        path.write_text(GUST.replace('"gust"', '"storm"'))
        args += ["--scenarios", str(path)]
        needle = "storm"
    else:
        args += ["--scenarios", str(path)]
        needle = str(path)
    proc = run_cli(*args)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert needle in lines[0]
    assert proc.stdout == ""


@pytest.mark.slow
def test_monte_carlo_on_a_dask_cluster_equals_the_local_run(controllers):
    """The campaign leaves the machine through a Dask scheduler and comes back identical."""
    distributed = pytest.importorskip("distributed")
    c = controllers("bumblebee", "lqr")
    local = monte_carlo(c, samples=40, spread=0.2, seed=3, workers=1, batch_size=10)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                  silence_logs=40) as cluster:
        remote = monte_carlo(c, samples=40, spread=0.2, seed=3, scheduler=cluster.scheduler_address, batch_size=10)
    np.testing.assert_array_equal(remote.values, local.values)
    assert remote.fraction_stable == local.fraction_stable and remote.worst == local.worst
