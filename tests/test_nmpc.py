"""Nonlinear MPC (mavctl.controllers.nmpc) on the nonlinear averaged 6-DOF model.

The assertions are invariants, not stored output: closed-loop convergence on the plant's
own nonlinear averaged model, the input bounds, NMPC = LQR of the same linearization up to
a difference that is second order in the state, one optimum whatever the NLP solver, the
fallback when a solve fails, and determinism after ``reset()``.  Each vehicle's plant and
default NMPC are built once (module scope, ~1.5 s per vehicle).
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from mavctl.controllers import design
from mavctl.controllers.base import bryson_weights
from mavctl.controllers.nmpc import NMPCController, design_nmpc, quadratic_wrench
from mavctl.controllers.spec import load_spec
from mavctl.dynamics import AveragedDynamics
from mavctl.errors import SpecFileError
from mavctl.plant import build_plant, kinematic_parameters
from mavctl.signals import STATES

from conftest import SPECIES

I_PHI, I_THETA = STATES.index("phi_b"), STATES.index("theta_b")


def _with(spec, **nmpc):
    return dataclasses.replace(spec, nmpc=dataclasses.replace(spec.nmpc, **nmpc))


@pytest.fixture(scope="module")
def spec():
    return load_spec("nmpc")


@pytest.fixture(scope="module")
def plants(plants, spec):
    """The session's plants (conftest) on the spec's design model, by species."""
    return {s: plants(s, spec.design_model) for s in SPECIES}


@pytest.fixture(scope="module")
def controllers(plants, spec):
    return {s: design(plants[s], spec) for s in SPECIES}


def _bryson_scales(plant, spec):
    Q, _R = bryson_weights(plant, spec)
    return 1.0 / np.sqrt(np.diag(Q))


def _simulate(controller, x0, beats):
    """Closed loop on the plant's nonlinear averaged model; states (beats + 1, 12) and inputs (beats, m)."""
    plant = controller.plant
    beat = AveragedDynamics(plant.model).beat
    controller.reset()
    xs, us = [np.asarray(x0, float)], []
    for _ in range(beats):
        u = controller.step(xs[-1])
        us.append(u)
        xs.append(np.array(beat(xs[-1], kinematic_parameters(plant.trim_params, plant.inputs, u), np.zeros(3))).ravel())
    return np.array(xs), np.array(us)


# -- design -------------------------------------------------------------------------------

@pytest.mark.parametrize("species", SPECIES)
def test_design_reports_the_lqr_of_its_linearization(controllers, species):
    c = controllers[species]
    assert isinstance(c, NMPCController) and c.kind == "nmpc"
    assert c.stable and np.all(np.abs(c.closed_loop_eigenvalues) < 1)
    d = json.loads(json.dumps(c.to_dict()))      # what `mavctl design PLANT nmpc --json` prints
    assert d["type"] == "nmpc" and d["stable"] is True and d["eigenvalue_plane"] == "z"
    assert np.array(d["K"]).shape == (len(c.inputs), 15)
    A, B = c.prediction.linearize()
    n = A.shape[0]
    Aa = np.block([[A, np.zeros((n, 3))], [c.dt * np.eye(3, n, 9), np.eye(3)]])
    Ba = np.vstack([B, np.zeros((3, B.shape[1]))])
    cl = np.linalg.eigvals(Aa - Ba @ c.K)
    assert np.allclose(np.sort_complex(cl), np.sort_complex(c.closed_loop_eigenvalues), atol=1e-9)


@pytest.mark.parametrize("species", SPECIES)
def test_linearized_prediction_model_is_the_zoh_of_the_blade_element_plant(plants, controllers, species):
    """Quadratic wrench (exact J at hover) + exponential Euler (exact on linear systems)."""
    plant = plants[species]
    be_plant = build_plant(species, method="blade-element", model=plant.model, trim=plant.trim)
    sysd = be_plant.discrete()
    A, B = controllers[species].prediction.linearize()
    assert np.allclose(A, np.asarray(sysd.A), rtol=1e-8, atol=1e-10 * np.abs(sysd.A).max())
    assert np.allclose(B, np.asarray(sysd.B), rtol=1e-8, atol=1e-10 * np.abs(sysd.B).max())


def test_quadratic_wrench_is_second_order_accurate(plants):
    """Error of the Taylor model shrinks 8x when the perturbation halves (third order)."""
    plant = plants["fruit_fly"]
    q = quadratic_wrench(plant)
    U, n = plant.vehicle.mean_flapping_speed, plant.flap_frequency
    half = 0.5 * (plant.limits.upper - plant.limits.lower)
    z = np.concatenate([[0.05 * U, -0.03 * U, 0.04 * U, 0.02 * n, -0.03 * n, 0.01 * n], 0.2 * half])
    errors = []
    for s in (1.0, 0.5):
        exact = np.array(plant.model.averaged(s * z[:6], kinematic_parameters(plant.trim_params, plant.inputs,
                                                                            s * z[6:]))).ravel()
        errors.append(np.abs(q(s * z[:6], s * z[6:]) - exact).max())
    assert 5.0 < errors[0] / errors[1] < 11.0
    assert np.allclose(q(np.zeros(6), np.zeros(len(plant.inputs))), [0, 0, plant.vehicle.weight, 0, 0, 0],
                       atol=1e-9 * plant.vehicle.weight)


# -- closed loop --------------------------------------------------------------------------

@pytest.mark.parametrize("species", SPECIES)
def test_closed_loop_converges_on_the_nonlinear_averaged_model(controllers, spec, species):
    c = controllers[species]
    x0 = np.zeros(len(STATES))
    x0[I_PHI] = x0[I_THETA] = 0.1
    xs, us = _simulate(c, x0, 250)                # the weak position integral takes its last percents slowly
    scale = _bryson_scales(c.plant, spec)[:len(STATES)]
    e = np.abs(xs / scale).max(axis=1)            # largest state error in Bryson units
    assert np.all(np.isfinite(xs))
    assert e[-1] < 0.02 * e[0]
    assert e[-20:].max() < 0.05 * e[0]
    assert c.info["fallbacks"] == 0 and c.info["solves"] == 250
    lim = c.plant.limits
    assert np.all(us >= lim.lower) and np.all(us <= lim.upper)


def test_input_bounds_hold_when_the_unconstrained_law_saturates(controllers):
    c = controllers["fruit_fly"]
    x0 = np.zeros(len(STATES))
    x0[I_PHI], x0[I_THETA] = 0.3, -0.3
    x0[0] = x0[1] = 0.3 * c.plant.vehicle.mean_flapping_speed
    lim = c.plant.limits
    c.reset()
    u = c.step(x0)
    u_lqr = -c.K @ np.concatenate([x0, np.zeros(3)])
    assert np.any((u_lqr > lim.upper) | (u_lqr < lim.lower))        # the LQR would saturate
    assert np.all(u >= lim.lower) and np.all(u <= lim.upper)
    assert np.any(np.isclose(u, lim.upper, rtol=1e-6) | np.isclose(u, lim.lower, rtol=1e-6))
    xs, us = _simulate(c, x0, 150)
    saturated = np.any(np.isclose(us, lim.upper, rtol=1e-6) | np.isclose(us, lim.lower, rtol=1e-6), axis=1)
    assert saturated.sum() >= 10
    assert np.all(us >= lim.lower) and np.all(us <= lim.upper)
    assert c.info["fallbacks"] == 0
    assert max(abs(xs[-1, I_PHI]), abs(xs[-1, I_THETA])) < 0.01


def test_rate_limits_hold_when_asked_for(plants, spec):
    """rate_limits = true: |u_k − u_{k−1}| ≤ rate · dt from trim on (u_{−1} = 0), and binding here."""
    c = design_nmpc(plants["fruit_fly"], _with(spec, rate_limits=True))
    x0 = np.zeros(len(STATES))
    x0[I_PHI], x0[I_THETA] = 0.3, -0.3
    x0[0] = x0[1] = 0.3 * c.plant.vehicle.mean_flapping_speed
    xs, us = _simulate(c, x0, 150)
    step = c.plant.limits.per_beat(c.dt)
    du = np.abs(np.diff(np.vstack([np.zeros(len(c.inputs)), us]), axis=0))
    assert np.all(du <= step * (1 + 1e-9))
    assert np.any(du >= step * (1 - 1e-6))
    lim = c.plant.limits
    assert np.all(us >= lim.lower) and np.all(us <= lim.upper)
    assert c.info["fallbacks"] == 0
    assert max(abs(xs[-1, I_PHI]), abs(xs[-1, I_THETA])) < 0.01


# -- NMPC = LQR near hover ----------------------------------------------------------------

@pytest.mark.parametrize("species", SPECIES)
def test_first_input_is_the_lqr_input_for_small_perturbations(plants, controllers, spec, species):
    """Same Q, R and the Riccati terminal cost: with no bound active the NMPC differs from −K e
    only through the model's nonlinearity, so the relative difference is first order in the
    perturbation (0.04–0.9 per Bryson excursion for these vehicles, hawkmoth the largest).
    At 1e-3 of the Bryson excursions it is ≤ ~1e-3 — the tolerance — and it halves with the
    perturbation, which tells the nonlinearity from a solver or modelling error (those
    would not scale)."""
    c = controllers[species]
    scale = _bryson_scales(plants[species], spec)
    direction = np.zeros(15)
    direction[[I_PHI, I_THETA]] = 1.0
    direction[0], direction[4], direction[9] = 0.5, -0.5, 0.3
    rel = []
    for eps in (1e-3, 5e-4):
        e = eps * direction * scale
        c.reset()
        u = c.step(e[:len(STATES)])
        u_lqr = -c.K @ e
        rel.append(np.linalg.norm(u - u_lqr) / np.linalg.norm(u_lqr))
    assert rel[0] < 2e-3
    assert 1.8 < rel[0] / rel[1] < 2.2


# -- solvers ------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def converged(plants, spec):
    """The fruit fly's NMPC solved to convergence by sqpmethod (qrqp), ipopt and fatrop."""
    plant = plants["fruit_fly"]
    out = {"sqpmethod": design_nmpc(plant, _with(spec, qpsol="qrqp", max_iterations=50)),
           "ipopt": design_nmpc(plant, _with(spec, solver="ipopt", max_iterations=100))}
    import casadi
    if casadi.has_nlpsol("fatrop"):
        out["fatrop"] = design_nmpc(plant, _with(spec, solver="fatrop", max_iterations=100))
    return out


def test_solvers_agree_on_the_first_input(converged, controllers):
    """A perturbation where the nonlinearity matters (0.1 rad, 0.05 U: the optimum is 3 % from the LQR input)."""
    x0 = np.zeros(len(STATES))
    x0[I_PHI], x0[I_THETA] = 0.1, 0.1
    x0[0] = 0.05 * converged["ipopt"].plant.vehicle.mean_flapping_speed
    u = {}
    for name, c in converged.items():
        c.reset()
        u[name] = c.step(x0)
        assert c.info["fallbacks"] == 0, (name, c.info["last_status"])
    ref = u["sqpmethod"]
    for name, v in u.items():
        assert np.allclose(v, ref, rtol=1e-6, atol=1e-7 * np.abs(ref).max()), name
    # one real-time iteration from the cold start (the LQR rollout) lands near the optimum,
    # nearer than the LQR input, which is ~1e-2 (relative) away from it here
    rti = controllers["fruit_fly"]
    rti.reset()
    u_rti = rti.step(x0)
    u_lqr = -rti.K @ np.concatenate([x0, np.zeros(3)])
    d_lqr = np.linalg.norm(u_lqr - ref) / np.linalg.norm(ref)
    d_rti = np.linalg.norm(u_rti - ref) / np.linalg.norm(ref)
    assert d_lqr > 5e-3                            # the comparison is not trivial
    assert d_rti < 0.5 * d_lqr


def test_a_missing_solver_plugin_is_named(plants, spec, monkeypatch):
    import casadi
    monkeypatch.setattr(casadi, "has_nlpsol", lambda name: False)
    with pytest.raises(SpecFileError, match="fatrop"):
        design_nmpc(plants["fruit_fly"], _with(spec, solver="fatrop"))


def test_a_failed_solve_falls_back_to_the_clipped_lqr_law(plants, spec):
    """ipopt stopped after one interior-point iteration has no usable iterate."""
    c = design_nmpc(plants["fruit_fly"], _with(spec, solver="ipopt", max_iterations=1))
    x0 = np.zeros(len(STATES))
    x0[I_THETA] = 0.3
    u = c.step(x0)
    assert c.info["fallbacks"] == 1 and c.info["solves"] == 1
    assert c.info["last_status"] == "Maximum_Iterations_Exceeded"
    lim = c.plant.limits
    assert np.array_equal(u, np.clip(-c.K @ np.concatenate([x0, np.zeros(3)]), lim.lower, lim.upper))
    c.reset()
    assert c.info["fallbacks"] == 0 and c.info["solves"] == 0


def test_soft_attitude_bound_keeps_the_problem_feasible(plants, spec):
    """A start beyond a 5° bound: the slack absorbs it, the solve is used, the attitude shrinks."""
    c = design_nmpc(plants["bumblebee"], _with(spec, attitude_bound=np.radians(5)))
    x0 = np.zeros(len(STATES))
    x0[I_THETA] = 0.2
    xs, _us = _simulate(c, x0, 60)
    assert c.info["fallbacks"] == 0
    assert abs(xs[-1, I_THETA]) < 0.05


# -- internal state -----------------------------------------------------------------------

def test_reset_makes_runs_deterministic(controllers):
    c = controllers["hawkmoth"]
    x0 = np.zeros(len(STATES))
    x0[I_PHI], x0[I_THETA], x0[STATES.index("x")] = 0.1, -0.1, 0.5 * c.plant.vehicle.wing_length
    xs1, us1 = _simulate(c, x0, 30)
    xi = c._xi.copy()
    assert np.any(xi != 0)                         # the integrators ran
    xs2, us2 = _simulate(c, x0, 30)                # _simulate resets first
    assert np.array_equal(us1, us2) and np.array_equal(xs1, xs2)
    c.reset()
    assert np.all(c._xi == 0) and c.info["solves"] == 0 and c.solves == 0 and c.last_status is None


def test_iosystem_output_is_the_cold_started_step(controllers):
    """The NMPC as a python-control nlsys: a pure function whose output is the first
    (cold-started) step from the same integrators, and whose state update is step's."""
    c = controllers["fruit_fly"]
    law = c.as_iosystem()
    assert law.isdtime() and law.dt == c.dt and law.input_labels == list(STATES)
    assert law.output_labels == list(c.inputs) and law.nstates == (3 if c.integral else 0)
    x0 = np.zeros(len(STATES))
    x0[I_PHI], x0[I_THETA] = 0.05, -0.03
    s0 = np.zeros(law.nstates)
    u1, u2 = law.output(0, s0, x0), law.output(0, s0, x0)
    c.reset()
    assert np.array_equal(u1, u2) and c.solves == 0
    u = c.step(x0)
    np.testing.assert_array_equal(u1, u)
    np.testing.assert_allclose(law.dynamics(0, s0, x0), c._xi, rtol=1e-15)
    c.reset()


@pytest.mark.slow
def test_integral_action_removes_a_steady_wind_offset(controllers):
    """A steady headwind of 0.05 U: the position returns to the reference (integrators)."""
    c = controllers["bumblebee"]
    plant = c.plant
    beat = AveragedDynamics(plant.model).beat
    wind = np.array([0.05 * plant.vehicle.mean_flapping_speed, 0.0, 0.0])
    c.reset()
    x = np.zeros(len(STATES))
    xs = []
    for _ in range(600):
        u = c.step(x)
        x = np.array(beat(x, kinematic_parameters(plant.trim_params, plant.inputs, u), wind)).ravel()
        xs.append(x)
    xs = np.array(xs)
    R = plant.vehicle.wing_length
    assert np.abs(xs[:, STATES.index("x")]).max() > 0.05 * R        # the wind did push it
    assert abs(xs[-1, STATES.index("x")]) < 0.01 * R
    assert c.info["fallbacks"] == 0


def test_the_law_is_the_same_at_any_heading(controllers):
    """Hover is invariant to ψ_b and the position weight is isotropic: a position error seen
    at heading ψ gives the input it gives at ψ = 0 with the error turned into the heading
    frame — as the base class's law does; a reference heading across ±π is the short way round."""
    c = controllers["stalk_eyed_fly"]
    R = c.plant.vehicle.wing_length
    ix, iy, ipsi = STATES.index("x"), STATES.index("y"), STATES.index("psi_b")
    x0 = np.zeros(len(STATES))
    x0[ix], x0[iy], x0[I_THETA] = 0.8 * R, -0.3 * R, 0.05
    c.reset()
    u0 = c.step(x0)
    psi = 2.0
    x1 = x0.copy()
    x1[ipsi] = psi
    x1[ix] = np.cos(psi) * x0[ix] - np.sin(psi) * x0[iy]
    x1[iy] = np.sin(psi) * x0[ix] + np.cos(psi) * x0[iy]
    ref = np.zeros(len(STATES))
    ref[ipsi] = psi
    c.reset()
    u1 = c.step(x1, ref)
    assert np.allclose(u1, u0, rtol=1e-7, atol=1e-9 * np.abs(u0).max())
    x2, ref2 = x0.copy(), np.zeros(len(STATES))
    x2[ipsi], ref2[ipsi] = -np.pi + 0.05, np.pi - 0.05          # 0.1 rad apart, across ±π
    x3 = x0.copy()
    x3[ipsi] = 0.1
    c.reset()
    u2 = c.step(np.where(np.arange(len(STATES)) < ix, x2, 0.0), ref2)
    c.reset()
    u3 = c.step(np.where(np.arange(len(STATES)) < ix, x3, 0.0))
    assert np.allclose(u2, u3, rtol=1e-7, atol=1e-9 * np.abs(u3).max())


@pytest.mark.slow
def test_jit_compiled_solver_gives_the_same_inputs(plants, spec, controllers):
    """jit = true compiles the NLP functions (seconds, once per process); same numbers."""
    c = design_nmpc(plants["fruit_fly"], _with(spec, jit=True))
    if not c.info["jit"]:
        pytest.skip(f"no working C compiler: {c.info.get('jit_error')}")
    ref = controllers["fruit_fly"]
    x0 = np.zeros(len(STATES))
    x0[I_PHI], x0[I_THETA] = 0.1, 0.1
    _xs, us = _simulate(c, x0, 20)
    _xs, us_ref = _simulate(ref, x0, 20)
    assert np.allclose(us, us_ref, rtol=1e-9, atol=1e-12)
