"""Floquet analysis of the periodic hover (mavctl.floquet).

Known linear time-periodic systems first (a Meissner equation whose monodromy is a
product of matrix exponentials, a damped Mathieu equation against a tight scipy
integration), then the vehicles: exact monodromy = finite differences, convergence in
the in-beat steps, the period-compression limit, the matching and the validity verdict.
"""

import json
import math

import casadi as ca
import numpy as np
import pytest
import scipy.linalg
from scipy.integrate import solve_ivp

from conftest import SPECIES
from mavctl import floquet as fq
from mavctl import periodic as per
from mavctl.plant import kinematic_parameters
from mavctl.scales import state_scales
from mavctl.signals import MODE_NAMES

NO_WIND = np.zeros(3)


@pytest.fixture(scope="module")
def analysis(plants):
    """``analysis(species, steps=None)``: the Floquet analysis, cached per species and steps."""
    cache = {}

    def get(species, steps=None):
        if (species, steps) not in cache:
            cache[(species, steps)] = fq.floquet_analysis(plants(species), steps_per_beat=steps)
        return cache[(species, steps)]

    return get


# -- known linear time-periodic systems ---------------------------------------------------

def meissner(a, b, zeta):
    """ẍ + 2ζẋ + (a ± b) x = 0, + on the first half of the beat: piecewise constant."""
    A1 = np.array([[0.0, 1.0], [-(a + b), -2 * zeta]])
    A2 = np.array([[0.0, 1.0], [-(a - b), -2 * zeta]])

    def rhs(x, t):
        k = ca.if_else(t < 0.5, a + b, a - b)
        return ca.vertcat(x[1], -k * x[0] - 2 * zeta * x[1])

    return A1, A2, rhs


@pytest.mark.parametrize("a, b", [(40.0, 10.0), (10.0, 30.0), (25.0, 60.0)])
def test_meissner_multipliers_are_the_product_of_matrix_exponentials(a, b):
    """Exact monodromy expm(A2/2n)·expm(A1/2n): the switch on a step boundary, taken one-sided.
    (At the boundary itself, as the resolved model integrates, the error is first order.)"""
    n, zeta = 2.0, 0.3
    A1, A2, rhs = meissner(a, b, zeta)
    exact = scipy.linalg.expm(A2 / (2 * n)) @ scipy.linalg.expm(A1 / (2 * n))
    system = fq.PeriodicSystem(rhs=rhs, n_states=2, frequency=n, steps_per_beat=400, one_sided=True)
    M = system.monodromy(np.zeros(2))
    np.testing.assert_allclose(M, exact, rtol=0, atol=1e-9 * np.abs(exact).max())
    mu = np.sort_complex(np.linalg.eigvals(M))
    np.testing.assert_allclose(mu, np.sort_complex(np.linalg.eigvals(exact)), atol=1e-9)
    # Liouville: the product of the multipliers is exp(trace·T)
    assert np.prod(mu).real == pytest.approx(math.exp(-2 * zeta / n), rel=1e-9)
    on_node = fq.PeriodicSystem(rhs=rhs, n_states=2, frequency=n, steps_per_beat=400).monodromy(np.zeros(2))
    assert np.max(np.abs(on_node - exact)) > 1e3 * np.max(np.abs(M - exact))


@pytest.mark.parametrize("delta, eps", [(0.8, 0.3), (0.25, 0.2)])
def test_damped_mathieu_multipliers_match_a_tight_integration(delta, eps):
    """ẍ + 2ζẋ + ω²(δ + ε cos 2πt̂) x = 0 against scipy (DOP853, rtol 1e-13); δ = 1/4 sits in
    the first instability tongue (a real multiplier above 1), δ = 0.8 does not."""
    n, zeta = 3.0, 0.05
    w2 = (2 * math.pi * n) ** 2

    def rhs(x, t):
        return ca.vertcat(x[1], -w2 * (delta + eps * ca.cos(2 * math.pi * t)) * x[0] - 2 * zeta * x[1])

    def f(t, x):
        return [x[1], -w2 * (delta + eps * math.cos(2 * math.pi * n * t)) * x[0] - 2 * zeta * x[1]]

    ref = np.column_stack([solve_ivp(f, (0, 1 / n), e, method="DOP853", rtol=1e-13, atol=1e-14).y[:, -1]
                           for e in np.eye(2)])
    M = fq.PeriodicSystem(rhs=rhs, n_states=2, frequency=n, steps_per_beat=400).monodromy(np.zeros(2))
    np.testing.assert_allclose(M, ref, rtol=0, atol=1e-8 * np.abs(ref).max())
    np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(M)), np.sort_complex(np.linalg.eigvals(ref)),
                               rtol=1e-8)
    mu = np.linalg.eigvals(M)
    if delta == 0.25:
        assert np.max(np.abs(mu)) > 1.1 and np.all(np.abs(mu.imag) < 1e-12)   # parametric resonance
    else:
        assert np.max(np.abs(mu)) < 1


def test_exponent_branch_follows_the_reference():
    n = 10.0
    lam = complex(-1.0, 2 * math.pi * n * 0.9)   # beyond the principal branch
    mu = np.exp(lam / n)
    assert fq.exponent(mu, n).imag == pytest.approx(-2 * math.pi * n * 0.1)
    assert fq.exponent(mu, n, reference=lam) == pytest.approx(lam)


# -- the vehicles ---------------------------------------------------------------------------

def test_periodic_system_is_the_resolved_beat(plants):
    """The generic periodic form at factor 1 reproduces ResolvedDynamics.beat."""
    plant = plants("fruit_fly")
    d = per.resolved_dynamics(plant)
    p = plant.trim_params
    system = fq.PeriodicSystem(rhs=lambda x, t, half: d.rhs_on_halfstroke(x, t, half, p, NO_WIND), n_states=12,
                               frequency=plant.flap_frequency, steps_per_beat=d.steps_per_beat, halfstroke=True)
    x = np.array([0.01, 0.002, -0.003, 0.5, 6.0, -0.4, 0.01, -0.008, 0.0, 0.0, 0.0, 0.0])
    a = np.array(system.beat(x)).ravel()
    b = np.array(d.beat(x, p, NO_WIND)[0]).ravel()
    np.testing.assert_allclose(a, b, rtol=1e-13, atol=1e-15)


@pytest.mark.parametrize("species", ["fruit_fly", "hawkmoth"])
def test_exact_monodromy_equals_finite_differences(species, plants, analysis):
    """Φ from CasADi's sensitivities = central differences of the one-beat map (scaled, 1e-6);
    Γ likewise for the inputs whose map is smooth at trim (see test_periodic.HOLD_INPUTS)."""
    plant, fa = plants(species), analysis(species)
    pt = fa.periodic_trim
    d = per.resolved_dynamics(plant, fa.steps_per_beat)
    s = state_scales(plant.vehicle, plant.flap_frequency)
    s[9:] = plant.vehicle.wing_length

    def F(x, u=np.zeros(len(plant.inputs))):
        return np.array(d.beat(x, kinematic_parameters(pt.params, plant.inputs, u), NO_WIND)[0]).ravel()

    h = 1e-6
    fd = np.column_stack([(F(pt.orbit_state + h * s[j] * e) - F(pt.orbit_state - h * s[j] * e)) / (2 * h * s[j])
                          for j, e in enumerate(np.eye(12))])
    T = np.diag(1 / s)
    np.testing.assert_allclose(T @ fa.monodromy @ np.linalg.inv(T), T @ fd @ np.linalg.inv(T), rtol=0, atol=1e-6)
    Phi, Gamma, dt = fq.floquet_plant(plant, steps_per_beat=fa.steps_per_beat, periodic=pt)
    np.testing.assert_array_equal(Phi, fa.monodromy)
    assert dt == pytest.approx(1 / plant.flap_frequency) and Gamma.shape == (12, len(plant.inputs))
    for j, name in enumerate(plant.inputs[:3]):
        du = np.zeros(len(plant.inputs))
        du[j] = 1e-7
        col = (F(pt.orbit_state, du) - F(pt.orbit_state, -du)) / 2e-7
        np.testing.assert_allclose(T @ Gamma[:, j], T @ col, rtol=0, atol=1e-6, err_msg=name)


@pytest.mark.parametrize("species", SPECIES)
def test_modes_are_matched_one_to_one_with_paper_numbers(species, analysis):
    fa = analysis(species)
    assert [m.number for m in fa.modes] == [1, 2, 3, 4, 5, 6]
    assert [m.name for m in fa.modes] == [MODE_NAMES[k] for k in range(1, 7)]
    for m in fa.modes:
        assert m.overlap > 0.8, m.label
        assert m.stable == (abs(m.multiplier) < 1) == (m.exponent.real < 0)
        assert m.exponent == pytest.approx(fa.flap_frequency * np.log(m.multiplier), abs=1e-9 * abs(m.exponent))
        assert m.speed == pytest.approx(abs(m.averaged_eigenvalue) / fa.flap_frequency)
        assert (m.exponent.imag > 0) == (m.averaged_eigenvalue.imag > 0)
    # the oscillations stay oscillations, the subsidences real multipliers in (0, 1)
    for k in (1, 3, 4, 6):
        mu = fa.mode(k).multiplier
        assert mu.imag == 0 and 0 < mu.real < 1
    np.testing.assert_allclose(fa.neutral_multipliers, 1.0, atol=1e-12)
    body = np.sort_complex(fa.multipliers)
    assert np.sum(np.abs(body - 1) < 1e-12) == 4


@pytest.mark.parametrize("species", SPECIES)
def test_exponents_converge_when_the_steps_are_doubled(species, analysis):
    """36 → 72 RK4 steps per beat moves every exponent by < 0.1 % (hawkmoth, the worst: 0.055 %)."""
    coarse, fine = analysis(species), analysis(species, 2 * fq.FLOQUET_STEPS_PER_BEAT)
    for a, b in zip(coarse.modes, fine.modes):
        assert a.number == b.number
        assert abs(a.exponent - b.exponent) < 1e-3 * abs(b.exponent), a.label


def test_period_compression_approaches_the_averaged_eigenvalues_like_one_over_k(plants):
    """The same in-beat wrench swept k times faster (same cycle average, same averaged A):
    the exponents approach the averaged eigenvalues, the gap halving as k doubles."""
    plant = plants("hawkmoth")
    gap = {}
    for k in (1, 4, 8, 16):
        modes = fq.compressed_analysis(plant, k, steps_per_beat=18)
        assert [m.number for m in modes] == [1, 2, 3, 4, 5, 6]
        gap[k] = max(abs(m.exponent - m.averaged_eigenvalue) for m in modes)
    assert gap[16] < gap[1] / 16
    assert 1.8 < gap[4] / gap[8] < 2.2 and 1.8 < gap[8] / gap[16] < 2.2
    # 16 times faster, the hawkmoth's lateral oscillation is within 10 % of the averaged one
    assert modes[4].number == 5 and modes[4].relative_difference < 0.1


def test_hawkmoth_averaging_is_not_valid(analysis):
    """The averaged model calls the lateral oscillation unstable, the resolved one stable."""
    fa = analysis("hawkmoth")
    m5 = fa.mode(5)
    assert m5.stable != m5.averaged_stable
    assert m5.averaged_eigenvalue.real > 0 and m5.exponent.real < 0
    assert not fa.averaging_valid
    lines = [w for w in fa.warnings if "mode 5 (lateral oscillation)" in w]
    assert len(lines) == 1
    line = lines[0]
    assert "disagree on stability" in line and "trust the resolved fidelity" in line
    assert f"{m5.averaged_nondimensional.real:.4g}" in line and f"{m5.exponent_nondimensional.real:.4g}" in line
    assert "\n" not in line


@pytest.mark.parametrize("species", ["stalk_eyed_fly", "bumblebee"])
def test_averaging_is_valid_for_the_stalk_eyed_fly_and_the_bumblebee(species, analysis):
    fa = analysis(species)
    assert fa.averaging_valid and fa.warnings == []
    assert all(m.agrees and m.relative_difference <= fq.VALIDITY_THRESHOLD for m in fa.modes)


def test_fruit_fly_lateral_oscillation_beyond_the_threshold(analysis):
    """Stable/unstable verdicts agree, but mode 5 moves by more than 10 %: one warning."""
    fa = analysis("fruit_fly")
    assert all(m.agrees for m in fa.modes)
    assert fa.mode(5).relative_difference > fq.VALIDITY_THRESHOLD
    assert [w.split(":")[1].strip() for w in fa.warnings] == ["mode 5 (lateral oscillation)"]


def test_a_looser_threshold_accepts_the_fruit_fly(plants, analysis):
    fa = analysis("fruit_fly")
    loose = fq.floquet_analysis(plants("fruit_fly"), periodic=fa.periodic_trim, threshold=0.2)
    assert loose.averaging_valid and loose.warnings == []
    np.testing.assert_array_equal(loose.monodromy, fa.monodromy)


def test_to_dict_has_the_issue_keys(analysis):
    d = analysis("hawkmoth").to_dict()
    json.dumps(d)
    assert {"periodic_trim", "floquet", "averaging_valid"} <= set(d)
    assert d["averaging_valid"] is False
    assert {"variable", "value", "residual", "peak_to_peak"} <= set(d["periodic_trim"])
    row = d["floquet"][4]
    assert row["number"] == 5 and row["stable"] is True and row["agrees"] is False
    assert {"multiplier", "exponent", "exponent_nondimensional", "averaged_eigenvalue", "relative_difference",
            "speed"} <= set(row)


@pytest.mark.parametrize("species", SPECIES)
def test_floquet_plant_admits_a_stabilising_gain(species, plants, analysis):
    """A discrete LQR on (Φ, Γ) with all four inputs: stable on the monodromy plant."""
    plant = plants(species)
    pt = analysis(species).periodic_trim
    Phi, Gamma, dt = fq.floquet_plant(plant, periodic=pt)
    Q = np.diag(1.0 / state_scales(plant.vehicle, plant.flap_frequency) ** 2)
    R = np.diag(1.0 / (plant.limits.upper - plant.limits.lower) ** 2)
    X = scipy.linalg.solve_discrete_are(Phi, Gamma, Q, R)
    K = np.linalg.solve(R + Gamma.T @ X @ Gamma, Gamma.T @ X @ Phi)
    assert np.max(np.abs(np.linalg.eigvals(Phi - Gamma @ K))) < 1
    assert dt == pytest.approx(1 / pt.flap_frequency)
