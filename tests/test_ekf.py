"""The extended Kalman filter on the averaged model, the lqg spec, and output feedback's acceptance (issue 16)."""

import dataclasses

import numpy as np
import pytest

from mavctl.closed_loop import simulate
from mavctl.controllers import design, design_for, load_spec
from mavctl.controllers.spec import parse_spec
from mavctl.ekf import ExtendedKalman, beat_jacobian
from mavctl.errors import ArgumentError, SpecFileError
from mavctl.estimator import Estimator
from mavctl.output_feedback import OutputFeedback, initial_covariance, output_feedback
from mavctl.plant import build_plant
from mavctl.scales import noise_scales
from mavctl.scenarios import load_scenarios, parse_scenarios
from mavctl.sensors import load_sensors
from mavctl.simulators import stepper
from mavctl.verify import verify

DEFAULT = load_sensors()
SCENARIOS = {s.name: s for s in load_scenarios()}
VEHICLES = ["fruit_fly", "hawkmoth", "stalk_eyed_fly", "bumblebee"]


@pytest.fixture(scope="module")
def lqr():
    return design_for("hawkmoth", "lqr")


def _jacobians(plant, x, u=None, wind=None):
    f = beat_jacobian(stepper(plant, "averaged").f)
    params = plant.trim_params if u is None else plant.trim_params + u
    return [np.array(v) for v in f(x, params, np.zeros(3) if wind is None else wind)]


def test_the_jacobian_is_the_finite_difference_of_the_beat():
    """Away from hover (0.2 rad of roll and pitch, 0.1 U, a wind): ∂x_next/∂x and ∂x_next/∂wind against
    central differences, 1e-6 of the largest entry."""
    plant = build_plant("fruit_fly")
    U = plant.vehicle.mean_flapping_speed
    x = np.array([0.1 * U, -0.05 * U, 0.02 * U, 3.0, -2.0, 1.0, 0.2, -0.2, 0.3, 0.0, 0.0, 0.0])
    wind = np.array([0.05, -0.02, 0.01]) * U
    _, F, G = _jacobians(plant, x, wind=wind)
    beat = stepper(plant, "averaged").f
    scale = np.abs(x) + 1e-3 * np.r_[U * np.ones(3), np.ones(9)]
    for J, base, arg in ((F, x, 0), (G, wind, 2)):
        fd = np.zeros_like(J)
        for j in range(len(base)):
            h = 1e-6 * (scale[j] if arg == 0 else U)
            args = [x, plant.trim_params, wind]
            plus, minus = base.copy(), base.copy()
            plus[j] += h
            minus[j] -= h
            args[arg] = plus
            a = np.array(beat(*args)).ravel()
            args[arg] = minus
            b = np.array(beat(*args)).ravel()
            fd[:, j] = (a - b) / (2 * h)
        assert np.abs(J - fd).max() < 1e-6 * np.abs(J).max()


@pytest.mark.parametrize("vehicle, tolerance", [("fruit_fly", 0.006), ("hawkmoth", 0.035)])
def test_at_hover_the_jacobian_is_the_plants_zoh_matrix(vehicle, tolerance):
    """The averaged map's Jacobian at hover against the Kalman filter's ZOH plant block (the design
    plant's A): they differ by the averaged fidelity's RK4 and quadrature error (measured, in the
    Frobenius norm: 0.18 % fruit fly, 0.03 % hawkmoth, whose fastest mode takes two RK4 steps; 0.4 % and
    2.9 % with the 12-node average before the defect correction)."""
    plant = build_plant(vehicle)
    k = OutputFeedback(design_for(vehicle, "lqr"), DEFAULT).kalman
    x_next, F, G = _jacobians(plant, np.zeros(12))
    assert np.abs(x_next).max() < 1e-7                         # hover is the averaged model's equilibrium
    Ad, Ed = k.A[:12, :12], k.A[:12, 12:15]
    assert np.linalg.norm(F - Ad) < tolerance * np.linalg.norm(Ad)
    assert np.linalg.norm(G - Ed) < tolerance * np.linalg.norm(Ed)


@pytest.mark.parametrize("eps", [1e-2, 1e-3])
def test_on_small_motions_the_ekf_is_the_linear_recursion(lqr, eps):
    """The measurements and inputs of a pitch-oscillation run scaled by eps, fed to the EKF and to the
    linear filter's time-varying recursion on the averaged map's hover Jacobian: the estimates agree
    to 20 eps of their size (the EKF's model is that Jacobian plus O(motion²))."""
    plant = lqr.plant
    f = output_feedback(lqr, DEFAULT)
    run = simulate(f, SCENARIOS["mode2_pitch_oscillation"], "linear")
    _, F, G = _jacobians(plant, np.zeros(12))
    A = f.kalman.A.copy()
    A[:12, :12], A[:12, 12:15] = F, G
    P0 = initial_covariance(f.kalman, plant)
    kf = Estimator(dataclasses.replace(f.kalman, A=A), P0)
    ekf = ExtendedKalman(f.kalman, plant, P0)
    s = noise_scales(plant.vehicle, plant.flap_frequency)
    diff, size = 0.0, 0.0
    for k, (y, ok) in enumerate(f.measurements):
        a, b = kf.update(eps * np.nan_to_num(y), ok), ekf.update(eps * np.nan_to_num(y), ok)
        diff, size = max(diff, np.max(np.abs(a - b) / s)), max(size, np.max(np.abs(a) / s))
        kf.predict(eps * run.u[k])
        ekf.predict(eps * run.u[k])
    assert diff < 20 * eps * size


def test_on_a_large_motion_the_ekf_estimates_better(lqr):
    """A 30° initial pitch at the averaged fidelity (hawkmoth): the EKF's RMS estimation error (body
    velocities, rates, attitude, each ÷ its noise scale) is below half the linear filter's (measured:
    0.0043 against 0.016)."""
    scenario = parse_scenarios({"schema": 1, "scenario": [{"name": "pitch30", "kind": "initial", "beats": 60,
                                                            "state": "theta_b",
                                                            "amplitude": {"value": 30, "unit": "deg"}}]})[0]
    s = noise_scales(lqr.plant.vehicle, lqr.plant.flap_frequency)
    rms = {}
    for kind in ("kalman", "ekf"):
        f = output_feedback(lqr, DEFAULT, estimator=kind)
        run = simulate(f, scenario, "averaged")
        assert not run.diverged
        e = (np.array(f.estimates) - run.x[:len(f.estimates)]) / s
        rms[kind] = float(np.sqrt(np.mean(e[:, :9] ** 2)))
    assert rms["ekf"] < 0.5 * rms["kalman"], rms


def test_an_unknown_estimator_is_refused(lqr):
    with pytest.raises(ArgumentError, match="estimator 'ukf' is not known"):
        output_feedback(lqr, DEFAULT, estimator="ukf")


# -- the lqg spec --------------------------------------------------------------------------

def test_lqg_is_the_lqr_of_its_weights_on_the_estimate():
    plant = build_plant("fruit_fly")
    lqg = design(plant, "lqg")
    spec = load_spec("lqg")
    assert spec.weights == load_spec("lqr").weights      # LQG is the bundled LQR on the estimate
    assert isinstance(lqg, OutputFeedback) and lqg.name == "lqg" and lqg.estimator == "kalman"
    lqr = design(plant, dataclasses.replace(spec, type="lqr", estimator=None))
    np.testing.assert_array_equal(lqg.K, lqr.K)
    assert lqg.sensors == DEFAULT
    ekf = design(plant, dataclasses.replace(spec, estimator=dataclasses.replace(spec.estimator, kind="ekf",
                                                                                 wind_noise=0.0)))
    assert isinstance(ekf._estimator, ExtendedKalman) and "wind_x" not in ekf.kalman.states


GOOD = {"schema": 1, "name": "g", "type": "lqg", "estimator": {"sensors": "default", "kind": "kalman"}}


def test_a_sensor_file_relative_to_the_spec(tmp_path):
    gyro = ('schema = 1\n[sensors]\nname = "g"\n[sensors.gyro]\nrate = { value = 1000, unit = "Hz" }\n'
            'noise_density = { value = 0.01, unit = "deg/s/sqrt(Hz)" }\n')
    mocap = ('[sensors.motion_capture]\nposition_noise = { value = 0.2, unit = "mm" }\nlatency_beats = 0\n'
             'attitude_noise = { value = 0.2, unit = "deg" }\nrate = { value = 200, unit = "Hz" }\n')
    (tmp_path / "s.toml").write_text(gyro + mocap)
    spec = parse_spec({**GOOD, "estimator": {"sensors": "s.toml"}}, tmp_path / "g.toml")
    assert spec.estimator.sensors == str(tmp_path / "s.toml")
    assert design(build_plant("hawkmoth"), spec).sensors.motion_capture.rate == 200
    (tmp_path / "s.toml").write_text(gyro)          # a gyro alone cannot see position: one clear error
    with pytest.raises(ArgumentError, match="sensor set 'g': no Kalman filter on .*add motion capture") as err:
        design(build_plant("hawkmoth"), spec)
    assert "\n" not in str(err.value)


@pytest.mark.parametrize("change, key", [
    ({"estimator": {"kind": "ukf"}}, "estimator.kind"),
    ({"estimator": {"sensors": "missing.toml"}}, "estimator.sensors"),
    ({"estimator": {"process_noise": -1}}, "estimator.process_noise"),
    ({"estimator": {"wind_noise": -0.1}}, "estimator.wind_noise"),
    ({"estimator": {"gain": 1}}, "estimator.gain"),
    ({"estimator": "kalman"}, "estimator"),
    ({"type": "lqr"}, "estimator"),
])
def test_bad_estimator_tables_get_one_line_errors(tmp_path, change, key):
    with pytest.raises(SpecFileError) as err:
        parse_spec({**GOOD, **change}, tmp_path / "g.toml")
    message = str(err.value)
    assert message.startswith(f"{tmp_path / 'g.toml'}: {key}") and "\n" not in message


# -- acceptance: every vehicle x {LQG, MPC on the estimate} passes the default scenarios ------

def _failures(result):
    return [(r.scenario, r.fidelity, [f.criterion for f in r.failures]) for r in result.runs if not r.passed]


@pytest.mark.slow
@pytest.mark.parametrize("vehicle", VEHICLES)
def test_lqg_passes_the_default_scenarios(vehicle):
    """The lqg spec (LQR on the Kalman estimate of the default sensors), linear and averaged fidelities."""
    result = verify(design_for(vehicle, "lqg"), fidelities=("linear", "averaged"), margins=False)
    assert result.passed, _failures(result)


@pytest.mark.slow
@pytest.mark.parametrize("vehicle", VEHICLES)
def test_mpc_on_the_estimate_passes_the_default_scenarios(vehicle):
    """The bundled mpc spec on the Kalman estimate of the default sensors, linear and averaged fidelities
    (with the position weight 0.7 R before, the bumblebee's initial forward speed settled in 103 beats
    > 100: README "Position weight")."""
    result = verify(output_feedback(design_for(vehicle, "mpc"), DEFAULT), fidelities=("linear", "averaged"),
                    margins=False)
    assert result.passed, _failures(result)


def test_cli_verify_with_the_ekf_and_the_lqg_spec(capsys):
    from mavctl.cli import main

    assert main(["verify", "hawkmoth", "lqr", "--sensors", "default", "--estimator", "ekf", "--fidelity",
                 "averaged", "--scenario", "step_x", "--no-margins", "--json"]) == 0
    assert '"estimator": "ekf"' in capsys.readouterr().out
    assert main(["verify", "hawkmoth", "lqg", "--fidelity", "linear", "--scenario", "step_x", "--no-margins"]) == 0
    assert "PASS" in capsys.readouterr().out
    assert main(["verify", "hawkmoth", "lqr", "--estimator", "ekf", "--fidelity", "linear"]) == 2
    err = capsys.readouterr().err.strip()
    assert "--estimator goes with --sensors" in err and "\n" not in err


def test_cli_design_of_the_lqg_spec_shows_its_type_sensors_and_estimator(capsys):
    """``mavctl design PLANT lqg`` names the spec's type (not the LQR inside) and the estimator it runs on;
    the JSON carries the same: the filter's rate and states are those of the design's KalmanDesign."""
    import json

    from mavctl.cli import main
    from mavctl.controllers import design_for

    assert main(["design", "fruit_fly", "lqg"]) == 0
    out = capsys.readouterr().out
    assert out.splitlines()[0].startswith("fruit_fly: lqg controller 'lqg'")
    assert "Estimator (the law runs on the estimate" in out and "motion capture" in out and "gyro" in out
    assert main(["design", "fruit_fly", "lqg", "--json"]) == 0
    est = json.loads(capsys.readouterr().out)["spec"]["estimator"]
    law = design_for("fruit_fly", "lqg")
    assert est["kind"] == "kalman" and est["states"] == list(law.kalman.states)
    assert est["rate_hz"] == pytest.approx(1.0 / law.kalman.dt)
    assert main(["design", "fruit_fly", "lqr"]) == 0
    assert "Estimator" not in capsys.readouterr().out
