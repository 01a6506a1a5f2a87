"""The periodic hover trim of the wingbeat-resolved model (mavctl.periodic).

The orbit is checked with :meth:`ResolvedDynamics.beat` directly (not through the
solver's residual): one beat returns the body state, the beat-mean velocity is zero,
and a 400-beat resolved hover from it stays on it — where the averaged trim's orbit climbs.
"""

import json

import casadi as ca
import numpy as np
import pytest
import scipy.linalg

from conftest import SPECIES
from mavctl import dynamics as dyn
from mavctl import floquet as fq
from mavctl import periodic as per
from mavctl.errors import TrimError
from mavctl.plant import kinematic_parameters
from mavctl.scales import state_scales
from mavctl.signals import STATE_INDEX as I

NO_WIND = np.zeros(3)
LATERAL = [I[s] for s in ("v", "p", "r", "phi_b", "psi_b", "y")]


@pytest.fixture(scope="module")
def periodic(plants):
    """``periodic(species)``: the periodic trim at the resolved fidelity's default steps, cached."""
    cache = {}

    def get(species):
        if species not in cache:
            cache[species] = per.periodic_trim(plants(species))
        return cache[species]

    return get


def beat(plant, x, params, steps=None):
    x1, xm = per.resolved_dynamics(plant, steps).beat(x, params, NO_WIND)
    return np.array(x1).ravel(), np.array(xm).ravel()


@pytest.mark.parametrize("species", SPECIES)
def test_periodic_trim_closes_the_beat_at_zero_mean_velocity(species, plants, periodic):
    plant, pt = plants(species), periodic(species)
    v = plant.vehicle
    assert pt.residual <= 1e-9
    assert pt.steps_per_beat == dyn.ResolvedDynamics.steps_per_beat
    x0 = pt.orbit_state
    x1, _ = beat(plant, x0, pt.params)
    scale = state_scales(v, plant.flap_frequency)
    assert np.max(np.abs((x1 - x0)[:8] / scale[:8])) <= 1e-9
    # the world-frame displacement over the beat: zero mean velocity
    assert np.max(np.abs(x1[9:12] - x0[9:12])) * pt.flap_frequency <= 1e-9 * v.mean_flapping_speed
    assert abs(x1[I["psi_b"]]) <= 1e-9
    # symmetric kinematics: no lateral motion at all
    assert np.max(np.abs(pt.in_beat.states[:, LATERAL])) < 1e-12
    assert pt.params[1] == pt.params[5] and pt.params[2] == pt.params[6]


@pytest.mark.parametrize("species", SPECIES)
def test_periodic_trim_is_near_the_averaged_trim(species, plants, periodic):
    """Δ trim variable a few % at most; the orbit pitches within the beat by a few degrees (hawkmoth ~5°)."""
    plant, pt = plants(species), periodic(species)
    assert pt.variable == plant.trim.trim_variable
    assert pt.averaged_value == plant.trim.value
    assert pt.delta == pytest.approx(pt.value - pt.averaged_value)
    assert 0 < abs(pt.delta) < 0.05 * pt.averaged_value
    assert pt.peak_to_peak["q"] > 0 and pt.peak_to_peak["theta_b"] < np.radians(6)
    assert pt.peak_to_peak["v"] == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("species", SPECIES)
def test_in_beat_trajectory_is_the_beat(species, plants, periodic):
    plant, pt = plants(species), periodic(species)
    traj = pt.in_beat
    assert traj.states.shape == (pt.steps_per_beat + 1, 12)
    assert traj.phases[0] == 0 and traj.phases[-1] == 1
    x1, xm = beat(plant, pt.orbit_state, pt.params)
    np.testing.assert_allclose(traj.states[-1], x1, rtol=0, atol=1e-12 * np.abs(x1).max())
    np.testing.assert_allclose(pt.mean_state, xm, rtol=0, atol=1e-15)
    swing = traj.states.max(axis=0) - traj.states.min(axis=0)
    assert pt.peak_to_peak["q"] == swing[I["q"]]


def test_averaged_trim_orbit_climbs(plants, periodic):
    """At the averaged trim kinematics the resolved orbit has a mean velocity well above 1e-6 U:
    the periodic trim is what removes it."""
    plant = plants("fruit_fly")
    d = per.resolved_dynamics(plant)
    guess = np.zeros(12)
    guess[:8] = per.beat_start_guess(d, plant.trim_params)
    orbit = per.periodic_orbit(lambda x: d.beat(x, plant.trim_params, NO_WIND)[0], guess, per.orbit_scales(plant))
    x1, _ = beat(plant, orbit, plant.trim_params)
    speed = np.max(np.abs(x1[9:12])) * plant.flap_frequency / plant.vehicle.mean_flapping_speed
    assert speed > 1e-4
    assert np.max(np.abs((x1 - orbit)[:8] / state_scales(plant.vehicle)[:8])) < 1e-9


def hover_run(plant, params, x0, K, beats=400):
    """Resolved hover with u = −K (x − x0): worst |ν − ν0|/U and worst beat-mean |velocity|/U."""
    d = per.resolved_dynamics(plant)
    U, n = plant.vehicle.mean_flapping_speed, params[0]
    x, worst_state, worst_mean = x0.copy(), 0.0, 0.0
    for _ in range(beats):
        u = -K @ (x - x0)
        x1 = np.array(d.beat(x, kinematic_parameters(params, plant.inputs, u), NO_WIND)[0]).ravel()
        worst_mean = max(worst_mean, np.max(np.abs(x1[9:12] - x[9:12])) * n / U)
        worst_state = max(worst_state, np.max(np.abs(x1[:3] - x0[:3])) / U)
        x = x1
    return worst_state, worst_mean


#: the gain of the 400-beat runs leaves out the split-cycle input and the heading it steers: the
#: resolved map jumps when σ leaves 0.5 by even 1e-15 (the reversal sits on an RK4 node), so a
#: command at round-off level would kick the hover by up to 3e-5 U (hawkmoth; report to dynamics)
HOLD_INPUTS = ("stroke_amplitude", "stroke_amplitude_differential", "stroke_offset")
HOLD_STATES = [i for i in range(12) if i != I["psi_b"]]


def hover_gain(plant, periodic_trim):
    """A discrete LQR gain (Bryson weights) on the once-per-beat Floquet plant, inputs
    :data:`HOLD_INPUTS`, heading left free; as a (4, 12) gain on the plant's inputs."""
    Phi, Gamma, _dt = fq.floquet_plant(plant, HOLD_INPUTS, periodic=periodic_trim)
    Phi, Gamma = Phi[np.ix_(HOLD_STATES, HOLD_STATES)], Gamma[HOLD_STATES]
    Q = np.diag(1.0 / state_scales(plant.vehicle, plant.flap_frequency)[HOLD_STATES] ** 2)
    cols = [plant.inputs.index(u) for u in HOLD_INPUTS]
    R = np.diag(1.0 / (plant.limits.upper - plant.limits.lower)[cols] ** 2)
    X = scipy.linalg.solve_discrete_are(Phi, Gamma, Q, R)
    K = np.linalg.solve(R + Gamma.T @ X @ Gamma, Gamma.T @ X @ Phi)
    assert np.max(np.abs(np.linalg.eigvals(Phi - Gamma @ K))) < 1
    full = np.zeros((len(plant.inputs), 12))
    full[np.ix_(cols, HOLD_STATES)] = K
    return full


@pytest.mark.parametrize("species", SPECIES)
def test_resolved_hover_from_the_orbit_stays_on_hover_for_400_beats(species, plants, periodic):
    """The orbit is open-loop unstable (modes 2 and 5 grow by up to e^55 in 400 beats), so the
    400-beat run holds it with a gain designed on the Floquet plant; started from the orbit it
    stays within 1e-6 U (the gain has nothing to correct).  The same gain from the averaged
    trim's orbit must correct its climb and leaves it percent-level offsets."""
    plant, pt = plants(species), periodic(species)
    K = hover_gain(plant, pt)
    worst_state, worst_mean = hover_run(plant, pt.params, pt.orbit_state, K)
    assert worst_state <= 1e-6 and worst_mean <= 1e-6
    if species == "fruit_fly":
        d = per.resolved_dynamics(plant)
        guess = np.zeros(12)
        guess[:8] = per.beat_start_guess(d, plant.trim_params)
        old = per.periodic_orbit(lambda x: d.beat(x, plant.trim_params, NO_WIND)[0], guess,
                                 per.orbit_scales(plant))
        assert max(hover_run(plant, plant.trim_params, old, K)) > 1e-3


def test_open_loop_from_the_orbit_stays_put_until_the_unstable_modes_grow(plants, periodic):
    """Without feedback, 100 beats from the orbit (fruit fly: growth e^6) stay within 1e-6 U."""
    plant, pt = plants("fruit_fly"), periodic("fruit_fly")
    assert max(hover_run(plant, pt.params, pt.orbit_state, np.zeros((len(plant.inputs), 12)), 100)) <= 1e-6


def test_to_dict_is_json(periodic):
    d = periodic("hawkmoth").to_dict()
    json.dumps(d)
    assert set(d) >= {"variable", "value", "averaged_value", "delta", "residual", "peak_to_peak", "orbit_state"}
    assert d["residual"] <= 1e-9


def test_periodic_orbit_reports_failure():
    """A map without a fixed point (x -> x + 1) raises TrimError instead of returning junk."""
    with pytest.raises(TrimError, match="did not converge"):
        per.periodic_orbit(lambda x: x + ca.DM.ones(2), np.zeros(2), np.ones(2), max_iterations=3)


# -- the resolved fidelity of verify starts from the periodic orbit ----------------------------

@pytest.mark.slow
@pytest.mark.parametrize("species", SPECIES)
@pytest.mark.parametrize("spec", ["lqr", "pole_placement", "mpc"])
def test_unperturbed_resolved_hover_under_the_bundled_controllers_stays_on_hover(species, spec, plants):
    """``simulate(..., "resolved")`` (the resolved fidelity of verify) starts on the periodic
    trim's orbit and measures against it: 400 undisturbed beats under each bundled
    controller stay within 1e-6 U (beat-start and beat-mean velocities)."""
    from mavctl.closed_loop import simulate
    from mavctl.controllers import design_for
    from mavctl.scenarios import Scenario
    from mavctl.simulators import stepper

    plant = plants(species)
    controller = design_for(species, spec, plant=plant)
    run = simulate(controller, Scenario(name="hover", beats=400), "resolved", plant=plant)
    U = plant.vehicle.mean_flapping_speed
    assert not run.diverged
    assert np.abs(run.x[:, :3]).max() <= 1e-6 * U
    assert np.abs(run.x_mean[:, :3]).max() <= 1e-6 * U
    # the reference is the periodic trim, not the averaged trim's kinematics
    trim = stepper(plant, "resolved").trim
    assert trim.residual <= per.RESIDUAL_TOLERANCE
    assert not np.array_equal(trim.params, plant.trim_params)
