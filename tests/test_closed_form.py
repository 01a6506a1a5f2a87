"""Physical invariants of the closed-form damping and the hover A matrix."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mavctl import closed_form as cf
from mavctl import kinematics as kin
from mavctl import linear
from mavctl.signals import STATES
from mavctl.vehicle import load_vehicle

from conftest import SPECIES

FRUIT_FLY = load_vehicle("fruit_fly")


@settings(max_examples=25, deadline=None)
@given(name=st.sampled_from(SPECIES), factor=st.floats(0.1, 10.0))
def test_damping_is_linear_in_flap_frequency(name, factor):
    v = load_vehicle(name)
    base = cf.flapping_damping(v).as_dict()
    scaled = cf.flapping_damping(v.with_kinematics(flap_frequency=v.flap_frequency * factor)).as_dict()
    for k in base:
        assert scaled[k] == pytest.approx(factor * base[k], rel=1e-12)


@settings(max_examples=25, deadline=None)
@given(name=st.sampled_from(SPECIES), factor=st.floats(0.1, 10.0))
def test_nondimensional_derivatives_do_not_depend_on_frequency(name, factor):
    v = load_vehicle(name)
    w = v.with_kinematics(flap_frequency=v.flap_frequency * factor)
    a = cf.nondimensionalise(cf.flapping_damping(v), v)
    b = cf.nondimensionalise(cf.flapping_damping(w), w)
    for k in a:
        assert b[k] == pytest.approx(a[k], rel=1e-12)


def _damping(v, amplitude_deg):
    return cf.flapping_damping(v.with_kinematics(stroke_amplitude=math.radians(amplitude_deg))).as_dict()


@settings(max_examples=25, deadline=None)
@given(name=st.sampled_from(SPECIES), lo=st.floats(5.0, 175.0), step=st.floats(1.0, 60.0))
def test_damping_grows_with_stroke_amplitude(name, lo, step):
    v = load_vehicle(name)
    hi = min(lo + step, 180.0)
    a, b = _damping(v, lo), _damping(v, hi)
    # angle of attack does not depend on Φ, so these sums are exactly proportional to Φ
    for combo in (("X_u", "Y_v"), ("Z_w",), ("L_p", "M_q"), ("N_r",)):
        sa, sb = sum(a[k] for k in combo), sum(b[k] for k in combo)
        assert sb / sa == pytest.approx(hi / lo, rel=1e-9)
    # sideways and pitch damping grow with Φ as sin²φ does, over the whole range
    for k in ("Y_v", "L_v", "M_q"):
        assert abs(b[k]) > abs(a[k])
    # forward damping weighs cos²φ: it grows up to large amplitudes, then falls
    if hi <= 120.0:
        for k in ("X_u", "M_u", "L_p"):
            assert abs(b[k]) > abs(a[k])


def test_damping_opposes_motion(vehicle):
    d = cf.flapping_damping(vehicle)
    for k in ("X_u", "Y_v", "Z_w", "L_p", "M_q", "N_r"):
        assert getattr(d, k) < 0
    # drag at the wing base above the CoM: forward motion pitches nose-up (θ_b is nose-down)
    assert d.M_u == pytest.approx(vehicle.wing_base_height * d.X_u)
    assert d.L_v == pytest.approx(-vehicle.wing_base_height * d.Y_v)


def test_wings_contribute_equally_and_independently():
    """Each wing contributes its own average: changing one wing's amplitude moves the
    pair halfway between the two symmetric cases."""
    k = kin.from_vehicle(FRUIT_FLY)
    both = cf.flapping_damping(FRUIT_FLY, k).as_dict()
    k2 = k.replace_wing("right", stroke_amplitude=k.right.stroke_amplitude * 1.2)
    k3 = kin.Kinematics.symmetric(k.flap_frequency, k2.right)
    mixed = cf.flapping_damping(FRUIT_FLY, k2).as_dict()
    sym = cf.flapping_damping(FRUIT_FLY, k3).as_dict()
    for name in both:
        assert mixed[name] == pytest.approx(0.5 * (both[name] + sym[name]), rel=1e-12)


def test_quadrature_converges():
    fine = cf.flapping_damping(FRUIT_FLY, points_per_halfstroke=256).as_dict()
    coarse = cf.flapping_damping(FRUIT_FLY, points_per_halfstroke=64).as_dict()
    for k in fine:
        assert coarse[k] == pytest.approx(fine[k], rel=1e-10)


def test_split_cycle_preserves_mean_stroke_speed():
    w = kin.WingKinematics(math.radians(120), split_cycle=0.3)
    t, wt = kin.stroke_quadrature(w.split_cycle, 64)
    assert np.dot(wt, np.abs(kin.normalised_stroke_rate(t, w))) == pytest.approx(4.0, rel=1e-12)
    # φ runs dorsal (+Φ/2) → ventral (−Φ/2) during the downstroke, t̂ ∈ [0, σ)
    assert kin.stroke_angle(0.0, w) == pytest.approx(w.stroke_amplitude / 2)
    assert kin.stroke_angle(0.3, w) == pytest.approx(-w.stroke_amplitude / 2)
    assert kin.angle_of_attack(0.15, w) == pytest.approx(math.radians(30))


def test_hover_matrix_is_eq_27_corrected(vehicle):
    d = cf.flapping_damping(vehicle)
    A = linear.hover_matrix(vehicle, d.jacobian())
    m, g = vehicle.mass, vehicle.gravity
    Ixx, Iyy, Izz, Ixz = vehicle.Ixx, vehicle.Iyy, vehicle.Izz, vehicle.Ixz
    D = Ixx * Izz - Ixz**2
    C1, C2, C3, C4 = Ixz / D, Ixx / D, 1 / Iyy, Izz / D
    lon = np.array([[d.X_u / m, 0, 0, g], [0, d.Z_w / m, 0, 0], [C3 * d.M_u, 0, C3 * d.M_q, 0], [0, 0, 1, 0]])
    lat = np.array([[d.Y_v / m, 0, 0, -g], [C4 * d.L_v, C4 * d.L_p, C1 * d.N_r, 0],
                    [C1 * d.L_v, C1 * d.L_p, C2 * d.N_r, 0], [0, 1, 0, 0]])
    np.testing.assert_allclose(linear.submatrix(A, "longitudinal"), lon, rtol=1e-12, atol=0)
    np.testing.assert_allclose(linear.submatrix(A, "lateral"), lat, rtol=1e-12, atol=0)
    # the closed forms decouple longitudinal from lateral motion
    lon_i = [STATES.index(s) for s in ("u", "w", "q", "theta_b")]
    lat_i = [STATES.index(s) for s in ("v", "p", "r", "phi_b")]
    assert not A[np.ix_(lon_i, lat_i)].any() and not A[np.ix_(lat_i, lon_i)].any()
    # position and heading integrate velocity and yaw rate
    for pos, vel in (("x", "u"), ("y", "v"), ("z", "w"), ("psi_b", "r")):
        assert A[STATES.index(pos), STATES.index(vel)] == 1.0
