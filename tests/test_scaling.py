"""The paper's scaling statements, over batches of designs (Cheng & Deng 2011, §V–VI).

- at fixed morphology and stroke, every damping derivative is ∝ n (the stroke rate is);
- the nondimensional derivatives do not depend on n (the scales take n out exactly);
- at fixed n the forward damping X_u (and M_u = l1·X_u) grows with Φ as Φ·⟨C_D cos²φ |φ̂'|⟩,
  which peaks near Φ ≈ 125° (η = 60°, σ = 0.5; the README's "How the results compare").
"""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import minimize_scalar

from mavctl import batch
from mavctl import closed_form as cf
from mavctl import coefficients as coef
from mavctl.vehicle import load_vehicle

from conftest import SPECIES

X_U, M_U = cf.DERIVATIVE_NAMES.index("X_u"), cf.DERIVATIVE_NAMES.index("M_u")


def _at_frequencies(name, factors):
    v = load_vehicle(name)
    d = batch.Designs.from_vehicle(v, flap_frequency=v.flap_frequency * np.asarray(factors))
    return d, batch.damping(d)


@settings(max_examples=20, deadline=None)
@given(name=st.sampled_from(SPECIES), factors=st.lists(st.floats(0.05, 20.0), min_size=2, max_size=8))
def test_derivatives_are_proportional_to_flap_frequency(name, factors):
    d, D = _at_frequencies(name, factors)
    ratio = D / D[:1]
    assert np.allclose(ratio, (d.flap_frequency / d.flap_frequency[0])[:, None], rtol=1e-12, atol=0)


@settings(max_examples=20, deadline=None)
@given(name=st.sampled_from(SPECIES), factors=st.lists(st.floats(0.05, 20.0), min_size=2, max_size=8))
def test_nondimensional_derivatives_do_not_depend_on_flap_frequency(name, factors):
    d, D = _at_frequencies(name, factors)
    nd = D / batch.reference_scales(d)
    assert np.allclose(nd, nd[:1], rtol=1e-12, atol=0)


def test_a_wrong_scale_would_fail():
    """The check above can fail: dividing by ρU²Rc̄ (no 1/n) leaves n in the rate derivatives."""
    d, D = _at_frequencies("fruit_fly", [1.0, 2.0])
    wrong = D / (batch.reference_scales(d) * d.flap_frequency[:, None] ** np.array([0, 0, 0, 1, 0, 1, 0, 1]))
    assert not np.allclose(wrong, wrong[:1], rtol=1e-12, atol=0)


def _forward_damping_shape(phi: float) -> float:
    """Φ·⟨C_D(α) cos²φ |sin θ|⟩ over θ (σ = 0.5, η = 60°): X_u up to Φ-free factors."""
    x, w = np.polynomial.legendre.leggauss(100)
    theta = np.concatenate([0.5 * math.pi * (x + 1.0), math.pi + 0.5 * math.pi * (x + 1.0)])  # per half-stroke
    w = np.concatenate([w, w])
    alpha = 0.5 * math.pi - math.radians(60) * np.abs(np.sin(theta))
    return phi * float(np.dot(w, coef.drag_coefficient(alpha) * np.cos(0.5 * phi * np.cos(theta)) ** 2
                              * np.abs(np.sin(theta))))


@pytest.mark.parametrize("name", SPECIES)
def test_forward_damping_peaks_near_125_degrees(name):
    v = load_vehicle(name)
    phi = np.radians(np.linspace(60.0, 180.0, 1201))
    d = batch.Designs.from_vehicle(v, stroke_amplitude=phi)
    D = batch.damping(d)
    peak_xu, peak_mu = phi[np.argmax(np.abs(D[:, X_U]))], phi[np.argmax(np.abs(D[:, M_U]))]
    assert peak_xu == peak_mu
    # the same peak as the Φ-dependence alone, found by an optimiser
    best = minimize_scalar(lambda p: -_forward_damping_shape(p), bounds=(1.5, 3.1), method="bounded",
                           options={"xatol": 1e-8}).x
    assert abs(peak_xu - best) <= math.radians(0.1) + 1e-12
    assert 120.0 <= math.degrees(peak_xu) <= 130.0
    # and X_u really falls beyond it (the curve has a maximum inside the range)
    assert abs(D[-1, X_U]) < abs(D[:, X_U]).max() and abs(D[0, X_U]) < abs(D[:, X_U]).max()
