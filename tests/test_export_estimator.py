"""The estimator exported with the law (issue 16): an OutputFeedback (LQG) exports its Kalman filter
in C; the compiled C equals the Python OutputFeedback on the same measurement sequence (1e-9 of the
half range in double, 2e-4 in single, the same verdicts), both with the time-varying recursion from
the wide initial covariance and with the steady-state gain; a corrupted gain or covariance fails the
comparison with the criterion named; what cannot be exported is refused with one clear error."""

from __future__ import annotations

import json
import re
import shutil

import numpy as np
import pytest

from mavctl import sil, sil_estimator
from mavctl.actuators import WithActuators, load_actuators
from mavctl.closed_loop import simulate
from mavctl.controllers import design
from mavctl.errors import ExportError
from mavctl.estimator import Estimator
from mavctl.export import controller_json, export_controller
from mavctl.export_estimator import RELATIVE_TOLERANCE, measurement_units
from mavctl.metrics import compute_metrics, verdict
from mavctl.output_feedback import OutputFeedback, output_feedback
from mavctl.scenarios import load_scenarios
from mavctl.sensors import load_sensors, parse_sensors

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc is not installed")

#: a sensor set that exercises every path of the C update: an accelerometer (D ≠ 0, biases), a
#: motion capture slower than the controller, with a latency and dropouts (rows skipped)
RICH_SENSORS = {"schema": 1, "sensors": {
    "name": "rich", "process_noise": 0.003, "wind_noise": 0.001,
    "gyro": {"noise_density": {"value": 0.01, "unit": "deg/s/sqrt(Hz)"}, "bias": {"value": 0.5, "unit": "deg/s"},
             "bias_random_walk": {"value": 0.01, "unit": "deg/s/sqrt(s)"}, "rate": {"value": 1000, "unit": "Hz"}},
    "accelerometer": {"noise_density": {"value": 0.002, "unit": "m/s^2/sqrt(Hz)"},
                      "bias": {"value": 0.01, "unit": "m/s^2"}, "rate": {"value": 1000, "unit": "Hz"}},
    "motion_capture": {"position_noise": {"value": 0.1, "unit": "mm"}, "attitude_noise": {"value": 0.1, "unit": "deg"},
                       "rate": {"value": 100, "unit": "Hz"}, "latency_beats": 1, "dropout": 0.2}}}


@pytest.fixture(scope="module")
def lqg(plants):
    """The fruit fly's LQR on the default sensors (LQG), exported in double and single."""
    return output_feedback(design(plants("fruit_fly"), "lqr"), load_sensors())


def exported(controller, tmp_path, precision="double", name="pkg", seed=0):
    export_controller(controller, tmp_path / name, precision=precision)
    return sil_estimator.load(tmp_path / name, controller, seed)


def half_range(controller):
    lim = controller.plant.limits
    return 0.5 * (lim.upper - lim.lower)


def steady_state(controller):
    """The same OutputFeedback with the steady-state gain from the first sample (no initial covariance)."""
    law = OutputFeedback(controller.law, controller.sensors, kalman=controller.kalman)
    law._estimator = Estimator(law.kalman)
    return law


def corrupt(directory, array, index, factor):
    """Multiply entry ``index`` of the C array ``array`` in mavctl_estimator_data.h by ``factor``."""
    path = directory / "mavctl_estimator_data.h"
    text = path.read_text()
    head, body = re.search(rf"(static const mavctl_real {array}\[\d+\] = \{{)([^}}]*)", text).groups()
    values = [v.strip() for v in body.split(",")]
    values[index] = repr(float(values[index].rstrip("f")) * factor)
    path.write_text(text.replace(head + body, head + ", ".join(values)))


def test_c_equals_python_on_the_default_scenarios_to_1e9_of_the_half_range(lqg, tmp_path):
    """Double precision, the time-varying recursion from the wide initial covariance (as OutputFeedback)."""
    c = exported(lqg, tmp_path)
    scenarios = load_scenarios()
    out = sil_estimator.compare(lqg, c, scenarios, ("linear",))
    assert len(out) == len(scenarios)
    assert all(d.agrees for d in out)
    assert max(d.largest_input_difference for d in out) <= 1e-9 * half_range(lqg).min()
    python = [verdict(compute_metrics(r, lqg.plant), r).passed for r in (simulate(lqg, s, "linear") for s in scenarios)]
    assert [d.passed for d in out] == python


def test_single_precision_within_its_stated_bound_and_the_same_verdicts(lqg, tmp_path):
    c = exported(lqg, tmp_path, precision="single")
    assert c.package["input_tolerance"] == pytest.approx((RELATIVE_TOLERANCE["single"] * half_range(lqg)).tolist())
    scenarios = load_scenarios()
    out = sil_estimator.compare(lqg, c, scenarios, ("linear",))
    assert all(d.agrees for d in out)          # ≤ 2e-4 of each input's half range
    assert max(d.largest_input_difference for d in out) > 1e-9   # float32 does differ: the bound is not idle
    python = [verdict(compute_metrics(r, lqg.plant), r).passed for r in (simulate(lqg, s, "linear") for s in scenarios)]
    assert [d.passed for d in out] == python


def test_every_update_path_with_accelerometer_slow_mocap_latency_and_dropouts(plants, tmp_path):
    """D ≠ 0, accelerometer biases, mocap every other sample with a latency and 20% dropouts: rows skipped
    in the time-varying recursion exactly as the Python Estimator."""
    of = output_feedback(design(plants("fruit_fly"), "lqr"), parse_sensors(RICH_SENSORS), seed=3)
    assert of.kalman.measurement.every["mocap"] > 1 and np.abs(of.kalman.D).max() > 0
    c = exported(of, tmp_path, seed=3)
    scenarios = [s for s in load_scenarios() if s.name in ("gust_side", "step_x", "initial_forward_speed")]
    out = sil_estimator.compare(of, c, scenarios, ("linear",))
    skipped = [not a.all() for _, a in of.measurements]
    assert sum(skipped) > len(skipped) / 2       # the run did skip rows
    assert all(d.agrees for d in out), out


def test_steady_state_gain_export_equals_python_and_a_corrupted_M_entry_fails(lqg, tmp_path):
    """An estimator without an initial covariance runs the steady-state gain M; one M entry changed by 1%
    makes the comparison fail on its criterion (implementation_tolerance)."""
    law = steady_state(lqg)
    assert json.loads((export_controller(law, tmp_path / "pkg").directory / "controller.json").read_text()
                      )["estimator"]["initial_covariance"] is None
    scenarios = [s for s in load_scenarios() if s.name in ("gust_side", "step_x")]
    good = sil_estimator.compare(law, sil_estimator.load(tmp_path / "pkg", law), scenarios, ("linear",))
    assert all(d.agrees for d in good)
    corrupt(tmp_path / "pkg", "EST_M", 6 * 9 + 6, 1.01)    # phi_b's gain on the mocap roll row
    bad = sil_estimator.compare(law, sil_estimator.load(tmp_path / "pkg", law), scenarios, ("linear",))
    assert not any(d.agrees for d in bad)
    assert bad[0].to_dict()["criterion"] == sil.CRITERION == "implementation_tolerance"


def test_a_corrupted_initial_covariance_fails_the_comparison(lqg, tmp_path):
    """The time-varying recursion in C: its initial covariance matters (one diagonal entry ×2 fails)."""
    export_controller(lqg, tmp_path / "pkg")
    corrupt(tmp_path / "pkg", "EST_P0", 6 * 24 + 6, 2.0)
    gust = [s for s in load_scenarios() if s.name == "mode5_roll_oscillation"]
    (d,) = sil_estimator.compare(lqg, sil_estimator.load(tmp_path / "pkg", lqg), gust, ("linear",))
    assert not d.agrees


def test_the_c_in_the_loop_measures_as_python_and_keeps_the_verdicts(lqg, tmp_path):
    """Without the replay the C runs on its own seeded sensors: the same measurements as the Python
    OutputFeedback at the first sample, the same verdicts."""
    c = exported(lqg, tmp_path)
    for s in [s for s in load_scenarios() if s.name in ("gust_side", "initial_forward_speed")]:
        rc, rp = simulate(c, s, "linear", plant=lqg.plant), simulate(lqg, s, "linear")
        np.testing.assert_array_equal(c.measurements[0][1], lqg.measurements[0][1])
        np.testing.assert_allclose(c.measurements[0][0][c.measurements[0][1]],
                                   lqg.measurements[0][0][lqg.measurements[0][1]], rtol=0, atol=1e-15)
        assert verdict(compute_metrics(rc, lqg.plant), rc).passed == verdict(compute_metrics(rp, lqg.plant), rp).passed


def test_the_header_and_the_json_document_the_measurement_vector(lqg, tmp_path):
    export_controller(lqg, tmp_path / "pkg")
    header = (tmp_path / "pkg" / "mavctl_estimator.h").read_text()
    mm = lqg.kalman.measurement
    assert f"#define MAVCTL_NY {len(mm.outputs)}" in header
    for i, (name, unit) in enumerate(zip(mm.outputs, measurement_units(lqg.kalman))):
        assert re.search(rf"\b{i}\s+{name}\s+\[{re.escape(unit)}\]", header), name
    assert measurement_units(lqg.kalman)[:3] == ["rad/s"] * 3 and "mocap: every 1 sample(s), latency 1" in header
    est = controller_json(lqg)["estimator"]
    assert [r["name"] for r in est["measurements"]] == list(mm.outputs)
    assert np.allclose(est["M"], lqg.kalman.M) and np.allclose(est["initial_covariance"],
                                                               vars(lqg)["_estimator"].initial_covariance)


def test_what_cannot_be_exported_is_refused(lqg, plants, tmp_path):
    class EKFLike(Estimator):
        pass
    ekf = OutputFeedback(lqg.law, lqg.sensors, kalman=lqg.kalman)
    ekf._estimator = EKFLike(lqg.kalman)
    with pytest.raises(ExportError, match="estimator .*cannot be exported"):
        export_controller(ekf, tmp_path / "a")
    behind = OutputFeedback(WithActuators(lqg.law, load_actuators_default(tmp_path)), lqg.sensors, kalman=lqg.kalman)
    with pytest.raises(ExportError, match="WithActuators.*cannot be exported"):
        export_controller(behind, tmp_path / "b")
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()


def load_actuators_default(tmp_path):
    path = tmp_path / "act.toml"
    path.write_text('schema = 1\n[actuators.stroke_amplitude]\norder = 1\nbandwidth = { value = 100, unit = "Hz" }\n')
    return load_actuators(path)


def test_a_package_and_a_law_that_do_not_match_are_refused(lqg, tmp_path):
    export_controller(lqg, tmp_path / "est")
    export_controller(lqg.law, tmp_path / "plain")
    with pytest.raises(ExportError, match="holds an estimator"):
        sil_estimator.load(tmp_path / "est", lqg.law)
    with pytest.raises(ExportError, match="has no estimator: re-export"):
        sil_estimator.load(tmp_path / "plain", lqg)
    other = output_feedback(lqg.law, parse_sensors(RICH_SENSORS))
    with pytest.raises(ExportError, match="re-export"):
        sil_estimator.load(tmp_path / "est", other)


@pytest.mark.slow
def test_cli_export_with_sensors_then_verify_compare_impl(cli, tmp_path):
    done = cli("export", "fruit_fly", "lqr", "--sensors", "default", "-o", str(tmp_path / "pkg"), "--json")
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout)["estimator"] is True
    args = ("verify", "fruit_fly", "lqr", "--sensors", "default", "--controller-impl", "c", str(tmp_path / "pkg"),
            "--compare-impl", "--fidelity", "linear", "--scenario", "gust_side", "--no-margins", "--json")
    done = cli(*args)
    assert done.returncode == 0, done.stderr
    (d,) = json.loads(done.stdout)["implementation_comparison"]
    assert d["agrees"] and d["largest_input_difference"] <= 1e-10
    corrupt(tmp_path / "pkg", "EST_C", 3, 1.05)   # the gyro p row's gain on p: 1 → 1.05
    done = cli(*args)
    assert done.returncode == 1
    (d,) = json.loads(done.stdout)["implementation_comparison"]
    assert not d["agrees"] and d["criterion"] == "implementation_tolerance"


@pytest.mark.parametrize("args, message", [
    (("--sensors", "no_such_file.toml"), "no_such_file.toml"),
])
def test_cli_export_bad_sensors_is_one_line_exit_2(cli, tmp_path, args, message):
    done = cli("export", "fruit_fly", "lqr", "-o", str(tmp_path / "pkg"), *args)
    assert done.returncode == 2 and message in done.stderr and len(done.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "pkg").exists()


def test_cli_estimator_export_without_sensors_in_verify_is_refused(cli, lqg, tmp_path):
    export_controller(lqg, tmp_path / "pkg")
    done = cli("verify", "fruit_fly", "lqr", "--controller-impl", "c", str(tmp_path / "pkg"), "--fidelity", "linear",
               "--scenario", "gust_side", "--no-margins")
    assert done.returncode == 2 and "holds an estimator" in done.stderr


def test_mpc_on_the_estimate_exports_with_its_estimator(plants, tmp_path):
    """MPC on the estimate (issue 16's second controller): the estimator composes with OSQP's generated
    solver; the C equals Python within the MPC's own tolerance (10 eps_abs of the half range)."""
    of = output_feedback(design(plants("fruit_fly"), "mpc"), load_sensors())
    c = exported(of, tmp_path)
    assert np.all(np.asarray(c.package["input_tolerance"]) >= RELATIVE_TOLERANCE["double"] * half_range(of))
    scenarios = [s for s in load_scenarios() if s.name in ("gust_side", "step_x")]
    out = sil_estimator.compare(of, c, scenarios, ("linear",))
    assert all(d.agrees for d in out) and all(d.passed for d in out)


@pytest.mark.parametrize("species", ["hawkmoth", "stalk_eyed_fly", "bumblebee"])
def test_the_other_vehicles_c_equals_python(plants, species, tmp_path):
    """Other sample times and estimator sizes (the hawkmoth's 4 ms latency is no whole beat: no delay line)."""
    of = output_feedback(design(plants(species), "lqr"), load_sensors())
    c = exported(of, tmp_path)
    scenarios = [s for s in load_scenarios() if s.name in ("gust_side", "step_x", "turbulence")]
    out = sil_estimator.compare(of, c, scenarios, ("linear",))
    assert max(d.largest_share for d in out) <= 1.0
    assert max(d.largest_input_difference for d in out) <= 1e-9 * half_range(of).min()


@pytest.mark.skipif(shutil.which("make") is None, reason="make is not installed")
def test_make_builds_the_measured_example_and_it_prints_pythons_inputs(lqg, tmp_path):
    """``make -C DIR`` (-Werror) builds main.c, which runs mavctl_step_measured three times on a rolled
    hover as every sensor reports it; the Python OutputFeedback fed the same measurements gives the same."""
    import subprocess

    export_controller(lqg, tmp_path / "pkg")
    subprocess.run(["make", "-s", "-C", str(tmp_path / "pkg")], check=True, capture_output=True)
    printed = subprocess.run([str(tmp_path / "pkg" / "mavctl_example")], check=True, capture_output=True, text=True)
    c_inputs = [[float(v) for v in line.split(":")[1].split()] for line in printed.stdout.splitlines()[:3]]
    mm = lqg.kalman.measurement
    y = np.array([0.1 if n.endswith("_phi_b") else 0.0 for n in mm.outputs])

    class Constant:   # every row delivered, the same values each sample
        def measure(self, x, u):
            return y.copy(), np.ones(len(y), dtype=bool)

        def reset(self):
            pass
    law = OutputFeedback(lqg.law, lqg.sensors, kalman=lqg.kalman)
    law._sampler = Constant()
    law.reset()
    python = [law.step(np.zeros(12)) for _ in range(3)]
    np.testing.assert_allclose(c_inputs, python, rtol=1e-8, atol=1e-15)


def test_the_bundled_lqg_spec_exports_its_estimator_and_matches_python(plants, tmp_path):
    """``mavctl export PLANT lqg`` needs no --sensors: the spec's law runs on its estimate, so its Kalman
    filter is exported with it, and the C equals Python on the step and the turbulence."""
    law = design(plants("fruit_fly"), "lqg")
    assert isinstance(law, OutputFeedback) and type(law.filter) is Estimator
    c = exported(law, tmp_path, name="lqg")
    assert c.package["estimator"] is not None
    scenarios = [s for s in load_scenarios() if s.name in ("step_x", "turbulence")]
    out = sil_estimator.compare(law, c, scenarios, ("linear",))
    assert len(out) == 2 and all(d.agrees for d in out)
    assert max(d.largest_input_difference for d in out) <= 1e-9 * half_range(law).min()


def test_the_ekf_is_refused_by_name(lqg, tmp_path):
    ekf = output_feedback(lqg.law, lqg.sensors, estimator="ekf")
    with pytest.raises(ExportError, match="ExtendedKalman.*cannot be exported"):
        export_controller(ekf, tmp_path / "ekf")
    assert not (tmp_path / "ekf").exists()
