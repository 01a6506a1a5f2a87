"""Frequency-domain evidence (mavctl.frequency): identities, eigenvalues, singular values, integrators, plots."""

import dataclasses
import math

import control
import matplotlib
import numpy as np
import pytest

from mavctl.controllers import design_for, load_spec
from mavctl.frequency import default_omega, format_frequency, frequency_evidence, loop_systems, plot_frequency
from mavctl.margins import loop_margins
from mavctl.signals import STATE_INDEX

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def _spec(**changes):
    return dataclasses.replace(load_spec("lqr"), **changes)


@pytest.fixture(scope="module")
def lqr():
    return design_for("fruit_fly", "lqr")


@pytest.fixture(scope="module")
def lqr_continuous():
    return design_for("fruit_fly", _spec(time="continuous"))


@pytest.fixture(scope="module")
def lqr_no_integrator():
    return design_for("fruit_fly", _spec(integral_action=False))


@pytest.fixture(scope="module")
def evidence(lqr):
    return frequency_evidence(lqr)


def _response(sys, omega):
    return np.asarray(control.frequency_response(sys, omega).complex)


@pytest.mark.parametrize("which", ["lqr", "lqr_continuous"])
def test_S_plus_T_is_identity(which, request):
    c = request.getfixturevalue(which)
    sys = loop_systems(c)
    w = default_omega(c, points=7)
    for side, n in (("i", len(c.inputs)), ("o", 12)):
        total = _response(sys[f"S_{side}"], w) + _response(sys[f"T_{side}"], w)
        for k in range(len(w)):
            np.testing.assert_allclose(total[:, :, k], np.eye(n), atol=1e-9)


@pytest.mark.parametrize("which", ["lqr", "lqr_continuous"])
def test_feedback_has_the_controllers_eigenvalues(which, request):
    c = request.getfixturevalue(which)
    poles = np.sort_complex(np.asarray(loop_systems(c)["closed"].poles()))
    want = np.sort_complex(np.asarray(c.closed_loop_eigenvalues))
    assert len(poles) == len(want)
    scale = 1.0 if c.dt is not None else max(1.0, float(np.max(np.abs(want))))
    np.testing.assert_allclose(poles, want, atol=1e-6 * scale)


@pytest.mark.parametrize("which", ["lqr", "lqr_continuous"])
def test_singular_values_equal_numpy_svd(which, request):
    """σ(S_i), σ(T_i) from python-control equal the SVD of K(zI − A)⁻¹B built here with numpy."""
    c = request.getfixturevalue(which)
    w = default_omega(c, points=5)
    ev = frequency_evidence(c, omega=w)
    A, B, dt = c.design_model()
    K = np.asarray(c.K)
    for k, omega in enumerate(w):
        z = np.exp(1j * omega * dt) if dt is not None else 1j * omega
        L = K @ np.linalg.solve(z * np.eye(len(A)) - A, B)
        S = np.linalg.inv(np.eye(len(L)) + L)
        np.testing.assert_allclose(ev.sigma_S_input[k], np.linalg.svd(S, compute_uv=False), rtol=1e-7, atol=1e-12)
        np.testing.assert_allclose(ev.sigma_T_input[k], np.linalg.svd(L @ S, compute_uv=False), rtol=1e-7, atol=1e-12)


def test_integrators_reject_at_zero_frequency(lqr, lqr_no_integrator):
    """|S_o(j0)| → 0 in the integrated channels (x, y, z rows) with integral action, not without."""
    pos = [STATE_INDEX[s] for s in "xyz"]
    w = np.array([1e-6, 1e-5]) * lqr.plant.flap_frequency

    def rows(c):
        S = _response(loop_systems(c)["S_o"], w)
        return [np.linalg.norm(S[pos, :, k], 2) for k in range(len(w))]

    with_int, without = rows(lqr), rows(lqr_no_integrator)
    assert with_int[0] < 1e-4 and with_int[0] < 0.2 * with_int[1]      # ∝ ω
    assert without[0] > 1e-2 and without[0] == pytest.approx(without[1], rel=1e-2)


def test_bandwidth_is_where_S_crosses_minus_3dB(lqr, evidence):
    assert evidence.bandwidth_from == "S" and evidence.bandwidth == evidence.bandwidth_S
    S = _response(loop_systems(lqr)["S_i"], [0.999 * evidence.bandwidth, evidence.bandwidth])
    sv = [np.linalg.svd(S[:, :, k], compute_uv=False)[0] for k in range(2)]
    assert sv[0] < 1 / math.sqrt(2) < sv[1] * 1.01
    below = evidence.omega < evidence.bandwidth
    assert np.all(evidence.sigma_S_input[below, 0] < 1 / math.sqrt(2))


def test_margins_are_loop_margins(lqr, evidence):
    assert evidence.margins.to_dict() == loop_margins(lqr).to_dict()
    assert set(evidence.loops) == set(lqr.inputs)


def test_loop_at_a_time_bode_matches_numpy(lqr, evidence):
    A, B, dt = lqr.design_model()
    K = np.asarray(lqr.K)
    j, k = 2, 100
    others = [i for i in range(B.shape[1]) if i != j]
    z = np.exp(1j * evidence.omega[k] * dt)
    Lj = K[j] @ np.linalg.solve(z * np.eye(len(A)) - A + B[:, others] @ K[others], B[:, j])
    assert evidence.loops[lqr.inputs[j]].magnitude[k] == pytest.approx(abs(Lj), rel=1e-8)


def test_to_dict_and_text(evidence):
    d = evidence.to_dict()
    assert d["domain"] == "z" and len(d["sigma_S_input"]) == len(d["omega_rad_per_s"])
    assert d["bandwidth_from"] == "S"
    text = format_frequency(evidence)
    assert f"{evidence.bandwidth:.4g} rad/s (from S)" in text
    assert f"disk margin {evidence.margins.disk_margin:.4g}" in text


def test_plot_draws_into_an_agg_figure(evidence):
    fig, (a, b, c) = plt.subplots(3, 1)
    plot_frequency(evidence, a, b, c)
    fig.canvas.draw()
    assert len(a.lines) >= 4 and len(b.lines) == len(evidence.loops) + 1 and len(c.lines) == len(evidence.loops)
    plt.close(fig)


def test_loop_transfer_singular_values(lqr, evidence):
    """σ(L_i) is K(zI − A)⁻¹B's; L_o = (zI − A)⁻¹BK has rank m (at most m nonzero singular values)."""
    m = len(lqr.inputs)
    assert evidence.sigma_L_input.shape == (len(evidence.omega), m)
    assert np.all(evidence.sigma_L_output[:, m:] < 1e-8 * evidence.sigma_L_output[:, :1])
    A, B, dt = lqr.design_model()
    k = 50
    z = np.exp(1j * evidence.omega[k] * dt)
    L = np.asarray(lqr.K) @ np.linalg.solve(z * np.eye(len(A)) - A, B)
    np.testing.assert_allclose(evidence.sigma_L_input[k], np.linalg.svd(L, compute_uv=False), rtol=1e-7)


def test_mpc_evidence_is_of_its_unconstrained_gain():
    """MPC's own as_iosystem solves the QP (nonlinear): the evidence uses its linear gain."""
    mpc = design_for("fruit_fly", "mpc")
    poles = np.sort_complex(np.asarray(loop_systems(mpc)["closed"].poles()))
    np.testing.assert_allclose(poles, np.sort_complex(np.asarray(mpc.closed_loop_eigenvalues)), atol=1e-9)
    ev = frequency_evidence(mpc, omega=default_omega(mpc, points=20))
    assert ev.dt == mpc.dt and math.isfinite(ev.bandwidth)
