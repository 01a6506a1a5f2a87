"""The nonlinear 6-DOF models: (a) cycle-averaged and (b) wingbeat-resolved.

Rigid-body mechanics (gravity, conservation of angular momentum, Euler-angle rates), wind
acting only through the airspeed, the hover trim as an equilibrium of (a) and a periodic
orbit of (b), the beat-average of (b) being (a), the linearization of (a) being the
eq. (27) hover matrix, and convergence in strips, time steps and phase quadrature.
Resolutions are always passed explicitly.
"""

import math

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from mavctl import blade_element as be
from mavctl import dynamics as dyn
from mavctl import kinematics as kin
from mavctl import linear
from mavctl import trim as tr
from mavctl.scales import state_scales
from mavctl.signals import STATE_INDEX as I
from mavctl.simulators import ORBIT_STATES, periodic_orbit
from mavctl.vehicle import load_vehicle

NO_WIND = np.zeros(3)
AVERAGED_STEPS = 4      # RK4 steps per beat of model (a)
RESOLVED_STEPS = 40     # RK4 steps per beat of model (b)
DYNAMIC = list(range(ORBIT_STATES))  # u v w p q r phi_b theta_b: the states the vector field depends on


class Fly:
    """The fruit fly, its default strip model, hover trim and both dynamics models."""

    def __init__(self):
        self.vehicle = v = load_vehicle("fruit_fly")
        self.model = be.BladeElementModel(v, n_strips=6, points_per_halfstroke=24)
        self.trim = tr.trim(v, self.model)
        self.params = be.parameter_vector(self.trim.kinematics)
        self.averaged = dyn.AveragedDynamics(self.model, steps_per_beat=AVERAGED_STEPS)
        self.resolved = dyn.ResolvedDynamics(self.model, steps_per_beat=RESOLVED_STEPS)
        self.U, self.n = v.mean_flapping_speed, v.flap_frequency
        # scales of the 8 dynamic states: U, U, U, n, n, n, 1, 1
        self.scale = state_scales(v)[DYNAMIC]

    def perturbed_state(self):
        x = np.zeros(12)
        x[:6] = np.array([0.05, -0.03, 0.04, 0.05, -0.04, 0.03]) * self.scale[:6]
        x[6:9] = (0.1, -0.15, 0.3)
        x[9:] = (0.01, -0.02, 0.03)
        return x

    def wind(self):
        return np.array([0.1, 0.05, -0.05]) * self.U


@pytest.fixture(scope="module")
def fly():
    return Fly()


def averaged_rhs(fly, x, wind=NO_WIND, params=None):
    return np.array(fly.averaged.rhs(x, fly.params if params is None else params, wind)).ravel()


def resolved_rhs(fly, x, phase, wind=NO_WIND):
    return np.array(fly.resolved.rhs(x, phase, fly.params, wind)).ravel()


def resolved_beat(fly, x, wind=NO_WIND):
    x_next, x_mean = fly.resolved.beat(x, fly.params, wind)
    return np.array(x_next).ravel(), np.array(x_mean).ravel()


def intra_beat_trajectory(fly, x0):
    """States at the RK4 nodes t̂ = 0, 1/M, …, 1 of one beat of model (b)."""
    xs = [np.asarray(x0, float)]
    for i in range(RESOLVED_STEPS):
        xs.append(np.array(fly.resolved.step(xs[-1], i / RESOLVED_STEPS, fly.params, NO_WIND)).ravel())
    return np.array(xs)


def rotation(phi, theta, psi):
    return np.array(dyn.rotation_body_to_world(phi, theta, psi), dtype=float)


def skew(w):
    return np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])


def rigid(x, wrench, vehicle):
    return np.array(dyn.rigid_body_rhs(list(x), list(wrench), vehicle), dtype=float)


# -- linearization and equilibrium --------------------------------------------------------

def test_linearized_averaged_model_is_the_hover_matrix(fly):
    """∂ẋ/∂x of model (a) at trim is eq. (27) built from the strip model's own Jacobian."""
    H = linear.hover_matrix(fly.vehicle, fly.model.stability_jacobian(fly.trim.kinematics))
    A = fly.averaged.linearize(fly.params)
    x = ca.SX.sym("x", 12)
    A_own = np.array(ca.Function("A", [x], [ca.jacobian(fly.averaged.rhs(x, fly.params, NO_WIND), x)])(np.zeros(12)))
    # compare in scaled states (velocities by U, rates by n, angles and positions as they are)
    s = np.concatenate([fly.scale, [1.0], [fly.U / fly.n] * 3])
    Hs = H * s[None, :] / s[:, None]
    for M in (A, A_own):
        Ms = M * s[None, :] / s[:, None]
        np.testing.assert_allclose(Ms, Hs, rtol=1e-12, atol=1e-12 * np.max(np.abs(Hs)))
    assert H[I["u"], I["theta_b"]] == fly.vehicle.gravity and H[I["v"], I["phi_b"]] == -fly.vehicle.gravity


def test_hover_at_trim_is_an_equilibrium_of_the_averaged_model(fly):
    v = fly.vehicle
    xdot = averaged_rhs(fly, np.zeros(12))
    assert np.max(np.abs(xdot[:3])) < 1e-9 * v.gravity
    # angular accelerations relative to weight × wing length over the inertia
    assert np.max(np.abs(xdot[3:6])) < 1e-9 * v.weight * v.wing_length / v.Iyy
    assert np.all(xdot[6:] == 0)
    x1 = np.array(fly.averaged.beat(np.zeros(12), fly.params, NO_WIND)).ravel()
    assert np.max(np.abs(x1[:3])) < 1e-9 * v.gravity / fly.n


def test_untrimmed_hover_climbs_or_sinks_by_the_lift_excess(fly):
    """At the file's kinematics ẇ = g (lift/weight − 1) and nothing else accelerates."""
    v = fly.vehicle
    xdot = averaged_rhs(fly, np.zeros(12), params=be.parameter_vector(kin.from_vehicle(v)))
    assert xdot[I["w"]] == pytest.approx(v.gravity * (fly.trim.lift_over_weight_untrimmed - 1), rel=1e-9)
    assert max(abs(xdot[I["u"]]), abs(xdot[I["v"]])) < 1e-9 * v.gravity
    assert np.max(np.abs(xdot[3:6])) < 1e-9 * v.weight * v.wing_length / v.Iyy


# -- model (b) about the trim --------------------------------------------------------------

@pytest.fixture(scope="module")
def orbit(fly):
    """The periodic orbit of model (b) at trim (:func:`mavctl.simulators.periodic_orbit`):
    x0 with beat(x0) = x0 in the 8 dynamic states, and there the Jacobian of the beat map
    (the monodromy matrix) by central differences."""
    x0 = periodic_orbit(fly.resolved.beat, fly.params)

    def F(z):
        x = x0.copy()
        x[DYNAMIC] = z
        return resolved_beat(fly, x)[0][DYNAMIC]

    z = x0[DYNAMIC]
    M = np.zeros((len(DYNAMIC), len(DYNAMIC)))
    for j in range(len(DYNAMIC)):
        e = np.zeros(len(DYNAMIC))
        e[j] = 1e-6 * fly.scale[j]
        M[:, j] = (F(z + e) - F(z - e)) / (2 * e[j])
    return {"x0": x0, "residual": F(z) - z, "monodromy": M}


def test_hover_trim_is_a_periodic_orbit_of_the_resolved_model(fly, orbit):
    """A wingbeat-periodic hover exists next to the averaged equilibrium, and its mean is hover."""
    v = fly.vehicle
    assert np.max(np.abs(orbit["residual"] / fly.scale)) < 1e-12
    x0 = orbit["x0"]
    x_next, x_mean = resolved_beat(fly, x0)
    # the orbit starts close to hover ...
    assert np.max(np.abs(x0[:3])) < 0.02 * fly.U
    assert abs(x0[I["theta_b"]]) < math.radians(1)
    # ... and averages to it: no mean rotation, drift well below the flapping speed
    traj = intra_beat_trajectory(fly, x0)
    swing = traj.max(axis=0) - traj.min(axis=0)
    assert abs(x_mean[I["q"]]) < 1e-4 * swing[I["q"]]
    assert abs(x_mean[I["theta_b"]]) < 1e-4 * swing[I["theta_b"]]
    assert abs(x_mean[I["u"]]) < 1e-3 * fly.U
    assert abs(x_mean[I["w"]]) < 0.01 * fly.U
    # lateral states stay zero (symmetric kinematics)
    assert np.max(np.abs(traj[:, [I["v"], I["p"], I["r"], I["phi_b"], I["psi_b"], I["y"]]])) < 1e-12
    # the intra-beat swing is bounded by the peak wrench acting for one beat
    W = np.array([fly.model.wrench(t, fly.trim.kinematics) for t in np.linspace(0, 1, 201)])
    assert swing[I["u"]] <= np.max(np.abs(W[:, 0])) / (v.mass * fly.n)
    assert swing[I["w"]] <= np.max(np.abs(W[:, 2] - v.weight)) / (v.mass * fly.n)
    assert swing[I["q"]] <= np.max(np.abs(W[:, 4])) / (v.Iyy * fly.n)
    assert swing[I["theta_b"]] <= swing[I["q"]] / fly.n
    assert swing[I["theta_b"]] < math.radians(3)  # small: a couple of degrees of body pitch


def test_resolved_model_returns_near_hover_after_one_beat(fly):
    """Started at hover, velocities and rates come back close after a beat; the attitude
    drifts by the mean pitch rate the start at t̂ = 0 implies (the orbit's offset)."""
    traj = intra_beat_trajectory(fly, np.zeros(12))
    x1, x_mean = resolved_beat(fly, np.zeros(12))
    np.testing.assert_allclose(traj[-1], x1, rtol=0, atol=1e-12 * np.max(np.abs(x1)) + 1e-18)
    swing = traj.max(axis=0) - traj.min(axis=0)
    for name in ("u", "w", "q"):
        assert abs(x1[I[name]]) < 0.1 * swing[I[name]], name
    # θ(1) = ∫ q dt = mean(q)/n: the drift is the mean of the pitch-rate swing
    assert x1[I["theta_b"]] == pytest.approx(x_mean[I["q"]] / fly.n, rel=0.02)


def test_floquet_multipliers_match_the_averaged_eigenvalues(fly, orbit):
    """The orbit's monodromy eigenvalues are ≈ exp(λ/n) of model (a)'s hover matrix (both unstable)."""
    mu = np.linalg.eigvals(orbit["monodromy"])
    lam = np.linalg.eigvals(fly.averaged.linearize(fly.params)[np.ix_(DYNAMIC, DYNAMIC)])
    expected = np.exp(lam / fly.n)
    for m in mu:
        assert np.min(np.abs(expected - m)) < 0.05
    assert np.sort(np.abs(mu))[-1] == pytest.approx(np.sort(np.abs(expected))[-1], abs=0.01)
    assert np.max(np.abs(mu)) > 1 and np.max(np.abs(expected)) > 1


def test_resolved_beat_means_follow_the_averaged_model_from_the_orbit(fly, orbit):
    """Perturbed about its periodic orbit, model (b)'s beat-averaged response tracks model (a)'s.

    (Started at the all-zero state instead, (b) carries the orbit's offset q0 ≈ 7 rad/s and its
    pitch drifts ~0.03 rad a beat away from (a); see the test above.)
    """
    d = np.zeros(12)
    d[I["theta_b"]] = 0.05
    _, mean0 = resolved_beat(fly, orbit["x0"])
    xb, xa = orbit["x0"] + d, d.copy()
    avg = dyn.AveragedDynamics(fly.model, steps_per_beat=8)
    ra, rb = [], []
    for _ in range(10):
        xb, mb = resolved_beat(fly, xb)
        rb.append(mb - mean0)
        xa_next = np.array(avg.beat(xa, fly.params, NO_WIND)).ravel()
        ra.append(0.5 * (xa + xa_next))  # mid-beat value of (a)
        xa = xa_next
    ra, rb = np.array(ra), np.array(rb)
    for name in ("u", "q", "theta_b", "x"):
        k = I[name]
        assert np.max(np.abs(ra[:, k] - rb[:, k])) < 0.1 * np.max(np.abs(ra[:, k])), name


# -- model (b) averaged is model (a) -------------------------------------------------------

def test_beat_mean_of_resolved_rhs_equals_averaged_rhs(fly):
    """At a state with velocity, rates, attitude and wind: mean over phase of (b) = (a)."""
    x, wind = fly.perturbed_state(), fly.wind()
    ref = averaged_rhs(fly, x, wind)
    # the same Gauss–Legendre rule per half-stroke as the model: equal to rounding
    g, gw = np.polynomial.legendre.leggauss(fly.model.points_per_halfstroke)
    sig = fly.trim.kinematics.left.split_cycle
    nodes = np.concatenate([sig * 0.5 * (g + 1), sig + (1 - sig) * 0.5 * (g + 1)])
    weights = np.concatenate([sig * 0.5 * gw, (1 - sig) * 0.5 * gw])
    mean = sum(w * resolved_rhs(fly, x, t, wind) for t, w in zip(nodes, weights))
    np.testing.assert_allclose(mean, ref, rtol=1e-10, atol=1e-12 * np.max(np.abs(ref)))
    # many equally spaced phases: the same to the accuracy of model (a)'s quadrature
    N = 4000
    f = fly.resolved.rhs.map(N)
    phases = (np.arange(N) + 0.5) / N
    dense = np.array(f(np.tile(x[:, None], (1, N)), phases[None, :], np.tile(fly.params[:, None], (1, N)),
                       np.tile(wind[:, None], (1, N)))).mean(axis=1)
    for group in (slice(0, 3), slice(3, 6)):
        assert np.max(np.abs(dense[group] - ref[group])) < 1e-3 * np.max(np.abs(ref[group]))
    # kinematic rows do not depend on the wrench at all
    np.testing.assert_allclose(dense[6:], ref[6:], rtol=1e-12)


# -- wind -----------------------------------------------------------------------------------

def test_wind_enters_only_through_the_airspeed_level(fly):
    """Moving at V through still air = hovering in a wind −V (zero attitude, no rotation)."""
    V = np.array([0.08, -0.05, 0.06]) * fly.U
    moving = np.zeros(12)
    moving[:3] = V
    for f in (lambda x, w: averaged_rhs(fly, x, w), lambda x, w: resolved_rhs(fly, x, 0.31, w)):
        a, b = f(moving, NO_WIND), f(np.zeros(12), -V)
        np.testing.assert_allclose(a[:9], b[:9], rtol=1e-12, atol=1e-12 * np.max(np.abs(a[:6])))
        np.testing.assert_allclose(a[9:], V, rtol=1e-12)   # the moving one travels
        np.testing.assert_allclose(b[9:], 0, atol=0)       # the hovering one stays


def test_wind_enters_only_through_the_airspeed_rotated(fly):
    """With attitude and rotation: body velocity ν in still air = ν' = 0 in a world wind −R ν.

    The aerodynamic wrench and the Euler rates agree; the body-axis accelerations differ by the
    transport term ω × ν only (m(ν̇ + ω × ν) = F).
    """
    x = fly.perturbed_state()
    R = rotation(*x[6:9])
    still = x.copy()
    hovering = x.copy()
    hovering[:3] = 0
    wind = -R @ x[:3]
    transport = np.cross(x[3:6], x[:3])
    for f in (lambda s, w: averaged_rhs(fly, s, w), lambda s, w: resolved_rhs(fly, s, 0.77, w)):
        a, b = f(still, NO_WIND), f(hovering, wind)
        np.testing.assert_allclose(a[:3] + transport, b[:3], rtol=1e-10, atol=1e-12 * np.max(np.abs(a[:3])))
        np.testing.assert_allclose(a[3:9], b[3:9], rtol=1e-10, atol=1e-12 * np.max(np.abs(a[3:6])))
        np.testing.assert_allclose(a[9:], R @ x[:3], rtol=1e-12)
        assert np.all(b[9:] == 0)
    # and the wind matters: the same wind on the moving body changes its wrench
    assert np.max(np.abs(averaged_rhs(fly, still, wind)[3:6] - averaged_rhs(fly, still)[3:6])) > 0


def test_steady_wind_equals_airspeed_of_the_same_body(fly):
    """airspeed(x, wind) = ν − Rᵀ wind and the angular rates (a direct check of the helper)."""
    x, wind = fly.perturbed_state(), fly.wind()
    R = rotation(*x[6:9])
    a = np.array(dyn.airspeed(list(x), list(wind)), dtype=float)
    np.testing.assert_allclose(a[:3], x[:3] - R.T @ wind, rtol=1e-13)
    np.testing.assert_allclose(a[3:], x[3:6], rtol=0)


# -- rigid-body mechanics --------------------------------------------------------------------

def test_rotation_is_z_y_x_and_orthonormal():
    phi, theta, psi = 0.3, -0.4, 1.1
    R = rotation(phi, theta, psi)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-15)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-15)

    c, s = math.cos, math.sin
    Rx = np.array([[1, 0, 0], [0, c(phi), -s(phi)], [0, s(phi), c(phi)]])
    Ry = np.array([[c(theta), 0, s(theta)], [0, 1, 0], [-s(theta), 0, c(theta)]])
    Rz = np.array([[c(psi), -s(psi), 0], [s(psi), c(psi), 0], [0, 0, 1]])
    np.testing.assert_allclose(R, Rz @ Ry @ Rx, atol=1e-15)
    # positive θ is nose-down: the body x axis points below the horizon
    assert rotation(0, 0.2, 0)[2, 0] < 0
    # positive φ lifts the left wing (body +y)
    assert rotation(0.2, 0, 0)[2, 1] > 0


def test_gravity_with_zero_wrench_level():
    v = load_vehicle("fruit_fly")
    xdot = rigid(np.zeros(12), np.zeros(6), v)
    np.testing.assert_allclose(xdot[:3], [0, 0, -v.gravity], atol=0)
    assert np.all(xdot[3:] == 0)


def test_gravity_with_zero_wrench_any_attitude():
    """Free fall: the world-frame acceleration d(Rν)/dt is (0, 0, −g) whatever the state."""
    v = load_vehicle("stalk_eyed_fly")
    rng = np.random.default_rng(3)
    for _ in range(5):
        x = np.concatenate([rng.normal(0, 0.5, 3), rng.normal(0, 20, 3), rng.uniform(-1, 1, 3), np.zeros(3)])
        xdot = rigid(x, np.zeros(6), v)
        # d/dt of the world velocity along the flow, by central differences
        world_velocity = lambda s: rotation(*s[6:9]) @ s[:3]  # noqa: E731
        h = 1e-6
        accel = (world_velocity(x + h * xdot) - world_velocity(x - h * xdot)) / (2 * h)
        np.testing.assert_allclose(accel, [0, 0, -v.gravity], atol=1e-6 * v.gravity)
        np.testing.assert_allclose(xdot[9:], world_velocity(x), rtol=1e-14, atol=1e-16)


def test_torque_free_tumbling_conserves_angular_momentum():
    """Wrench cancelling gravity: world angular momentum R J ω, energy ½ωᵀJω and momentum R m ν stay."""
    v = load_vehicle("stalk_eyed_fly")  # a product of inertia Ixz ≠ 0
    J = v.inertia_matrix

    def f(_t, x):
        R = rotation(*x[6:9])
        lift = v.mass * R.T @ np.array([0, 0, v.gravity])  # force cancelling gravity in body axes
        return rigid(x, np.concatenate([lift, np.zeros(3)]), v)

    x0 = np.zeros(12)
    x0[:3] = (0.1, -0.05, 0.02)
    x0[3:6] = (30.0, -20.0, 50.0)  # rad/s
    sol = solve_ivp(f, (0, 0.02), x0, method="DOP853", rtol=1e-11, atol=1e-13, dense_output=True)
    assert sol.success
    H0 = rotation(*x0[6:9]) @ J @ x0[3:6]
    E0 = 0.5 * x0[3:6] @ J @ x0[3:6]
    P0 = rotation(*x0[6:9]) @ x0[:3]
    thetas = []
    for t in np.linspace(0, 0.02, 21):
        x = sol.sol(t)
        R = rotation(*x[6:9])
        thetas.append(x[7])
        np.testing.assert_allclose(R @ J @ x[3:6], H0, rtol=0, atol=1e-8 * np.linalg.norm(H0))
        assert 0.5 * x[3:6] @ J @ x[3:6] == pytest.approx(E0, rel=1e-8)
        np.testing.assert_allclose(R @ x[:3], P0, rtol=0, atol=1e-8 * np.linalg.norm(P0))
        np.testing.assert_allclose(x[9:], P0 * t, rtol=0, atol=1e-8 * np.linalg.norm(P0) * 0.02)
    # it really tumbles (the body-axis rates change), away from gimbal lock
    assert np.linalg.norm(sol.sol(0.02)[3:6] - x0[3:6]) > 0.1 * np.linalg.norm(x0[3:6])
    assert max(abs(t) for t in thetas) < 1.3


def test_euler_rates_at_small_angles_are_the_body_rates():
    v = load_vehicle("fruit_fly")
    x = np.zeros(12)
    x[3:6] = (3.0, -2.0, 5.0)
    x[6:9] = (1e-5, -2e-5, 3e-5)
    xdot = rigid(x, np.zeros(6), v)
    np.testing.assert_allclose(xdot[6:9], x[3:6], rtol=1e-4)


def test_euler_rates_are_exact_for_z_y_x_angles():
    """Ṙ = R [ω]× along the Euler-rate flow, at large angles too."""
    v = load_vehicle("fruit_fly")
    x = np.zeros(12)
    x[3:6] = (3.0, -2.0, 5.0)
    x[6:9] = (0.7, -0.9, 2.0)
    rates = rigid(x, np.zeros(6), v)[6:9]
    h = 1e-6
    Rdot = (rotation(*(x[6:9] + h * rates)) - rotation(*(x[6:9] - h * rates))) / (2 * h)
    np.testing.assert_allclose(Rdot, rotation(*x[6:9]) @ skew(x[3:6]), atol=1e-7 * np.linalg.norm(x[3:6]))


# -- convergence ------------------------------------------------------------------------------

def _response_error(a, b, states):
    """Largest difference over the run, per state, relative to that state's largest response."""
    return {s: np.max(np.abs(a[:, I[s]] - b[:, I[s]])) / np.max(np.abs(b[:, I[s]])) for s in states}


LONGITUDINAL_RESPONSE = ("u", "w", "q", "theta_b", "x", "z")


def test_resolved_response_converges_in_strips_and_steps(fly):
    """10 beats from a 0.05 rad pitch perturbation: beat means agree within 1% at (6, 40) and (24, 160)."""
    x0 = np.zeros(12)
    x0[I["theta_b"]] = 0.05
    runs = []
    for n_strips, steps in ((6, 40), (24, 160)):
        sim = dyn.ResolvedDynamics(be.BladeElementModel(fly.vehicle, n_strips=n_strips), steps_per_beat=steps)
        x, means = x0.copy(), []
        for _ in range(10):
            x_next, x_mean = sim.beat(x, fly.params, NO_WIND)
            x = np.array(x_next).ravel()
            means.append(np.array(x_mean).ravel())
        runs.append(np.array(means))
    coarse, fine = runs
    err = _response_error(coarse, fine, LONGITUDINAL_RESPONSE)
    assert max(err.values()) < 0.01, err
    assert np.max(np.abs(fine[:, [I["v"], I["p"], I["r"], I["phi_b"]]])) < 1e-12
    assert abs(fine[-1, I["theta_b"]] - x0[I["theta_b"]]) > 0.01  # it did move


def test_averaged_response_converges_in_phase_quadrature(fly):
    """Model (a) over 10 beats from a 0.05 rad pitch perturbation: 12 and 48 points per half-stroke agree."""
    x0 = np.zeros(12)
    x0[I["theta_b"]] = 0.05
    runs = []
    for points in (12, 48):
        sim = dyn.AveragedDynamics(be.BladeElementModel(fly.vehicle, points_per_halfstroke=points),
                                   steps_per_beat=AVERAGED_STEPS)
        xs = [x0]
        for _ in range(10):
            xs.append(np.array(sim.beat(xs[-1], fly.params, NO_WIND)).ravel())
        runs.append(np.array(xs))
    coarse, fine = runs
    err = _response_error(coarse, fine, LONGITUDINAL_RESPONSE)
    assert max(err.values()) < 0.01, err
    lateral = fine[:, [I["v"], I["p"], I["r"], I["phi_b"]]] / np.array([fly.U, fly.n, fly.n, 1])
    assert np.max(np.abs(lateral)) < 1e-10
