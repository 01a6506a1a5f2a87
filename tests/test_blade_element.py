"""Invariants of the blade-element (strip) model and its agreement with the closed forms.

Mirror symmetry, the paper's closed-form damping (Table I), the eq. (34) estimate of the
wing-base translation, the moment-matched strips, and the exactness of the CasADi
Jacobians.  Building a model's CasADi functions costs about a second, so models are
shared per module through :func:`model`.
"""

import math

import numpy as np
import pytest
from scipy import integrate

from mavctl import blade_element as be
from mavctl import strips as strips_mod
from mavctl import closed_form as cf
from mavctl import kinematics as kin
from mavctl.errors import ArgumentError
from mavctl.vehicle import load_vehicle


_MODELS: dict = {}


def model(name: str, **options) -> be.BladeElementModel:
    """A shared BladeElementModel of a bundled vehicle (CasADi functions built once per module),
    at an explicit resolution (24 nodes per half-stroke: the exactness checks below are
    against the closed forms' own 64-node averages)."""
    options.setdefault("points_per_halfstroke", 24)
    options.setdefault("n_strips", 6)
    key = (name, tuple(sorted(options.items())))
    if key not in _MODELS:
        _MODELS[key] = be.BladeElementModel(load_vehicle(name), **options)
    return _MODELS[key]


def velocity_scales(v):
    """Characteristic body velocities: U for (u, v, w), n [rad/s] for (p, q, r)."""
    U, n = v.mean_flapping_speed, v.flap_frequency
    return np.array([U, U, U, n, n, n])


def wrench_scales(v):
    """Characteristic wrench: F0 = ρU²Rc̄ for forces, F0·R for moments."""
    F0 = v.air_density * v.mean_flapping_speed**2 * v.wing_length * v.mean_chord
    return np.array([F0, F0, F0, F0 * v.wing_length, F0 * v.wing_length, F0 * v.wing_length])


def nondimensional_jacobian(J, v):
    """J scaled to O(1) entries, so couplings of different units compare."""
    return J * velocity_scales(v)[None, :] / wrench_scales(v)[:, None]


def mirrored(vel):
    """Reflection y → −y of a body velocity (u, v, w, p, q, r) or wrench (X, Y, Z, L, M, N)."""
    return np.asarray(vel, float) * np.array([1, -1, 1, -1, 1, -1])


def asymmetric_kinematics(v):
    """Different kinematics per wing (amplitude, offset, split cycle, rotation)."""
    return kin.Kinematics(
        v.flap_frequency,
        kin.WingKinematics(v.stroke_amplitude * 1.08, math.radians(6.0), 0.46, math.radians(55.0)),
        kin.WingKinematics(v.stroke_amplitude * 0.93, math.radians(-4.0), 0.53, math.radians(64.0)),
    )


FRUIT_FLY = load_vehicle("fruit_fly")
PHASES = (0.0, 0.07, 0.23, 0.41, 0.5, 0.62, 0.88)


# -- 1. symmetry ----------------------------------------------------------------------------

@pytest.mark.parametrize("neglect", [False, True])
def test_symmetric_kinematics_without_lateral_motion_give_no_lateral_wrench(neglect):
    """Y, L, N vanish at every phase and on average for any (u, w, q) when both wings flap alike."""
    m = model("fruit_fly", neglect_base_translation=neglect)
    v = m.vehicle
    k = kin.from_vehicle(v)
    scale = wrench_scales(v)
    U, n = v.mean_flapping_speed, v.flap_frequency
    for vel in ((0, 0, 0, 0, 0, 0), (0.1 * U, 0, -0.07 * U, 0, 0.2 * n, 0), (-0.2 * U, 0, 0.1 * U, 0, -0.1 * n, 0)):
        for phase in PHASES:
            w = m.wrench(phase, k, vel) / scale
            assert np.max(np.abs(w[[1, 3, 5]])) < 1e-12 * np.max(np.abs(w)) + 1e-15
        mean = m.mean_wrench(k, vel) / scale
        assert np.max(np.abs(mean[[1, 3, 5]])) < 1e-12 * np.max(np.abs(mean))


def test_symmetric_kinematics_give_no_mean_x_force_or_pitch_moment_at_hover(species):
    """Up- and downstroke mirror each other (σ = 0.5, φ0 = 0): only the lift survives the average."""
    m = model(species)
    w = m.mean_wrench(kin.from_vehicle(m.vehicle)) / wrench_scales(m.vehicle)
    assert w[2] > 0
    assert np.max(np.abs(np.delete(w, 2))) < 1e-12 * w[2]
    # the instantaneous X and M do not vanish: they cancel only over the beat
    inst = np.array([m.wrench(t, kin.from_vehicle(m.vehicle)) for t in (0.1, 0.2, 0.3)]) / wrench_scales(m.vehicle)
    assert np.min(np.abs(inst[:, 0])) > 1e-3 * w[2]
    assert np.min(np.abs(inst[:, 4])) > 1e-6 * w[2]


@pytest.mark.parametrize("neglect", [False, True])
def test_swapping_the_wings_mirrors_the_wrench(neglect):
    """Left/right swap of different kinematics flips Y, L, N and keeps X, Z, M (no lateral motion)."""
    m = model("fruit_fly", neglect_base_translation=neglect)
    v = m.vehicle
    k = asymmetric_kinematics(v)
    swapped = kin.Kinematics(k.flap_frequency, k.right, k.left)
    U, n = v.mean_flapping_speed, v.flap_frequency
    scale = wrench_scales(v)
    for vel in ((0, 0, 0, 0, 0, 0), (0.1 * U, 0, -0.05 * U, 0, 0.15 * n, 0)):
        a, b = m.mean_wrench(k, vel) / scale, m.mean_wrench(swapped, vel) / scale
        assert np.max(np.abs(a[[1, 3, 5]])) > 1e-3 * abs(a[2])  # the asymmetry is felt
        np.testing.assert_allclose(b, mirrored(a), rtol=0, atol=1e-12 * np.max(np.abs(a)))
        for phase in PHASES:
            a, b = m.wrench(phase, k, vel) / scale, m.wrench(phase, swapped, vel) / scale
            np.testing.assert_allclose(b, mirrored(a), rtol=0, atol=1e-12 * np.max(np.abs(a)))


def test_mirror_symmetry_with_lateral_motion():
    """Reflecting the velocity and swapping the wings reflects the wrench, instantaneous and mean."""
    m = model("fruit_fly")
    v = m.vehicle
    k = asymmetric_kinematics(v)
    swapped = kin.Kinematics(k.flap_frequency, k.right, k.left)
    vel = velocity_scales(v) * np.array([0.1, 0.05, -0.07, 0.1, 0.2, -0.1])
    scale = wrench_scales(v)
    a, b = m.mean_wrench(k, vel) / scale, m.mean_wrench(swapped, mirrored(vel)) / scale
    np.testing.assert_allclose(b, mirrored(a), rtol=0, atol=1e-12 * np.max(np.abs(a)))
    for phase in PHASES:
        a, b = m.wrench(phase, k, vel) / scale, m.wrench(phase, swapped, mirrored(vel)) / scale
        np.testing.assert_allclose(b, mirrored(a), rtol=0, atol=1e-12 * np.max(np.abs(a)))


# -- 2. the closed forms --------------------------------------------------------------------

def test_strip_derivatives_agree_with_the_closed_forms(species):
    """Base translation neglected, the eight derivatives of Table I agree within 5% (measured ≤ 2%)."""
    m = model(species, neglect_base_translation=True)
    v = m.vehicle
    strip = cf.nondimensionalise(cf.Derivatives.from_jacobian(m.stability_jacobian(kin.from_vehicle(v))), v)
    closed = cf.nondimensionalise(cf.flapping_damping(v), v)
    for name in cf.DERIVATIVE_NAMES:
        assert strip[name] == pytest.approx(closed[name], rel=0.05), name
    # the derivatives whose closed form uses only C_N'(α) are exact (no C_N ↔ C_D approximation)
    for name in ("Z_w", "L_p", "M_q"):
        assert strip[name] == pytest.approx(closed[name], rel=1e-6), name


def test_closed_form_zero_couplings_are_zero(species):
    """At the paper's symmetric kinematics the derivatives the closed forms call zero vanish."""
    m = model(species, neglect_base_translation=True)
    v = m.vehicle
    Jn = nondimensional_jacobian(m.stability_jacobian(kin.from_vehicle(v)), v)
    nonzero = cf.Derivatives(*([1.0] * 8)).jacobian() != 0
    diag = np.max(np.abs(np.diag(Jn)))
    assert np.all(np.abs(Jn[nonzero]) > 1e-3 * diag)  # the smallest (M_q) is 2.5–4% of the largest
    assert np.max(np.abs(Jn[~nonzero])) < 1e-10 * diag


def _base_translation_matrix(v):
    """T with W_with(ν, ω) = W_without(ν + ω × (0, 0, l1), ω): ∂(ν + ω × l1 e_z)/∂(ν, ω)."""
    T = np.eye(6)
    T[0, 4] = v.wing_base_height    # u_base = u + q·l1
    T[1, 3] = -v.wing_base_height   # v_base = v − p·l1
    return T


def test_base_translation_is_a_shift_of_the_base_velocity(species):
    """Exactly J_with = J_without · T.

    The strip velocity is V = r φ̇ e_φ + ν + ω × ((0, 0, l1) + r e_r) and the moment arm P does
    not depend on the option, so including the base translation ω × (0, 0, l1) = (q l1, −p l1, 0)
    is the same as feeding the model without it the base velocity (u + q l1, v − p l1, w).
    Hence X_q = X_q⁰ + l1 X_u, Y_p = Y_p⁰ − l1 Y_v, M_q = M_q⁰ + l1 M_u, L_p = L_p⁰ − l1 L_v, and
    the columns u, v, w, r are unchanged.
    """
    v = load_vehicle(species)
    k = kin.from_vehicle(v)
    with_, without = model(species), model(species, neglect_base_translation=True)
    J1, J0 = with_.stability_jacobian(k), without.stability_jacobian(k)
    expected = J0 @ _base_translation_matrix(v)
    Jn1, Jn_expected = nondimensional_jacobian(J1, v), nondimensional_jacobian(expected, v)
    np.testing.assert_allclose(Jn1, Jn_expected, rtol=0, atol=1e-12 * np.max(np.abs(Jn1)))
    # derivatives with respect to translation are unchanged by the option
    d1, d0 = cf.Derivatives.from_jacobian(J1).as_dict(), cf.Derivatives.from_jacobian(J0).as_dict()
    for name in ("X_u", "Y_v", "Z_w", "L_v", "M_u"):
        assert d1[name] == pytest.approx(d0[name], rel=1e-12), name
    # the base moves at q·l1 along x and −p·l1 along y: X_q ≈ l1·X_u and Y_p ≈ −l1·Y_v
    l1 = v.wing_base_height
    assert J1[0, 4] == pytest.approx(l1 * J1[0, 0], rel=1e-9)
    assert J1[1, 3] == pytest.approx(-l1 * J1[1, 1], rel=1e-9)
    # the other couplings stay zero with base translation included
    nonzero = cf.Derivatives(*([1.0] * 8)).jacobian() != 0
    nonzero[0, 4] = nonzero[1, 3] = True
    diag = np.max(np.abs(np.diag(Jn1)))
    assert np.max(np.abs(Jn1[~nonzero])) < 1e-10 * diag


def test_base_translation_change_matches_eq_34(species):
    """The change of M_q⁺ (and L_p⁺) agrees with the paper's eq. (34) (and (35)) estimate within 5%."""
    v = load_vehicle(species)
    k = kin.from_vehicle(v)
    nd1 = cf.nondimensionalise(cf.Derivatives.from_jacobian(model(species).stability_jacobian(k)), v)
    nd0 = cf.nondimensionalise(
        cf.Derivatives.from_jacobian(model(species, neglect_base_translation=True).stability_jacobian(k)), v)
    estimate = cf.base_translation_estimate(v)
    assert nd1["M_q"] - nd0["M_q"] == pytest.approx(estimate["M_q"], rel=0.05)
    assert nd1["L_p"] - nd0["L_p"] == pytest.approx(estimate["L_p"], rel=0.05)
    # more damping, not less
    assert nd1["M_q"] < nd0["M_q"] < 0 and nd1["L_p"] < nd0["L_p"] < 0


def test_fruit_fly_eq_34_is_eight_percent_of_m_u():
    """The paper: M̃_q⁺ ≈ 0.08·M_u⁺ for the fruit fly, here from the strip model's own change."""
    k = kin.from_vehicle(FRUIT_FLY)
    J1 = model("fruit_fly").stability_jacobian(k)
    J0 = model("fruit_fly", neglect_base_translation=True).stability_jacobian(k)
    nd1 = cf.nondimensionalise(cf.Derivatives.from_jacobian(J1), FRUIT_FLY)
    nd0 = cf.nondimensionalise(cf.Derivatives.from_jacobian(J0), FRUIT_FLY)
    assert (nd1["M_q"] - nd0["M_q"]) / nd0["M_u"] == pytest.approx(0.08, abs=0.005)


# -- 3. the strips ----------------------------------------------------------------------------

@pytest.mark.parametrize("n_strips", [4, 6, 10, 20])
def test_strips_reproduce_the_area_moments(species, n_strips):
    v = load_vehicle(species)
    s = be.strips(v, n_strips)
    assert s.radii.shape == s.areas.shape == (n_strips,)
    assert np.all(s.areas > 0)
    assert np.all((s.radii > 0) & (s.radii < v.wing_length))
    assert s.areas.sum() == pytest.approx(v.mean_chord * v.wing_length, rel=1e-12)
    for k_, target in ((1, v.r1), (2, v.r2), (3, v.r3)):
        assert abs(s.moment_radius(k_, v.wing_length) - target) < 1e-10
        # the same moment computed here, not through moment_radius
        S, R = v.mean_chord * v.wing_length, v.wing_length
        assert abs((np.dot(s.areas, s.radii**k_) / (S * R**k_)) ** (1 / k_) - target) < 1e-10


def test_chord_shape_is_positive_with_the_files_moments(species):
    """The continuous chord ĉ(r̂) is positive inside (0, 1), integrates to 1 and has r̂1, r̂2, r̂3."""
    v = load_vehicle(species)
    shape = be.strips(v, 6).shape
    r = np.linspace(1e-6, 1 - 1e-6, 2001)
    assert np.all(shape(r) > 0) and np.all(np.isfinite(shape(r)))
    tilt = lambda x, k_: np.exp(np.polyval(shape.tilt[::-1], x)) * x**k_  # noqa: E731
    moments = [integrate.quad(tilt, 0, 1, args=(k_,), weight="alg", wvar=(shape.p - 1, shape.q - 1),
                              epsabs=0, epsrel=1e-12)[0] for k_ in range(4)]
    assert moments[0] == pytest.approx(1.0, rel=1e-8)
    assert moments[1] == pytest.approx(v.r1, rel=1e-8)
    assert moments[2] == pytest.approx(v.r2**2, rel=1e-8)
    assert moments[3] == pytest.approx(v.r3**3, rel=1e-8)


def test_too_few_strips_is_refused():
    with pytest.raises(ArgumentError, match="at least 4 strips"):
        be.strips(FRUIT_FLY, 3)


@pytest.mark.parametrize("neglect", [True, False])
def test_hover_jacobian_does_not_depend_on_the_number_of_strips(neglect):
    """About hover the strip wrench's derivatives are polynomials in r of degree ≤ 3.

    At ν = ω = 0 a strip feels V_t = r φ̇, V_z = 0, U² = r²φ̇², so ∂(C_N U²)/∂V_t = 2 C_N r φ̇ and
    ∂(C_N U²)/∂V_z = −C_N' U²/(s_m V_t) = −s_m C_N' r φ̇ are ∝ r; the strip velocity is linear in
    r (ν + ω × (0, 0, l1) + r ω × e_r) and the arm is (0, 0, l1) + r e_r.  So the Jacobian needs
    only Σ A r^k, k ≤ 3, which the strips match exactly — with the base translation included
    too (it only shifts the base velocity), so both options are exact.  The mean wrench at
    hover (∝ Σ A r², Σ A r³) likewise.  Checked on a coarse phase rule: the identity holds at
    every phase node, and for any kinematics.
    """
    v = FRUIT_FLY
    k = asymmetric_kinematics(v)  # any kinematics: the argument is per strip, per phase
    J = {}
    for n in (4, 6, 12):
        m = model("fruit_fly", n_strips=n, points_per_halfstroke=6, neglect_base_translation=neglect)
        J[n] = nondimensional_jacobian(m.stability_jacobian(k), v), m.mean_wrench(k) / wrench_scales(v)
    ref_J, ref_w = J[6]
    for n in (4, 12):
        np.testing.assert_allclose(J[n][0], ref_J, rtol=0, atol=1e-9 * np.max(np.abs(ref_J)))
        np.testing.assert_allclose(J[n][1], ref_w, rtol=0, atol=1e-12 * np.max(np.abs(ref_w)))


def test_away_from_hover_the_strips_matter():
    """The exactness is a property of hover: at a large airspeed, 4 and 12 strips differ."""
    v = FRUIT_FLY
    k = kin.from_vehicle(v)
    vel = velocity_scales(v) * np.array([0.4, 0.2, 0.3, 0.0, 0.0, 0.0])
    opts = dict(points_per_halfstroke=6, neglect_base_translation=False)
    a = model("fruit_fly", n_strips=4, **opts).mean_wrench(k, vel)
    b = model("fruit_fly", n_strips=12, **opts).mean_wrench(k, vel)
    assert np.max(np.abs(a - b)) > 1e-6 * np.max(np.abs(b))


# -- 4. exact Jacobians --------------------------------------------------------------------

def _central_difference(f, x0, steps):
    x0 = np.asarray(x0, float)
    cols = []
    for j, h in enumerate(steps):
        e = np.zeros_like(x0)
        e[j] = h
        cols.append((f(x0 + e) - f(x0 - e)) / (2 * h))
    return np.array(cols).T


@pytest.mark.parametrize("where", ["hover", "moving"])
def test_jacobians_equal_finite_differences(where):
    m = model("fruit_fly")
    v = m.vehicle
    k = asymmetric_kinematics(v)
    vel = np.zeros(6) if where == "hover" else velocity_scales(v) * np.array([0.05, -0.03, 0.04, 0.05, -0.04, 0.03])
    ws = wrench_scales(v)
    # stability Jacobian
    J = m.stability_jacobian(k, vel)
    J_fd = _central_difference(lambda x: m.mean_wrench(k, x), vel, 1e-5 * velocity_scales(v))
    Jn, Jn_fd = (A * velocity_scales(v)[None, :] / ws[:, None] for A in (J, J_fd))
    np.testing.assert_allclose(Jn, Jn_fd, rtol=1e-6, atol=1e-6 * np.max(np.abs(Jn)))
    # control (parameter) Jacobian: frequency [Hz], then per wing Φ, φ0 [rad], σ [-], η [rad]
    p0 = be.parameter_vector(k)
    steps = np.array([1e-5 * v.flap_frequency] + [1e-5] * 8)
    P = m.parameter_jacobian(k, vel)
    P_fd = _central_difference(lambda p: m.mean_wrench(be.kinematics_from_vector(p), vel), p0, steps)
    Pn, Pn_fd = P / ws[:, None], P_fd / ws[:, None]
    np.testing.assert_allclose(Pn, Pn_fd, rtol=1e-6, atol=1e-6 * np.max(np.abs(Pn)))
    assert P.shape == (6, len(be.PARAMETERS))


def test_parameter_vector_round_trip():
    k = asymmetric_kinematics(FRUIT_FLY)
    assert be.kinematics_from_vector(be.parameter_vector(k)) == k
    assert len(be.parameter_vector(k)) == len(be.PARAMETERS) == 9


def test_mean_lift_scales_with_the_square_of_stroke_speed():
    """At hover the lift is Σ ½ρ c r² φ̇² C_N(α) cos α: ∝ (Φn)² since α does not depend on Φ or n."""
    m = model("fruit_fly")
    k = kin.from_vehicle(FRUIT_FLY)
    z0 = m.mean_wrench(k)[2]
    k2 = kin.Kinematics.symmetric(1.3 * k.flap_frequency,
                                  kin.WingKinematics(0.8 * k.left.stroke_amplitude))
    assert m.mean_wrench(k2)[2] == pytest.approx(z0 * (1.3 * 0.8) ** 2, rel=1e-12)


def test_strips_grow_until_positive_areas_carry_the_moments():
    """A chord tilted toward the tip (r̂ = 0.5, 0.55, 0.6) cannot sit on four Gauss–Jacobi
    nodes with positive areas; the strips grow until it can, and the moments stay exact."""
    from dataclasses import replace

    v = replace(load_vehicle("bumblebee"), r1=0.5, r2=0.55, r3=0.6)
    s = be.strips(v, 4)
    assert len(s.radii) > 4 and np.all(s.areas > 0)
    for k, r in ((1, v.r1), (2, v.r2), (3, v.r3)):
        assert s.moment_radius(k, v.wing_length) == pytest.approx(r, rel=1e-10)
    # and the hover derivatives do not depend on how many strips it took
    J = be.BladeElementModel(v, n_strips=4, points_per_halfstroke=12).stability_jacobian(kin.from_vehicle(v))
    J8 = be.BladeElementModel(v, n_strips=8, points_per_halfstroke=12).stability_jacobian(kin.from_vehicle(v))
    np.testing.assert_allclose(J, J8, rtol=1e-9, atol=1e-12 * np.abs(J).max())


def _jacobi_nodes(v, n):
    """The strip solver's nodes and weights for ``v`` at ``n`` nodes (as in :func:`be.strips`)."""
    from scipy import special

    p, q = strips_mod._beta_fit(v.r1, v.r2)
    x, w = special.roots_jacobi(n, q - 1.0, p - 1.0)
    return 0.5 * (1.0 + x), w


def test_the_strip_solver_accepts_moments_to_their_rounding_level():
    """The stalk-eyed fly on 20 nodes: Newton ends a few 1e-16 from the moments with some
    scipy releases' Gauss–Jacobi nodes and stalled at 1e-9 with an absolute tolerance; 19,
    20 and 21 nodes give the same tilt to 1e-8."""
    v = load_vehicle("stalk_eyed_fly")
    target = np.array([v.r1, v.r2**2, v.r3**3])
    tilts = {n: strips_mod._tilt(*_jacobi_nodes(v, n), target)[0] for n in (19, 20, 21)}
    np.testing.assert_allclose(tilts[20], tilts[19], rtol=1e-8)
    np.testing.assert_allclose(tilts[20], tilts[21], rtol=1e-8)
    assert len(be.strips(v, 20).radii) == 20


@pytest.mark.parametrize("target", [(0.5, 0.2, 0.1),      # r2² < r1²: a negative variance
                                    (0.97, 0.95, 0.93)])  # beyond the outermost node
def test_the_strip_solver_refuses_moments_that_cannot_be_carried(target):
    nodes, weights = _jacobi_nodes(FRUIT_FLY, 6)
    with pytest.raises(ArgumentError, match="no positive chord distribution on 6 nodes"):
        strips_mod._tilt(nodes, weights, np.array(target))


def test_too_few_nodes_for_the_stalk_eyed_fly_are_refused():
    """Five nodes truly cannot carry the stalk-eyed fly's moments (λ runs off); strips() then takes six."""
    v = load_vehicle("stalk_eyed_fly")
    with pytest.raises(ArgumentError, match="on 5 nodes"):
        strips_mod._tilt(*_jacobi_nodes(v, 5), np.array([v.r1, v.r2**2, v.r3**3]))
    assert len(be.strips(v, 5).radii) == 6
