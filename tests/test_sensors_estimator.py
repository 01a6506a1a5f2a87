"""Sensors, the steady-state Kalman filter, output feedback and actuator dynamics (issue 16)."""

import dataclasses

import control
import numpy as np
import pytest

from mavctl.actuators import WithActuators, parse_actuators
from mavctl.closed_loop import simulate
from mavctl.controllers import design_for
from mavctl.errors import SpecFileError
from mavctl.estimator import Estimator, design_kalman
from mavctl.metrics import compute_metrics, verdict
from mavctl.output_feedback import output_feedback
from mavctl.plant import build_plant
from mavctl.scenarios import load_scenarios
from mavctl.sensors import SensorSampler, load_sensors, measurement_model, parse_sensors
from mavctl.signals import STATE_INDEX

DEFAULT = load_sensors()


@pytest.fixture(scope="module")
def plant():
    return build_plant("hawkmoth")


@pytest.fixture(scope="module")
def lqr():
    return design_for("fruit_fly", "lqr")


def _latency(beats):
    mocap = dataclasses.replace(DEFAULT.motion_capture, latency_beats=beats, latency_time=None)
    return dataclasses.replace(DEFAULT, motion_capture=mocap)


def test_default_set_is_the_documented_one():
    assert DEFAULT.gyro.rate == 1000 and DEFAULT.motion_capture.rate == 500
    assert DEFAULT.motion_capture.position_noise == pytest.approx(1e-4)
    assert np.degrees(DEFAULT.motion_capture.attitude_noise) == pytest.approx(0.1)


def test_gain_matches_dlqe_and_the_riccati_identity(plant):
    k = design_kalman(_latency(2), plant)
    L, P, _ = control.dlqe(k.A, np.eye(len(k.states)), k.C, k.Q, k.R)
    np.testing.assert_allclose(k.L, L, rtol=1e-9, atol=1e-12 * np.abs(L).max())
    A, C, R, Q, P = k.A, k.C, k.R, k.Q, k.P
    S = C @ P @ C.T + R
    residual = A @ P @ A.T - A @ P @ C.T @ np.linalg.solve(S, C @ P @ A.T) + Q - P
    assert np.abs(residual).max() < 1e-9 * np.abs(P).max()
    np.testing.assert_allclose(k.L, A @ k.M, atol=1e-9 * np.abs(k.L).max())
    assert np.all(np.abs(np.linalg.eigvals(A - k.L @ C)) < 1)


def test_error_covariance_matches_the_prediction(plant):
    """Linear truth with the design's own noise: the normalised estimation error squared
    e' P_f^-1 e has the chi-square mean N (the augmented state dimension) within 5 %, and each
    plant state's error variance is its predicted one within 15 % (20 000 samples)."""
    k = design_kalman(_latency(1), plant)
    est = Estimator(k)
    rng = np.random.default_rng(1)
    N, p = len(k.states), len(k.R)
    # hover is unstable: close the loop on the estimate (the error does not depend on the input)
    K, _, _ = control.dlqr(k.A[:12, :12], k.B[:12], np.eye(12), np.eye(k.B.shape[1]))
    qstd, rstd = np.sqrt(np.diag(k.Q)), np.sqrt(np.diag(k.R))   # Q and R are diagonal
    z = np.zeros(N)
    errors = []
    for step in range(21000):
        x_hat = est.update(k.C @ z + rstd * rng.standard_normal(p))
        if step >= 1000:
            errors.append(z - est.state)
        u = -K @ x_hat
        est.predict(u)
        z = k.A @ z + k.B @ u + qstd * rng.standard_normal(N)
    e = np.array(errors)
    nees = np.einsum("ki,ij,kj->k", e, np.linalg.inv(k.P_filtered), e)
    assert nees.mean() == pytest.approx(N, rel=0.05)
    ratio = e[:, :12].var(axis=0) / np.diag(k.P_filtered)[:12]
    np.testing.assert_allclose(ratio, 1.0, rtol=0.15)


@pytest.mark.parametrize("beats", [0, 1, 3])
def test_latency_shifts_the_measured_signal_by_whole_beats(plant, beats):
    quiet = dataclasses.replace(_latency(beats), gyro=None)
    mocap = dataclasses.replace(quiet.motion_capture, position_noise=0.0, attitude_noise=0.0)
    mm = measurement_model(dataclasses.replace(quiet, motion_capture=mocap), plant)
    sampler = SensorSampler(mm)
    xs = np.random.default_rng(0).standard_normal((12, 12))
    out = [sampler.measure(x, np.zeros(len(plant.inputs))) for x in xs]
    for j, (y, ok) in enumerate(out):
        assert ok.all() == (j >= beats)
        if j >= beats:
            assert y[mm.outputs.index("mocap_x")] == xs[j - beats][STATE_INDEX["x"]]
            assert y[mm.outputs.index("mocap_theta_b")] == xs[j - beats][STATE_INDEX["theta_b"]]


def test_latency_in_ms_rounds_to_beats(plant):
    mm = measurement_model(DEFAULT, plant)            # 4 ms at 26 Hz = 0.1 beat
    assert mm.latency["mocap"] == 0
    assert measurement_model(DEFAULT, build_plant("fruit_fly")).latency["mocap"] == 1   # 4 ms × 218 Hz


def test_output_feedback_runs_and_is_seeded(lqr):
    scenario = {s.name: s for s in load_scenarios()}["step_x"]
    a = simulate(output_feedback(lqr, DEFAULT), scenario, "linear")
    b = simulate(output_feedback(lqr, DEFAULT), scenario, "linear")
    full = simulate(lqr, scenario, "linear")
    assert not a.diverged
    np.testing.assert_array_equal(a.x, b.x)
    assert np.abs(a.x[-1, STATE_INDEX["x"]] - full.x[-1, STATE_INDEX["x"]]) < 0.05 * lqr.plant.vehicle.wing_length


def _actuators(**table):
    return parse_actuators({"schema": 1, "actuators": table})


def test_infinite_bandwidth_recovers_the_direct_loop(lqr):
    fast = _actuators(**{name: {"order": 1 + j % 2, "bandwidth": {"value": 1e7, "unit": "Hz"}}
                         for j, name in enumerate(lqr.inputs)})
    for name in ("step_x", "mode2_pitch_oscillation"):
        scenario = {s.name: s for s in load_scenarios()}[name]
        a, b = simulate(lqr, scenario, "linear"), simulate(WithActuators(lqr, fast), scenario, "linear")
        assert np.nanmax(np.abs(a.x - b.x)) < 1e-9 * np.nanmax(np.abs(a.x))
        assert np.nanmax(np.abs(a.u - b.u)) < 1e-9 * np.nanmax(np.abs(a.u))


def test_too_slow_actuator_fails_the_default_controller(lqr):
    slow = _actuators(**{name: {"bandwidth_per_beat": 0.01} for name in lqr.inputs})
    scenario = {s.name: s for s in load_scenarios()}["step_x"]
    run = simulate(WithActuators(lqr, slow), scenario, "linear")
    failed = {f.criterion for f in verdict(compute_metrics(run, lqr.plant), run).failures}
    assert "settle_wingbeats" in failed


def test_deadband_and_rate_limit(lqr):
    class Ramp:
        inputs, dt, plant, name = lqr.inputs, None, lqr.plant, "ramp"
        k = 0

        def reset(self):
            self.k = 0

        def step(self, x, reference=None):
            self.k += 1
            return np.full(len(self.inputs), 1e-3 * self.k)

    law = WithActuators(Ramp(), _actuators(stroke_amplitude={"bandwidth": {"value": 1e7, "unit": "Hz"},
                                                             "deadband": 2.5e-3},
                                           stroke_offset={"bandwidth": {"value": 1e7, "unit": "Hz"},
                                                          "rate_limit": 0.5e-3 * lqr.plant.flap_frequency}))
    out = np.array([law.step(np.zeros(12)) for _ in range(6)])
    np.testing.assert_allclose(out[:, 0], [0, 0, 3e-3, 3e-3, 3e-3, 6e-3], atol=1e-15)
    np.testing.assert_allclose(out[:, 2], 0.5e-3 * np.arange(1, 7), atol=1e-15)


GOOD = {"schema": 1, "sensors": {"name": "s", "gyro": {"noise_density": {"value": 0.01, "unit": "deg/s/sqrt(Hz)"},
                                                        "rate": {"value": 1000, "unit": "Hz"}}}}


@pytest.mark.parametrize("change, key", [
    ({"name": "bad name"}, "sensors.name"),
    ({"gyro": {"rate": {"value": 1000, "unit": "Hz"}}}, "sensors.gyro.noise_density"),
    ({"gyro": {"noise_density": {"value": 0.01, "unit": "deg/s"}, "rate": {"value": 1, "unit": "Hz"}}},
     "sensors.gyro.noise_density"),
    ({"motion_capture": {"position_noise": {"value": 0.1, "unit": "mm"}, "attitude_noise": {"value": 0.1, "unit": "deg"},
                         "rate": {"value": 500, "unit": "Hz"}}}, "sensors.motion_capture"),
    ({"motion_capture": {"position_noise": {"value": 0.1, "unit": "mm"}, "attitude_noise": {"value": 0.1, "unit": "deg"},
                         "rate": {"value": 500, "unit": "Hz"}, "latency_beats": 1, "dropout": 1.0}},
     "sensors.motion_capture.dropout"),
    ({"gyro": None}, "sensors"),
    ({"magnetometer": {}}, "sensors.magnetometer"),
])
def test_bad_sensor_tables_get_one_line_errors(change, key):
    data = {"schema": 1, "sensors": {**GOOD["sensors"], **change}}
    data["sensors"] = {k: v for k, v in data["sensors"].items() if v is not None}
    with pytest.raises(SpecFileError) as err:
        parse_sensors(data, "s.toml")
    assert str(err.value).startswith(f"s.toml: {key}") and "\n" not in str(err.value)


@pytest.mark.parametrize("table, key", [
    ({"flap_frequency": {"bandwidth_per_beat": 1}}, "actuators.flap_frequency"),
    ({"stroke_offset": {}}, "actuators.stroke_offset"),
    ({"stroke_offset": {"bandwidth_per_beat": 1, "bandwidth": {"value": 1, "unit": "Hz"}}}, "actuators.stroke_offset"),
    ({"stroke_offset": {"bandwidth_per_beat": -1}}, "actuators.stroke_offset.bandwidth_per_beat"),
    ({"stroke_offset": {"bandwidth_per_beat": 1, "order": 3}}, "actuators.stroke_offset.order"),
    ({}, "actuators"),
])
def test_bad_actuator_tables_get_one_line_errors(table, key):
    with pytest.raises(SpecFileError) as err:
        parse_actuators({"schema": 1, "actuators": table}, "a.toml")
    assert str(err.value).startswith(f"a.toml: {key}") and "\n" not in str(err.value)


def test_the_estimator_sees_the_applied_not_the_commanded_input(lqr):
    """A command beyond the range is clipped before the filter's prediction, as the closed loop clips it."""
    law = output_feedback(lqr, DEFAULT)
    law.reset()
    big = 10 * np.asarray(lqr.plant.limits.upper)
    assert np.all(law._applied(big) <= lqr.plant.limits.upper)


def test_cli_verify_with_sensors_and_actuators(tmp_path, capsys):
    from mavctl.cli import main

    actuators = tmp_path / "actuators.toml"
    actuators.write_text('schema = 1\n[actuators.stroke_offset]\norder = 2\nbandwidth = { value = 2000, unit = "Hz" }\n')
    assert main(["verify", "hawkmoth", "lqr", "--sensors", "default", "--actuators", str(actuators),
                 "--fidelity", "linear", "--scenario", "step_x", "--no-margins"]) == 0
    assert "PASS" in capsys.readouterr().out
    bad = tmp_path / "bad.toml"
    bad.write_text('schema = 1\n[actuators.stroke_offset]\norder = 2\n')
    assert main(["verify", "hawkmoth", "lqr", "--actuators", str(bad), "--fidelity", "linear"]) == 2
    err = capsys.readouterr().err.strip()
    assert "actuators.stroke_offset" in err and "\n" not in err


def test_accelerometer_measures_specific_force_not_gravity(plant):
    acc = parse_sensors({"schema": 1, "sensors": {
        "name": "imu", "gyro": GOOD["sensors"]["gyro"],
        "accelerometer": {"noise_density": {"value": 100, "unit": "ug/sqrt(Hz)"}, "rate": {"value": 1000, "unit": "Hz"}}}})
    mm = measurement_model(acc, plant)
    rows = mm.groups["accel"]
    tilted = np.zeros(12)
    tilted[STATE_INDEX["theta_b"]] = 0.1          # at rest, tilted: the velocity changes (gravity), no specific force
    assert np.all(mm.C[rows] @ tilted == 0)
    assert np.abs(np.asarray(plant.A)[:3] @ tilted).max() > 0.5
    moving = np.zeros(12)
    moving[STATE_INDEX["u"]] = 0.1                # a forward speed: the drag is a specific force
    np.testing.assert_allclose(mm.C[rows] @ moving, np.asarray(plant.A)[:3] @ moving)
    np.testing.assert_allclose(mm.D[rows], np.asarray(plant.B)[:3])
    assert mm.noise_std[rows][0] == pytest.approx(100 * 9.81e-6 * np.sqrt(500))


def test_a_slow_sensor_delivers_every_few_samples_and_dropouts_are_seeded():
    fly = build_plant("fruit_fly")                                   # 218 Hz
    slow = dataclasses.replace(DEFAULT, gyro=dataclasses.replace(DEFAULT.gyro, rate=50.0),
                               motion_capture=dataclasses.replace(DEFAULT.motion_capture, dropout=0.3))
    mm = measurement_model(slow, fly)
    assert mm.every["gyro"] == 4                                     # round(218 / 50)
    sampler = SensorSampler(mm, seed=3)
    avail = np.array([sampler.measure(np.zeros(12), np.zeros(4))[1] for _ in range(400)])
    assert np.array_equal(avail[:, mm.groups["gyro"].start], np.arange(400) % 4 == 0)
    lost = 1 - avail[1:, mm.groups["mocap"].start].mean()            # after the one-beat latency
    assert lost == pytest.approx(0.3, abs=0.07)
    sampler.reset()
    again = np.array([sampler.measure(np.zeros(12), np.zeros(4))[1] for _ in range(400)])
    assert np.array_equal(avail, again)
