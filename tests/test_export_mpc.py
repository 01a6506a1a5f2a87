"""Linear MPC exported to C (mavctl.export_mpc): OSQP's generated solver plus mavctl's glue.

The C law is compiled (mavctl's own files with -Wall -Wextra -Werror; OSQP's with warnings
allowed, tests/c_support.py) and compared with the Python law sample by sample on the states
of the Python closed loop, in the default scenarios.

Bound: |Δv| ≤ 10·eps_abs for the scaled inputs v = u / half range.  OSQP stops when its
primal and dual residuals are within eps_abs + eps_rel·(norms), and the QP's variables are
the inputs scaled to [−1, 1] boxes, so two runs of the same ADMM that differ by round-off and
stop at most one termination check apart differ by a few eps in v; 10× covers the conditioning
of residual to error.  (Same code, same warm starts: in double the C takes the same
iterations and agrees to ~1e-7 of the half range.)  Single precision (float OSQP, float glue)
converges to float round-off, not to eps_abs = 1e-5, so it is held to the same verdicts.
"""

from __future__ import annotations

import dataclasses

import json
import math
import tomllib

import numpy as np
import pytest
import scipy.sparse as sp

from mavctl.closed_loop import simulate
from mavctl.controllers import design
from mavctl.controllers.spec import parse_spec
from mavctl.errors import ArgumentError
from mavctl.export_mpc import mpc_json, mpc_sources
from mavctl.metrics import compute_metrics, verdict
from mavctl.scenarios import load_scenarios
from mavctl.signals import STATES

from c_support import CControlLaw, CLaw, Shadow, build, run_beside
from conftest import ROOT

DEG = math.pi / 180
PHI, THETA = STATES.index("phi_b"), STATES.index("theta_b")
DEFAULT = tomllib.loads((ROOT / "controllers" / "mpc.toml").read_text())
SCENARIOS = load_scenarios()
AVERAGED = ("gust_side", "mode5_roll_oscillation")


def mpc_spec(**mpc):
    return parse_spec({**DEFAULT, "mpc": {**DEFAULT["mpc"], **mpc}}, path=f"<mpc.toml with {mpc}>")


@pytest.fixture(scope="module")
def exported(tmp_path_factory, plants):
    """``exported(species, precision="double", **mpc)`` -> (Python controller, loaded C law), built once each."""
    cache = {}

    def get(species, precision="double", **mpc):
        key = (species, precision, repr(sorted(mpc.items())))
        if key not in cache:
            controller = design(plants(species), mpc_spec(**mpc) if mpc else "mpc")
            directory = tmp_path_factory.mktemp(f"mpc_{species}_{precision}")
            library = build(mpc_sources(controller, precision), directory)
            cache[key] = controller, CLaw(library, len(controller.inputs), single=precision == "single")
        return cache[key]

    return get


def saturated(controller):
    """Samples in which the Python MPC took the saturated LQR law (C's return code 1)."""
    return sum(n for kind, n in controller.fallback_counts.items() if kind.startswith("saturated LQR"))


def bound(controller):
    return 10 * controller.settings["eps_abs"]


@pytest.mark.slow
@pytest.mark.parametrize("species", ["fruit_fly", "hawkmoth"])
def test_c_inputs_equal_python_in_the_default_scenarios(exported, species):
    controller, law = exported(species)
    for scenario in SCENARIOS:
        shadow = run_beside(controller, law, saturated, scenario, "linear")
        assert shadow.worst <= bound(controller), (scenario.name, shadow.worst)
        assert shadow.codes == shadow.fell_back, scenario.name


@pytest.mark.parametrize("name", AVERAGED)
def test_c_inputs_equal_python_at_the_averaged_fidelity(exported, name):
    controller, law = exported("fruit_fly")
    scenario = next(s for s in SCENARIOS if s.name == name)
    shadow = run_beside(controller, law, saturated, scenario, "averaged")
    assert shadow.worst <= bound(controller) and shadow.codes == [0] * len(shadow.codes) == shadow.fell_back


def test_the_bound_fails_for_a_law_that_is_not_pythons(exported):
    """The comparison criterion (|Δv| ≤ 10 eps_abs) fails for the always-fallback export
    (max_iterations = 1) against the MPC: where the limits bind, the saturated LQR is not the MPC."""
    mpc = exported("fruit_fly")[0]
    fallback_law = exported("fruit_fly", max_iterations=1, tolerance=1e-10)[1]
    scenario = next(s for s in SCENARIOS if s.name == "mode2_pitch_oscillation")
    scenario = dataclasses.replace(scenario, amplitude=dataclasses.replace(scenario.amplitude,
                                                                           value=3 * scenario.amplitude.value))
    shadow = run_beside(mpc, fallback_law, saturated, scenario, "linear")
    assert shadow.worst > bound(mpc) and 1 in shadow.codes and not any(shadow.fell_back)


def test_unconverged_qp_falls_back_to_the_saturated_lqr_as_python(exported):
    """max_iterations = 1 on states far enough out that the limits bind: OSQP stops unconverged,
    Python and C both take the saturated LQR law (return code 1), with the same status and inputs."""
    controller, law = exported("fruit_fly", max_iterations=1, tolerance=1e-10)
    rng = np.random.default_rng(1)
    states = rng.uniform(-1, 1, (40, 12)) * np.array([0.1] * 3 + [10.0] * 3 + [25 * DEG] * 3 + [1e-3] * 3)
    controller.reset()
    law.reset()
    fallbacks = 0
    for x in states:
        u = controller.step(x)
        code, uc = law.step(x)
        assert code == int(controller.last.fallback == "saturated LQR")
        assert law.last()[0] == controller.last.status_val   # the same OSQP status
        np.testing.assert_allclose(uc, u, rtol=0, atol=1e-9)
        fallbacks += code
    assert fallbacks >= 30


def test_infeasible_hard_bounds_use_the_relaxed_qp_as_python(exported, plants):
    """Hard attitude bounds of 2° from 10°: primal infeasible, the soft QP's solution (return 0)."""
    controller, law = exported("fruit_fly", soft_constraints=False, attitude_bound={"value": 2, "unit": "deg"})
    sysd = plants("fruit_fly").discrete(dt=controller.dt)
    x = np.zeros(12)
    x[PHI] = x[THETA] = 10 * DEG
    states = [x]
    controller.reset()
    for _ in range(60):
        states.append(np.asarray(sysd.A) @ states[-1] + np.asarray(sysd.B) @ controller.step(states[-1]))
    shadow = Shadow(controller, law, saturated).over(states)
    assert any(kind.startswith("relaxed") for kind in controller.fallback_counts) and shadow.worst <= bound(controller)
    assert shadow.codes == shadow.fell_back
    assert law.last()[2] in (0, 2)


def test_reset_makes_the_c_law_repeat_itself(exported):
    controller, law = exported("fruit_fly")
    run = simulate(controller, next(s for s in SCENARIOS if s.name == "step_x"), "linear")
    outputs = []
    for _ in range(2):
        law.reset()
        outputs.append(np.array([law.step(x, r)[1] for x, r in zip(run.x[:80], run.reference[:80])]))
    np.testing.assert_array_equal(outputs[0], outputs[1])


@pytest.mark.slow
def test_single_precision_gives_the_same_verdicts(exported, plants):
    controller, law = exported("fruit_fly", "single")
    plant = plants("fruit_fly")
    c_law = CControlLaw(law, controller)
    current_point = dataclasses.replace(controller, preview=False)   # the C law has no preview (README "Trajectories")
    for scenario, fidelity in [(s, "linear") for s in SCENARIOS] + [(s, "averaged") for s in SCENARIOS
                                                                     if s.name in AVERAGED]:
        python_run, c_run = simulate(current_point, scenario, fidelity), simulate(c_law, scenario, fidelity)
        expected = verdict(compute_metrics(python_run, plant), python_run)
        got = verdict(compute_metrics(c_run, plant), c_run)
        assert got.passed == expected.passed, (scenario.name, fidelity, got, expected)
        if scenario.kind == "trajectory":
            # the path's start (a velocity feed-forward jump) swings the pitch rate, where the single-precision
            # QP's tolerance shows (1.5% of the peak rate on circle_slow, double: equal): the tracking must agree
            m_py, m_c = compute_metrics(python_run, plant), compute_metrics(c_run, plant)
            assert m_c.rms_tracking_error == pytest.approx(m_py.rms_tracking_error, rel=1e-2)
            continue
        assert np.nanmax(np.abs(c_run.x - python_run.x)) < 1e-2 * np.nanmax(np.abs(python_run.x)) + 1e-12


def test_refused_states_change_nothing(exported):
    """Python refuses a non-finite state (ArgumentError); the C law returns −1 and keeps its state."""
    controller, law = exported("fruit_fly")
    x = np.zeros(12)
    x[0] = 1e-3
    law.reset()
    first = law.step(x)[1]
    law.reset()
    bad = x.copy()
    bad[3] = np.nan
    with pytest.raises(ArgumentError, match="finite"):
        controller.step(bad)
    assert law.step(bad)[0] == -1
    far = np.zeros(12)
    far[9] = 1e9
    assert law.step(x, far)[0] == -1
    np.testing.assert_array_equal(law.step(x)[1], first)


def test_bad_export_requests_are_refused(plants):
    lqr = design(plants("fruit_fly"), "lqr")
    with pytest.raises(ArgumentError, match="kind 'mpc'"):
        mpc_sources(lqr)
    with pytest.raises(ArgumentError, match="precision"):
        mpc_sources(design(plants("fruit_fly"), "mpc"), "half")


def test_json_carries_the_qp_and_its_update(exported):
    controller = exported("fruit_fly")[0]
    data = json.loads(json.dumps(mpc_json(controller), allow_nan=False))
    qp = controller.qp
    for name in ("P", "A"):
        m = data["qp"][name]
        rebuilt = sp.csc_matrix((m["data"], m["indices"], m["indptr"]), shape=m["shape"])
        assert (rebuilt != getattr(qp, name)).nnz == 0
    assert data["horizon"] == qp.horizon == DEFAULT["mpc"]["horizon"]
    assert data["solver"]["settings"]["eps_abs"] == DEFAULT["mpc"]["tolerance"]
    # the update rule from the JSON alone gives the Python step's QP vectors
    e = np.linspace(-1e-3, 1e-3, qp.n_states)
    g = np.array(data["update"]["G"]) @ e
    np.testing.assert_array_equal(g, qp.G @ e)
    n_v = data["update"]["n_v"]
    np.testing.assert_allclose(np.array(data["update"]["lqr_sequence"]) @ e, qp.lqr_sequence @ e, rtol=0, atol=0)
    assert n_v == qp.horizon * qp.n_inputs and data["relaxed"] is None
