"""Linear MPC (mavctl.controllers.mpc) on the discrete hover plants of the four species.

Invariants, not stored output: with no constraint active the MPC with the LQR terminal
cost is the discrete LQR (gain from python-control's ``dlqr`` here, independently of
mavctl's LQR code); closed loops on ``plant.discrete()`` converge; inputs, rates and
attitude stay within their bounds; infeasible and unconverged QPs are detected from
OSQP's status and replaced by a reported fallback; warm starts cut the iteration count;
``reset()`` makes the controller deterministic.  No timings are asserted
(``benchmarks/mpc.py`` measures them).  Each plant is built once (~2 s each).
"""

from __future__ import annotations

import json
import math
import tomllib

import control
import numpy as np
import pytest

from mavctl.controllers import design
from mavctl.controllers.base import bryson_weights, design_matrices
from mavctl.controllers.lqr import design_lqr
from mavctl.controllers.mpc import MPCController, design_mpc
from mavctl.controllers.spec import parse_spec
from mavctl.signals import STATES

from conftest import ROOT, SPECIES

PHI, THETA = STATES.index("phi_b"), STATES.index("theta_b")
DEG = math.pi / 180
DEFAULT = tomllib.loads((ROOT / "controllers" / "mpc.toml").read_text())


def mpc_spec(integral_action: bool | None = None, **mpc):
    """controllers/mpc.toml with some ``[mpc]`` entries (or integral action) replaced."""
    data = {**DEFAULT, "mpc": {**DEFAULT["mpc"], **mpc}}
    if integral_action is not None:
        data["integral_action"] = integral_action
    return parse_spec(data, path=f"<mpc.toml with {mpc}>")


def bound(deg: float) -> dict:
    return {"value": deg, "unit": "deg"}


def simulate(plant, controller, x0, steps):
    """Closed loop on the ZOH plant: states (steps+1, 12), inputs (steps, 12), MPC steps."""
    sysd = plant.discrete(dt=controller.dt)
    Ad, Bd = np.asarray(sysd.A), np.asarray(sysd.B)
    xs, us, info = [np.array(x0, dtype=float)], [], []
    for _ in range(steps):
        us.append(controller.step(xs[-1]))
        info.append(controller.last)
        xs.append(Ad @ xs[-1] + Bd @ us[-1])
    return np.array(xs), np.array(us), info


def assert_within_limits(plant, controller, us):
    lim = plant.limits
    half = 0.5 * (lim.upper - lim.lower)
    assert np.all(us <= lim.upper + 1e-9 * half) and np.all(us >= lim.lower - 1e-9 * half)
    steps = np.diff(np.vstack([np.zeros(len(lim.names)), us]), axis=0)  # from trim: u_prev = 0 at start
    assert np.all(np.abs(steps) <= lim.per_beat(controller.dt) * (1 + 1e-9))


# -- (a) the unconstrained MPC is the LQR ----------------------------------------------------

def reference_dlqr(A, B, Q, R):
    """python-control's dlqr in Bryson-scaled coordinates (SI entries span ~20 decades)."""
    sx, su = 1 / np.sqrt(np.diag(Q)), 1 / np.sqrt(np.diag(R))
    Ks, _S, _E = control.dlqr(A * sx / sx[:, None], B * su / sx[:, None], Q * np.outer(sx, sx), R * np.outer(su, su))
    return su[:, None] * Ks / sx


def small_state(plant, spec, K, A, B, seed=0):
    """A random state whose unconstrained (LQR) prediction uses ≤ 20% of every MPC bound."""
    rng = np.random.default_rng(seed)
    x = rng.standard_normal(12) * plant.state_scales() * 0.01
    x[8] = 0.0  # heading: the controller turns the position error into the heading frame
    lim, N = plant.limits, spec.mpc.horizon
    nx = A.shape[0]
    e = np.concatenate([x, np.zeros(nx - 12)])
    usage, u_prev = 0.0, np.zeros(B.shape[1])
    for _ in range(N):
        u = -K @ e
        usage = max(usage, np.max(u / lim.upper), np.max(u / lim.lower),
                    np.max(np.abs(u - u_prev) / lim.per_beat(plant.dt)))
        e, u_prev = A @ e + B @ u, u
        usage = max(usage, abs(e[PHI]) / spec.mpc.attitude_bound, abs(e[THETA]) / spec.mpc.attitude_bound)
    return x * 0.2 / usage


@pytest.mark.parametrize("integral_action", [False, True])
@pytest.mark.parametrize("species", SPECIES)
def test_unconstrained_mpc_is_the_discrete_lqr(plants, species, integral_action):
    plant = plants(species)
    spec = mpc_spec(integral_action, tolerance=1e-10)
    A, B, _dt = design_matrices(plant, spec)
    Q, R = bryson_weights(plant, spec)
    K = reference_dlqr(A, B, Q, R)
    mpc = design_mpc(plant, spec)
    np.testing.assert_allclose(mpc.K, K, rtol=1e-6, atol=1e-9 * np.abs(K).max())
    x0 = small_state(plant, spec, K, A, B)

    # one sample of the default spec on a fresh controller
    fresh = design_mpc(plant, mpc_spec(integral_action))
    u, u_ref = fresh.step(x0), -K[:, :12] @ x0
    assert fresh.last.status == "solved" and fresh.last.fallback is None
    assert np.linalg.norm(u - u_ref) <= 1e-6 * np.linalg.norm(u_ref)

    # a closed loop, integrators included: the LQR (same Q, R, same integrators) sees the same states
    lqr = design_lqr(plant, spec)
    xs, us, steps = simulate(plant, mpc, x0, 30)
    for x, u, s in zip(xs, us, steps):
        u_lqr = lqr.step(x)
        assert s.status == "solved"
        assert np.linalg.norm(u - u_lqr) <= 1e-6 * np.linalg.norm(u_lqr)


# -- (b) stable closed loop ------------------------------------------------------------------

@pytest.mark.parametrize("species", SPECIES)
def test_closed_loop_converges_from_the_unstable_modes(plants, species):
    plant = plants(species)
    mpc = design(plant, "mpc")
    assert isinstance(mpc, MPCController) and mpc.stable
    assert np.all(np.abs(mpc.closed_loop_eigenvalues) < 1)
    # perturb along the unstable oscillations: mode 2 (longitudinal) and mode 5 (lateral)
    w, V = np.linalg.eig(plant.A)
    x0 = np.zeros(12)
    for state in (THETA, PHI):
        k = max((i for i in range(12) if w[i].real > 0 and w[i].imag > 0), key=lambda i: abs(V[state, i]))
        x0 += np.real(V[:, k] / V[state, k]) * 5 * DEG
    scale = plant.state_scales()
    xs, us, steps = simulate(plant, mpc, x0, 250)      # the weak position integral takes its last percent slowly
    assert np.all(np.isfinite(xs))
    assert np.linalg.norm(xs[-1] / scale) < 1e-2 * np.linalg.norm(x0 / scale)
    assert mpc.info["fallbacks"] == 0 and all(s.status == "solved" for s in steps)
    assert_within_limits(plant, mpc, us)


# -- (c) constraints under large perturbations -----------------------------------------------

@pytest.mark.parametrize("species", SPECIES)
def test_inputs_and_rates_within_limits_under_a_large_perturbation(plants, species):
    plant = plants(species)
    mpc = design(plant, "mpc")
    x0 = np.zeros(12)
    x0[PHI] = x0[THETA] = 25 * DEG
    xs, us, steps = simulate(plant, mpc, x0, 150)
    assert_within_limits(plant, mpc, us)
    moves = np.abs(np.diff(np.vstack([np.zeros(4), us]), axis=0))
    assert np.any(np.isclose(moves, plant.limits.per_beat(mpc.dt), rtol=1e-6)), "rate limits never active"
    assert np.max(np.abs(xs[1:, [PHI, THETA]])) <= 30 * DEG
    assert mpc.info["fallbacks"] == 0 and max(s.max_slack for s in steps) < 1e-4 * 30 * DEG


@pytest.mark.parametrize("species", SPECIES)
def test_attitude_bound_holds_where_it_is_active(plants, species):
    """A position step tilts the body; the bound is set at 70% of the tilt without it."""
    plant = plants(species)
    R = plant.vehicle.wing_length
    x0 = np.zeros(12)
    x0[STATES.index("x")], x0[STATES.index("y")] = 5 * R, -5 * R
    free = np.max(np.abs(simulate(plant, design_mpc(plant, mpc_spec(attitude_bound=bound(89))), x0, 120)[0]
                         [:, [PHI, THETA]]))
    b = 0.7 * free
    hard = design_mpc(plant, mpc_spec(soft_constraints=False, attitude_bound=bound(b / DEG)))
    xs, us, _ = simulate(plant, hard, x0, 120)
    assert hard.info["fallbacks"] == 0  # the bound can be held
    tolerance = hard.spec.mpc.tolerance  # OSQP's, on the attitude rows in units of the bound
    assert np.max(np.abs(xs[1:, [PHI, THETA]])) <= b * (1 + 10 * tolerance)
    assert_within_limits(plant, hard, us)

    soft = design_mpc(plant, mpc_spec(attitude_bound=bound(b / DEG)))  # default: soft, ρ = 1e4
    xs, us, steps = simulate(plant, soft, x0, 120)
    excess = np.max(np.abs(xs[1:, [PHI, THETA]])) / b - 1
    assert excess <= 2e-2  # the quadratic penalty's excess λ/(2ρ), ∝ 1/ρ:
    stiff = design_mpc(plant, mpc_spec(attitude_bound=bound(b / DEG), soft_penalty=1e6))
    stiff_excess = np.max(np.abs(simulate(plant, stiff, x0, 120)[0][1:, [PHI, THETA]])) / b - 1
    assert stiff_excess <= max(0.05 * excess, 10 * tolerance)
    assert excess * b <= max(s.max_slack for s in steps) + 10 * tolerance * b  # the reported slack covers it
    assert soft.info["fallbacks"] == 0
    assert_within_limits(plant, soft, us)


# -- (d) infeasible and unconverged QPs --------------------------------------------------------

@pytest.mark.parametrize("species", SPECIES)
def test_infeasible_hard_bound_is_detected_and_falls_back(plants, species):
    plant = plants(species)
    mpc = design_mpc(plant, mpc_spec(soft_constraints=False, attitude_bound=bound(2)))
    x0 = np.zeros(12)
    x0[PHI] = x0[THETA] = 10 * DEG  # one wingbeat cannot bring the attitude within 2°
    u = mpc.step(x0)
    step = mpc.last
    assert step.status == "primal infeasible" and mpc.last_status == "primal infeasible"
    assert step.fallback == "relaxed" and mpc.info["fallbacks"] == 1
    assert np.all(np.isfinite(u)) and step.max_slack > 0
    assert_within_limits(plant, mpc, u[None, :])
    # and over a closed loop
    xs, us, steps = simulate(plant, mpc, x0, 60)
    assert mpc.info["fallbacks"] >= 2 and np.all(np.isfinite(us))
    assert_within_limits(plant, mpc, np.vstack([u, us]))
    assert json.loads(json.dumps(mpc.to_dict()))["fallbacks"] == mpc.info["fallbacks"]


@pytest.mark.parametrize("species", SPECIES)
def test_unconverged_qp_falls_back_to_the_saturated_lqr(plants, species):
    plant = plants(species)
    mpc = design_mpc(plant, mpc_spec(max_iterations=1, tolerance=1e-10))
    x0 = np.zeros(12)
    x0[PHI] = x0[THETA] = 25 * DEG
    u = mpc.step(x0)
    assert mpc.last.status == "maximum iterations reached" and mpc.last.fallback == "saturated LQR"
    r = plant.limits.per_beat(mpc.dt)
    lo, hi = np.maximum(plant.limits.lower, -r), np.minimum(plant.limits.upper, r)
    np.testing.assert_allclose(u, np.clip(-mpc.K[:, :12] @ x0, lo, hi), rtol=1e-12, atol=0)
    assert mpc.info["fallbacks"] == 1 and mpc.info["last_status"] == "maximum iterations reached"


def test_non_finite_state_is_refused(plants):
    mpc = design(plants("fruit_fly"), "mpc")
    x = np.zeros(12)
    x[0] = np.nan
    with pytest.raises(ValueError, match="finite"):
        mpc.step(x)


# -- (e) warm starts, (f) determinism ------------------------------------------------------------

@pytest.mark.parametrize("species", SPECIES)
def test_warm_start_cuts_iterations(plants, species):
    plant = plants(species)

    def iterations(x0, warm):
        mpc = design_mpc(plant, mpc_spec(), warm_start=warm)
        return np.array([s.iterations for s in simulate(plant, mpc, x0, 100)[2]])

    # pitch only: the plant follows the model exactly (no heading, so the base class's
    # heading-frame rotation of the position error is the identity), and the shifted
    # solution is the next optimum: one iteration per sample once the inputs are free
    x0 = np.zeros(12)
    x0[THETA], x0[STATES.index("u")] = 5 * DEG, 0.05 * plant.vehicle.mean_flapping_speed
    warm, cold = iterations(x0, True), iterations(x0, False)
    assert np.all(warm[-50:] == 1) and np.all(cold[-50:] >= 10)
    # both axes: the heading-frame rotation makes the model inexact; still far fewer iterations
    x0[PHI] = 5 * DEG
    warm, cold = iterations(x0, True), iterations(x0, False)
    assert warm.sum() < 0.5 * cold.sum()
    assert np.all(warm[-10:] <= cold[-10:])


def test_reset_makes_it_deterministic(plants):
    plant = plants("bumblebee")
    mpc = design(plant, "mpc")
    x0 = np.zeros(12)
    x0[PHI], x0[THETA], x0[STATES.index("z")] = 20 * DEG, -15 * DEG, plant.vehicle.wing_length
    first = simulate(plant, mpc, x0, 60)
    counters = dict(mpc.info)
    mpc.reset()
    assert mpc.last is None and mpc.info["solves"] == 0 and np.all(mpc.previous_input == 0)
    second = simulate(plant, mpc, x0, 60)
    np.testing.assert_array_equal(first[1], second[1])
    assert [s.iterations for s in first[2]] == [s.iterations for s in second[2]]
    assert dict(mpc.info) == counters


# -- interface ----------------------------------------------------------------------------------

def test_to_dict_holds_the_unconstrained_law(plants):
    plant = plants("fruit_fly")
    mpc = design(plant, "mpc")
    d = json.loads(json.dumps(mpc.to_dict()))
    assert d["type"] == "mpc" and d["eigenvalue_plane"] == "z" and d["stable"] is True
    assert np.array(d["K"]).shape == (4, 15) and len(d["closed_loop_eigenvalues"]) == 15
    A, B, _dt = design_matrices(plant, mpc.spec)
    z = np.array([complex(*ev) for ev in d["closed_loop_eigenvalues"]])
    expected = np.linalg.eigvals(A - B @ np.array(d["K"]))
    np.testing.assert_allclose(np.sort_complex(z), np.sort_complex(expected), atol=1e-9)
    assert d["horizon"] == 20 and d["qp_variables"] == 120 and d["qp_rows"] == 196


def test_without_rate_limits_there_are_no_rate_rows(plants):
    plant = plants("hawkmoth")
    mpc = design_mpc(plant, mpc_spec(rate_limits=False))
    assert mpc.qp.n_rows == 80 + 40
    x0 = np.zeros(12)
    x0[PHI] = x0[THETA] = 30 * DEG
    xs, us, _ = simulate(plant, mpc, x0, 40)
    lim = plant.limits
    assert np.all(us <= lim.upper * (1 + 1e-9)) and np.all(us >= lim.lower * (1 + 1e-9))
    assert np.max(np.abs(np.diff(us, axis=0)) / lim.per_beat(mpc.dt)) > 1.5  # faster than the vehicle's rates
