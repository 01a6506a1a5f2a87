"""Software in the loop: the exported C law, compiled with gcc and run with ctypes, against the
Python law — equal inputs (1e-9 in double), the same verdicts in single precision, the
reset/step lifecycle, saturation and anti-windup, and a stale export refused by its hash."""

from __future__ import annotations

import dataclasses
import json
import shutil

import numpy as np
import pytest

from mavctl import sil
from mavctl.closed_loop import simulate
from mavctl.controllers import ControlLaw, Controller, design
from mavctl.controllers.spec import load_spec
from mavctl.errors import ArgumentError, ExportError
from mavctl.export import export_controller
from mavctl.metrics import compute_metrics, verdict
from mavctl.scenarios import load_scenarios
from mavctl.signals import STATE_INDEX

from conftest import SPECIES

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc is not installed")

FIDELITIES = ("linear", "averaged")
#: the scenarios run on the other vehicles (the fruit fly runs all): the lateral gust
OTHER_SCENARIOS = ("gust_side",)


def exported(controller, tmp_path, precision="double", name="pkg"):
    export_controller(controller, tmp_path / name, precision=precision)
    return sil.load(tmp_path / name, controller)


def scenarios_for(species):
    scenarios = load_scenarios()
    return scenarios if species == "fruit_fly" else [s for s in scenarios if s.name in OTHER_SCENARIOS]


def python_verdicts(controller, scenarios):
    out = []
    for s in scenarios:
        for f in FIDELITIES:
            run = simulate(controller, s, f)
            out.append(verdict(compute_metrics(run, controller.plant), run).passed)
    return out


@pytest.mark.slow
@pytest.mark.parametrize("spec", ["lqr", "pole_placement"])
@pytest.mark.parametrize("species", SPECIES)
def test_c_inputs_equal_python_to_1e9_and_single_keeps_the_verdicts(plants, species, spec, tmp_path):
    controller = design(plants(species), spec)
    scenarios = scenarios_for(species)
    double = sil.compare(controller, exported(controller, tmp_path), scenarios, FIDELITIES)
    assert len(double) == len(scenarios) * len(FIDELITIES)
    assert max(d.largest_input_difference for d in double) <= 1e-9
    assert all(d.samples > 0 for d in double)
    single = sil.compare(controller, exported(controller, tmp_path, "single", "f"), scenarios, FIDELITIES)
    assert all(d.agrees for d in single)          # within 1e-5 of each input's half range
    expected = python_verdicts(controller, scenarios)
    assert [d.passed for d in double] == expected
    assert [d.passed for d in single] == expected


def test_from_gain_continuous_law_equals_python(plants, tmp_path):
    plant = plants("fruit_fly")
    K = design(plant, dataclasses.replace(load_spec("lqr"), time="continuous", integral_action=False)).K
    mine = Controller.from_gain(plant, K, dt=None, name="mine")
    c = exported(mine, tmp_path)
    assert c.dt is None and isinstance(c, ControlLaw)
    gust = [s for s in load_scenarios() if s.name == "gust_side"]
    (d,) = sil.compare(mine, c, gust, ("averaged",))
    assert d.largest_input_difference <= 1e-9
    assert [d.passed] == python_verdicts(mine, gust)[1:]


@pytest.fixture(scope="module")
def lqr_pair(plants, tmp_path_factory):
    controller = design(plants("fruit_fly"), "lqr")
    return controller, exported(controller, tmp_path_factory.mktemp("sil"))


def _states(n=12, seed=1):
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(n, 12)) * 1e-3
    x[:, STATE_INDEX["psi_b"]] = rng.uniform(-7, 7, n)          # the wrap and the heading frame
    return x


def test_reset_step_lifecycle_repeats_exactly(lqr_pair):
    controller, c = lqr_pair
    xs, refs = _states(), _states(seed=2)
    c.reset()
    first = [c.step(x, r) for x, r in zip(xs, refs)]
    c.reset()
    again = [c.step(x, r) for x, r in zip(xs, refs)]
    np.testing.assert_array_equal(first, again)
    controller.reset()
    python = [controller.step(x, r) for x, r in zip(xs, refs)]
    np.testing.assert_allclose(first, python, rtol=0, atol=1e-12)
    assert not np.allclose(first[-1], c.step(xs[-1], refs[-1]))   # the integrators carry state


def test_two_loaded_controllers_do_not_share_state(lqr_pair):
    controller, c = lqr_pair
    other = sil.load(c.directory, controller)
    x = _states()[0]
    c.reset(), other.reset(), controller.reset()
    for _ in range(5):
        c.step(x)                                   # c's integrators move, other's must not
    np.testing.assert_allclose(other.step(x), controller.step(x), rtol=0, atol=1e-12)


def test_saturation_and_anti_windup_match_python(lqr_pair):
    controller, c = lqr_pair
    limits = controller.plant.limits
    far = np.zeros(12)
    far[STATE_INDEX["x"]] = far[STATE_INDEX["z"]] = 0.05              # tens of wing lengths: saturates
    controller.reset(), c.reset()
    for _ in range(10):
        u_py, u_c = controller.step(far), c.step(far)
        assert np.any(u_c > limits.upper) or np.any(u_c < limits.lower)  # the law itself does not clip
        np.testing.assert_allclose(u_c, u_py, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(c.step(np.zeros(12)), 0.0)          # the integrators held (no windup)
    near = np.zeros(12)
    near[STATE_INDEX["x"]] = 1e-5
    controller.reset(), c.reset()
    for _ in range(10):
        np.testing.assert_allclose(c.step(near), controller.step(near), rtol=0, atol=1e-12)
    u0_c, u0_py = c.step(np.zeros(12)), controller.step(np.zeros(12))
    assert np.abs(u0_c).max() > 1e-6                                  # inside the range they integrate
    np.testing.assert_allclose(u0_c, u0_py, rtol=0, atol=1e-12)


def test_c_refuses_the_states_python_refuses(lqr_pair):
    controller, c = lqr_pair
    for bad in (np.full(12, np.nan), np.full(12, 1e30)):
        for law in (controller, c):
            with pytest.raises(ArgumentError, match="finite states within"):
                law.step(bad)
    with pytest.raises(ArgumentError, match="12 entries"):
        c.step(np.zeros(3))


def test_a_different_law_fails_the_comparison(plants, lqr_pair, tmp_path):
    """The comparison criterion (inputs equal within the tolerance) fails for another gain."""
    controller, _c = lqr_pair
    other = design(plants("fruit_fly"), dataclasses.replace(load_spec("lqr"), name="lqr"))
    other = Controller(other.design, K=other.K * 1.01)
    export_controller(other, tmp_path / "other")
    wrong = sil.load(tmp_path / "other")                 # no expected controller: no hash check
    gust = [s for s in load_scenarios() if s.name == "gust_side"]
    (d,) = sil.compare(controller, wrong, gust, ("linear",))
    assert not d.agrees and d.largest_input_difference > 1e-6


def test_a_changed_spec_invalidates_the_export(plants, tmp_path):
    spec = tmp_path / "mine.toml"
    spec.write_text(open(load_spec("lqr").path).read())
    plant = plants("fruit_fly")
    export_controller(design(plant, str(spec)), tmp_path / "pkg")
    sil.load(tmp_path / "pkg", design(plant, str(spec)))          # unchanged: loads
    spec.write_text(spec.read_text().replace("velocity = 0.1", "velocity = 0.12"))
    with pytest.raises(ExportError, match=r"made from a different spec/vehicle .*re-export"):
        sil.load(tmp_path / "pkg", design(plant, str(spec)))
    with pytest.raises(ExportError, match="different spec/vehicle"):
        sil.load(tmp_path / "pkg", design(plants("hawkmoth"), "lqr"))


def test_sources_and_json_from_different_exports_are_refused(lqr_pair, tmp_path):
    controller, c = lqr_pair
    export_controller(controller, tmp_path / "pkg")
    path = tmp_path / "pkg" / "controller.json"
    data = json.loads(path.read_text())
    data["spec_hash"] = "0" * 64
    path.write_text(json.dumps(data))
    with pytest.raises(ExportError, match="are from different exports"):
        sil.load(tmp_path / "pkg")


@pytest.mark.parametrize("content, message", [
    (None, "no readable controller.json"),
    ("{not json", "not valid JSON"),
    ('{"format": "other"}', "not a mavctl controller export"),
    ('{"format": "mavctl-controller"}', "exported with --format json"),
])
def test_bad_packages_are_one_error(tmp_path, content, message):
    (tmp_path / "pkg").mkdir()
    if content is not None:
        (tmp_path / "pkg" / "controller.json").write_text(content)
    with pytest.raises(ExportError, match=message):
        sil.load(tmp_path / "pkg")


def test_a_broken_source_is_one_error(lqr_pair, tmp_path):
    controller, _c = lqr_pair
    export_controller(controller, tmp_path / "pkg")
    source = tmp_path / "pkg" / "mavctl_controller.c"
    source.write_text(source.read_text() + "\nstatic int unused_thing;\n")     # -Werror: unused variable
    with pytest.raises(ExportError, match="gcc failed"):
        sil.build_shared_library(tmp_path / "pkg")


def test_verify_runs_the_c_law_with_the_designs_margins(lqr_pair):
    from mavctl.verify import verify

    controller, c = lqr_pair
    gust = [s for s in load_scenarios() if s.name == "gust_side"]
    result = verify(c, gust, ("linear",))
    assert result.passed and result.controller == "lqr (C)"
    assert result.margins.disk_margin == pytest.approx(verify(controller, gust, ("linear",)).margins.disk_margin)


def test_cli_verify_with_the_c_law_and_the_comparison(cli, lqr_pair, tmp_path):
    done = cli("export", "fruit_fly", "lqr", "-o", str(tmp_path / "pkg"))
    assert done.returncode == 0, done.stderr
    done = cli("verify", "fruit_fly", "lqr", "--fidelity", "linear", "--scenario", "gust_side", "--no-margins",
               "--controller-impl", "c", str(tmp_path / "pkg"), "--compare-impl", "--json")
    assert done.returncode == 0, done.stderr
    data = json.loads(done.stdout)
    assert data["implementation"] == "c" and data["passed"]
    (d,) = data["implementation_comparison"]
    assert d["agrees"] and d["largest_input_difference"] <= 1e-9
    done = cli("verify", "fruit_fly", "pole_placement", "--fidelity", "linear", "--controller-impl", "c",
               str(tmp_path / "pkg"))
    assert done.returncode == 2 and "re-export" in done.stderr and len(done.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize("args, message", [
    (["--controller-impl", "c"], "expected 'python' or 'c DIR'"),
    (["--controller-impl", "rust", "x"], "expected 'python' or 'c DIR'"),
    (["--compare-impl"], "give --controller-impl c DIR"),
    (["--controller-impl", "c", "NOWHERE"], "not a directory with an exported controller"),
])
def test_cli_verify_bad_implementation_is_one_line_exit_2(cli, tmp_path, args, message):
    args = [a.replace("NOWHERE", str(tmp_path / "none")) for a in args]
    done = cli("verify", "fruit_fly", "lqr", *args)
    assert done.returncode == 2
    assert len(done.stderr.strip().splitlines()) == 1 and message in done.stderr
