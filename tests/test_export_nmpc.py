"""Nonlinear MPC exported to C (mavctl.export_nmpc): CasADi's generated sqpmethod + qrqp step.

The C law is compiled (mavctl's own files with -Wall -Wextra -Werror, CasADi's generated code
with warnings allowed, tests/c_support.py) and compared with the Python law sample by sample
on the states of the Python closed loop, in the default scenarios.

Bounds, in units of each input's half range: against the Python law with qrqp (the QP solver
exported) 1e-9 — the same algorithm, an active-set QP solved exactly, so only round-off
differs; against the bundled spec's HPIPM 1e-6 — HPIPM's interior point stops at residuals of
1e-8 ("speed_abs") in the Bryson-scaled QP, whose inputs are 0.5 × the half range per unit;
100× covers the conditioning of residual to solution error.  Single precision is held to the
Python law's verdicts.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from mavctl.closed_loop import simulate
from mavctl.controllers import design
from mavctl.controllers.spec import load_spec
from mavctl.errors import ArgumentError
from mavctl.export_nmpc import EXPORTED_QPSOL, nmpc_json, nmpc_sources
from mavctl.metrics import compute_metrics, verdict
from mavctl.scales import state_scales
from mavctl.scenarios import load_scenarios

from c_support import CControlLaw, CLaw, Shadow, build, run_beside

pytestmark = pytest.mark.slow   # every test needs a CasADi build (~10 s) and NMPC closed loops

SCENARIOS = load_scenarios()
AVERAGED = ("gust_side", "mode5_roll_oscillation")
QRQP_BOUND, HPIPM_BOUND = 1e-9, 1e-6


def nmpc_spec(**nmpc):
    spec = load_spec("nmpc")
    return dataclasses.replace(spec, nmpc=dataclasses.replace(spec.nmpc, **nmpc))


@pytest.fixture(scope="module")
def exported(tmp_path_factory, plants):
    """``exported(species, precision)`` -> (Python law with qrqp, with the spec's HPIPM, loaded C law)."""
    cache = {}

    def get(species, precision="double"):
        key = (species, precision)
        if key not in cache:
            plant = plants(species)
            hpipm = design(plant, "nmpc")
            qrqp = design(plant, nmpc_spec(qpsol="qrqp"))
            directory = tmp_path_factory.mktemp(f"nmpc_{species}_{precision}")
            library = build(nmpc_sources(hpipm, precision), directory, vendor_optimization="-O0")
            cache[key] = qrqp, hpipm, CLaw(library, len(plant.inputs), single=precision == "single")
        return cache[key]

    return get


def fallbacks(controller):
    return controller.fallbacks


def check_scenarios(exported, species, fidelity, names=None, hpipm_names=("mode2_pitch_oscillation", "step_z")):
    """Every (named) scenario against the qrqp law; the HPIPM law in ``hpipm_names``."""
    qrqp, hpipm, law = exported(species)
    for scenario in SCENARIOS:
        if names and scenario.name not in names:
            continue
        laws = [(qrqp, QRQP_BOUND)] + ([(hpipm, HPIPM_BOUND)] if scenario.name in hpipm_names or names else [])
        for controller, limit in laws:
            shadow = run_beside(controller, law, fallbacks, scenario, fidelity)
            assert shadow.worst <= limit, (scenario.name, controller.design.options.qpsol, shadow.worst)
            assert shadow.codes == shadow.fell_back, scenario.name


def test_c_inputs_equal_python_in_the_default_scenarios(exported):
    check_scenarios(exported, "fruit_fly", "linear")


def test_c_inputs_equal_python_at_the_averaged_fidelity(exported):
    check_scenarios(exported, "fruit_fly", "averaged", AVERAGED)


def test_c_inputs_equal_python_on_the_hawkmoth(exported):
    check_scenarios(exported, "hawkmoth", "linear")


def test_the_bound_fails_for_a_law_that_is_not_pythons(exported, plants):
    """The criterion (|Δu| ≤ 1e-9 half range) fails against an NMPC with another horizon."""
    law = exported("fruit_fly")[2]
    other = design(plants("fruit_fly"), nmpc_spec(qpsol="qrqp", horizon=6))
    run = simulate(other, next(s for s in SCENARIOS if s.name == "mode2_pitch_oscillation"), "linear")
    assert Shadow(other, law, fallbacks).over(run.x[:-1], run.reference[:-1]).worst > QRQP_BOUND


def test_failed_solves_fall_back_to_the_lqr_law_as_python(exported):
    """Far from hover the first input leaves the limits (status Maximum_Iterations_Exceeded) or the
    model's sensitivities stop being finite (Non_Regular_Sensitivities): Python and C both take the
    clipped LQR law (return code 1) with the same inputs."""
    qrqp, _, law = exported("fruit_fly")
    scales = state_scales(qrqp.plant.vehicle, qrqp.plant.flap_frequency)
    rng = np.random.default_rng(0)
    for magnitude in (0.3, 1.0, 10.0):
        states = rng.uniform(-1, 1, (15, 12)) * scales * magnitude
        qrqp.reset()
        law.reset()
        for x in states:
            before = qrqp.fallbacks
            u = qrqp.step(x)
            code, uc = law.step(x)
            assert code == qrqp.fallbacks - before, (magnitude, qrqp.last_status)
            np.testing.assert_allclose(uc, u, rtol=0, atol=1e-9)
        if magnitude >= 1:
            assert qrqp.fallbacks >= len(states) - 2


def test_the_export_of_an_hpipm_design_is_its_qrqp_design(plants):
    """The C solves the design's OCP with qrqp whatever its qpsol: same generated files."""
    plant = plants("fruit_fly")
    a = nmpc_sources(design(plant, "nmpc"))
    b = nmpc_sources(design(plant, nmpc_spec(qpsol="qrqp")))
    assert a.files == b.files and a.sources == b.sources
    assert "qrqp" in a.files["casadi/mavctl_nmpc_casadi.c"] or "casadi_qp" in a.files["casadi/mavctl_nmpc_casadi.c"]


def test_single_precision_gives_the_same_verdicts(exported, plants):
    qrqp, _, law = exported("fruit_fly", "single")
    plant = plants("fruit_fly")
    c_law = CControlLaw(law, qrqp)
    for scenario, fidelity in [(s, "linear") for s in SCENARIOS]:
        python_run, c_run = simulate(qrqp, scenario, fidelity), simulate(c_law, scenario, fidelity)
        expected = verdict(compute_metrics(python_run, plant), python_run)
        got = verdict(compute_metrics(c_run, plant), c_run)
        assert got.passed == expected.passed, (scenario.name, fidelity, got, expected)


def test_bad_export_requests_are_refused(plants):
    plant = plants("fruit_fly")
    with pytest.raises(ArgumentError, match="kind 'nmpc'"):
        nmpc_sources(design(plant, "lqr"))
    with pytest.raises(ArgumentError, match="sqpmethod"):
        nmpc_sources(design(plant, nmpc_spec(solver="ipopt")))
    with pytest.raises(ArgumentError, match="precision"):
        nmpc_sources(design(plant, "nmpc"), "quad")


def test_json_names_the_problem_and_the_exported_solver(plants):
    import json
    controller = design(plants("fruit_fly"), "nmpc")
    data = json.loads(json.dumps(nmpc_json(controller), allow_nan=False))
    assert data["horizon"] == controller.horizon
    assert data["solver"]["qpsol_exported"] == EXPORTED_QPSOL and data["solver"]["qpsol_design"] == "hpipm"
    assert len(data["lbx"]) == data["n_variables"] and len(data["lbg"]) == data["n_constraints"]
    np.testing.assert_array_equal(np.array(data["K"]), controller.K)
