"""Actuator dynamics in the vehicle file (issue 16, part 3): parsed by mavctl.actuators' parser, always
simulated in the closed loop, replaced by an explicit actuator model, named in the report data and in
``verify --json``."""

import json
import tomllib

import numpy as np
import pytest

from mavctl import _files
from mavctl.actuators import WithActuators, behind_actuators, behind_vehicle_actuators, parse_actuators
from mavctl.closed_loop import simulate
from mavctl.closed_loop_batch import simulate_many
from mavctl.controllers import design_for
from mavctl.errors import VehicleFileError
from mavctl.metrics import compute_metrics, verdict
from mavctl.scenarios import load_scenarios
from mavctl.vehicle import bundled_vehicles, load_vehicle, parse_vehicle

FAST = {"bandwidth": {"value": 1e7, "unit": "Hz"}}     # 1e7 Hz against the fruit fly's 218 Hz beat
SLOW = {"bandwidth_per_beat": 0.01}                     # a time constant of 16 wingbeats
SCENARIOS = {s.name: s for s in load_scenarios()}


def _fruit_fly(**dynamics) -> dict:
    """The bundled fruit fly's file as a dict, with ``dynamics[input]`` added to ``[actuators.<input>]``."""
    data = tomllib.loads(_files.resolve("fruit_fly", "plants", VehicleFileError).read_text())
    for name, keys in dynamics.items():
        data["actuators"][name].update(keys)
    return data


def _vehicle(path="fly.toml", **dynamics):
    return parse_vehicle(_fruit_fly(**dynamics), path)


def _every_input(keys_of):
    inputs = load_vehicle("fruit_fly").inputs
    return {name: keys_of(j) for j, name in enumerate(inputs)}


@pytest.fixture(scope="module")
def ideal():
    return design_for("fruit_fly", "lqr")


@pytest.fixture(scope="module")
def slow_vehicle():
    return _vehicle(**_every_input(lambda j: dict(SLOW)))


def test_the_bundled_vehicles_have_ideal_actuators():
    """No sourced actuator dynamics for them: they stay ideal."""
    assert all(load_vehicle(n).actuator_dynamics is None for n in bundled_vehicles())


def test_dynamics_keys_parse_into_the_actuator_set():
    v = _vehicle(stroke_amplitude={"order": 2, "bandwidth": {"value": 40, "unit": "Hz"}, "damping": 0.6,
                                   "deadband": 0.001},
                 stroke_offset={"bandwidth_per_beat": 0.25})
    a = {x.input: x for x in v.actuator_dynamics.actuators}
    assert set(a) == {"stroke_amplitude", "stroke_offset"}
    assert (a["stroke_amplitude"].order, a["stroke_amplitude"].bandwidth, a["stroke_amplitude"].damping,
            a["stroke_amplitude"].deadband) == (2, 40.0, 0.6, 0.001)
    assert (a["stroke_offset"].order, a["stroke_offset"].bandwidth_per_beat) == (1, 0.25)
    # the response has no rate limit of its own: the vehicle's `rate` limits its output in the closed loop
    assert all(x.rate_limit is None for x in a.values())
    assert v.actuator_dynamics.source == "vehicle file fly.toml" and v.actuator_dynamics.origin == "vehicle file"
    # the range and rate of the same tables are still read
    assert [lim[0] for lim in v.actuator_limits] == list(v.inputs)


def test_an_actuator_file_and_a_vehicle_file_give_the_same_actuator():
    keys = {"order": 2, "bandwidth_per_beat": 0.3, "damping": 0.5, "deadband": 0.002}
    from_vehicle = _vehicle(stroke_offset=dict(keys)).actuator_dynamics.actuators[0]
    from_file = parse_actuators({"schema": 1, "actuators": {"stroke_offset": dict(keys)}}).actuators[0]
    assert from_vehicle == from_file


def test_fast_vehicle_actuators_recover_the_ideal_run_to_1e_9(ideal):
    """First order (and second order, damping 0.7) at 1e7 Hz: the ideal run, at the linear and averaged fidelities."""
    fast = design_for(_vehicle(**_every_input(lambda j: {"order": 1 + j % 2, **FAST})), "lqr")
    np.testing.assert_array_equal(fast.K, ideal.K)    # the design does not see the actuators
    for fidelity, name in (("linear", "step_x"), ("linear", "mode2_pitch_oscillation"), ("averaged", "step_x")):
        a, b = simulate(ideal, SCENARIOS[name], fidelity), simulate(fast, SCENARIOS[name], fidelity)
        assert np.nanmax(np.abs(a.x - b.x)) < 1e-9 * np.nanmax(np.abs(a.x)), (fidelity, name)
        assert np.nanmax(np.abs(a.u - b.u)) < 1e-9 * np.nanmax(np.abs(a.u)), (fidelity, name)


def test_a_too_slow_vehicle_actuator_fails_the_default_lqr(ideal, slow_vehicle):
    slow = design_for(slow_vehicle, "lqr")
    scenario = SCENARIOS["step_x"]
    run = simulate(slow, scenario, "linear")
    failed = {f.criterion for f in verdict(compute_metrics(run, slow.plant), run).failures}
    assert failed & {"settle_wingbeats", "attitude_limit"}, failed
    # the same design on the ideal vehicle passes: the actuators alone fail it
    ideal_run = simulate(ideal, scenario, "linear")
    assert verdict(compute_metrics(ideal_run, ideal.plant), ideal_run).passed


def test_the_batched_runs_apply_the_vehicle_actuators_too(slow_vehicle):
    slow = design_for(slow_vehicle, "lqr")
    scenarios = [SCENARIOS["step_x"], SCENARIOS["gust_side"]]
    for a, s in zip(simulate_many(slow, scenarios, "linear"), scenarios):
        b = simulate(slow, s, "linear")
        np.testing.assert_array_equal(a.x, b.x)


def test_an_explicit_actuator_model_replaces_the_vehicles(ideal, slow_vehicle):
    """WithActuators(law, set) on a slow vehicle flies ``set`` alone: fast actuators give the ideal run."""
    slow = design_for(slow_vehicle, "lqr")
    fast_set = parse_actuators({"schema": 1, "actuators": {n: dict(FAST) for n in slow.inputs}})
    scenario = SCENARIOS["step_x"]
    a, b = simulate(ideal, scenario, "linear"), simulate(WithActuators(slow, fast_set), scenario, "linear")
    assert np.nanmax(np.abs(a.x - b.x)) < 1e-9 * np.nanmax(np.abs(a.x))
    # without the explicit model the slow vehicle's actuators fly (the failing case of the rule)
    c = simulate(slow, scenario, "linear")
    assert np.nanmax(np.abs(a.x - c.x)) > 1e-2 * np.nanmax(np.abs(a.x))


def test_a_law_wrapping_a_with_actuators_is_behind_actuators(ideal, slow_vehicle):
    fast_set = parse_actuators({"schema": 1, "actuators": {"stroke_offset": dict(FAST)}})

    class Outer:     # as OutputFeedback holds its law
        def __init__(self, law):
            self.law = law

    assert behind_actuators(Outer(WithActuators(ideal, fast_set)))
    assert not behind_actuators(Outer(ideal))
    slow = design_for(slow_vehicle, "lqr")
    assert isinstance(behind_vehicle_actuators(slow, slow.plant), WithActuators)
    assert behind_vehicle_actuators(ideal, ideal.plant) is ideal
    wrapped = Outer(WithActuators(slow, fast_set))
    assert behind_vehicle_actuators(wrapped, slow.plant) is wrapped


@pytest.mark.parametrize("keys, key", [
    ({"stroke_offset": {"order": 3, "bandwidth_per_beat": 1}}, "actuators.stroke_offset.order"),
    ({"stroke_offset": {"order": 2}}, "actuators.stroke_offset"),                    # no bandwidth
    ({"stroke_offset": {"bandwidth_per_beat": 1, **FAST}}, "actuators.stroke_offset"),  # both
    ({"stroke_offset": {"bandwidth_per_beat": -1}}, "actuators.stroke_offset.bandwidth_per_beat"),
    ({"stroke_offset": {"bandwidth": {"value": 40, "unit": "deg"}}}, "actuators.stroke_offset.bandwidth"),
    ({"stroke_offset": {"bandwidth_per_beat": 1, "damping": 0}}, "actuators.stroke_offset.damping"),
    ({"stroke_offset": {"bandwidth_per_beat": 1, "deadband": -0.1}}, "actuators.stroke_offset.deadband"),
    # the vehicle's `rate` is the rate limit: no second rate key
    ({"stroke_offset": {"bandwidth_per_beat": 1, "rate_limit": 5.0}}, "actuators.stroke_offset.rate_limit"),
])
def test_bad_dynamics_keys_in_a_vehicle_file_get_one_line_errors(keys, key):
    with pytest.raises(VehicleFileError) as err:
        _vehicle("v.toml", **keys)
    assert str(err.value).startswith(f"v.toml: {key}: ") and "\n" not in str(err.value)


def test_dynamics_for_an_input_the_vehicle_does_not_have_is_refused():
    data = _fruit_fly()
    data["actuators"]["flap_frequency"] = {"min": {"value": -10, "unit": "Hz"}, "max": {"value": 10, "unit": "Hz"},
                                           "bandwidth_per_beat": 1}
    with pytest.raises(VehicleFileError) as err:
        parse_vehicle(data, "v.toml")
    assert str(err.value).startswith("v.toml: actuators.flap_frequency: ") and "inputs" in str(err.value)
    del data["actuators"]["flap_frequency"]["bandwidth_per_beat"]      # limits alone stay allowed
    assert parse_vehicle(data, "v.toml").actuator_dynamics is None


def _write_vehicle(tmp_path, **dynamics):
    text = _files.resolve("fruit_fly", "plants", VehicleFileError).read_text()
    for name, line in dynamics.items():
        text = text.replace(f"[actuators.{name}]\n", f"[actuators.{name}]\n{line}\n")
    path = tmp_path / "fly.toml"
    path.write_text(text)
    return path


def test_cli_bad_dynamics_key_in_a_vehicle_file_is_one_line_exit_2(tmp_path, capsys):
    from mavctl.cli import main

    path = _write_vehicle(tmp_path, stroke_offset="order = 3\nbandwidth_per_beat = 1")
    assert main(["verify", str(path), "lqr", "--fidelity", "linear", "--scenario", "step_x", "--no-margins"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"mavctl: {path}: actuators.stroke_offset.order") or \
        f"{path}: actuators.stroke_offset.order" in err
    assert "\n" not in err


def test_verify_json_says_which_actuator_model_flew(tmp_path, capsys):
    from mavctl.cli import main

    path = _write_vehicle(tmp_path, **{n: "bandwidth_per_beat = 0.01" for n in load_vehicle("fruit_fly").inputs})
    argv = ["verify", str(path), "lqr", "--fidelity", "linear", "--scenario", "step_x", "--no-margins", "--json"]
    assert main(argv) == 1          # the slow vehicle actuators fail the step
    out = json.loads(capsys.readouterr().out)
    assert out["actuators"]["source"] == f"vehicle file {path}"
    fast = tmp_path / "fast.toml"
    fast.write_text('schema = 1\n' + "".join(f'[actuators.{n}]\nbandwidth = {{ value = 1e7, unit = "Hz" }}\n'
                                             for n in load_vehicle("fruit_fly").inputs))
    assert main(argv + ["--actuators", str(fast)]) == 0     # the file's model replaces the vehicle's
    out = json.loads(capsys.readouterr().out)
    assert out["actuators"]["source"] == f"actuator file {fast}"
    assert main(["verify", "fruit_fly", *argv[2:]]) == 0
    assert json.loads(capsys.readouterr().out)["actuators"] is None     # ideal


def test_the_vehicle_model_reaches_the_report_data(tmp_path):
    from mavctl.evidence import gather

    path = _write_vehicle(tmp_path, stroke_offset="bandwidth_per_beat = 0.01")
    data = gather(str(path), specs=["lqr"], fidelities=("linear",), scenarios=[SCENARIOS["step_x"]],
                  monte_carlo_samples=0, performance_samples=0, envelope=False, time_steps=False)
    assert data.actuators == load_vehicle(path).actuator_dynamics
    assert data.actuators.origin == "vehicle file"


# -- design with the actuator states (spec actuator_states = true) -------------------------------

def _aware_spec():
    import dataclasses

    from mavctl.controllers.spec import load_spec

    return dataclasses.replace(load_spec("lqr"), actuator_states=True)


def _failures(controller, names=("step_x", "gust_side")):
    out = set()
    for name in names:
        run = simulate(controller, SCENARIOS[name], "linear")
        out |= {f"{name}: {f.criterion}" for f in verdict(compute_metrics(run, controller.plant), run).failures}
    return out


@pytest.mark.parametrize("order, per_beat", [(1, 0.05), (2, 0.1)])
def test_the_actuator_aware_lqr_flies_where_the_plain_lqr_fails(order, per_beat):
    """First order at 0.05 cycles per beat, second order (damping 0.7) at 0.1: the plain LQR fails (it
    diverges on gust_side), the LQR designed with the actuator states passes step_x and gust_side."""
    v = _vehicle(**_every_input(lambda j: {"order": order, "bandwidth_per_beat": per_beat}))
    plain, aware = design_for(v, "lqr"), design_for(v, _aware_spec())
    assert _failures(plain) & {"gust_side: attitude_limit", "gust_side: settle_wingbeats"}
    assert _failures(aware) == set()
    assert aware.stable and aware.design.riccati_residual < 1e-8
    assert aware.design.K_actuators.shape == (len(v.inputs), order * len(v.inputs))


def test_the_actuator_aware_design_has_the_augmented_closed_loop():
    """eig of the augmented model closed by [K, K_z] are the design's eigenvalues (the identity, not a snapshot)."""
    from mavctl.controllers.actuator_aware import actuator_model
    from mavctl.controllers.base import design_matrices

    v = _vehicle(stroke_amplitude={"order": 2, "bandwidth_per_beat": 0.2}, stroke_offset={"bandwidth_per_beat": 0.1})
    aware = design_for(v, _aware_spec())
    A, B, dt = design_matrices(aware.plant, aware.spec)
    Phi, Gamma, M, N = actuator_model(aware.plant, dt)
    assert Phi.shape == (3, 3)
    A_big = np.block([[A, B @ M], [np.zeros((3, len(A))), Phi]])
    B_big = np.vstack([B @ N, Gamma])
    K_big = np.hstack([aware.K, aware.design.K_actuators])
    got = np.sort_complex(np.linalg.eigvals(A_big - B_big @ K_big))
    np.testing.assert_allclose(got, np.sort_complex(aware.closed_loop_eigenvalues), atol=1e-9)


def test_at_infinite_bandwidth_the_actuator_aware_lqr_is_the_plain_lqr(ideal):
    v = _vehicle(**_every_input(lambda j: {"order": 1 + j % 2, **FAST}))
    aware = design_for(v, _aware_spec())
    np.testing.assert_allclose(aware.K, ideal.K, rtol=1e-9, atol=1e-9 * np.abs(ideal.K).max())
    assert np.abs(aware.design.K_actuators).max() < 1e-9 * np.abs(ideal.K).max()
    a, b = simulate(ideal, SCENARIOS["step_x"], "linear"), simulate(aware, SCENARIOS["step_x"], "linear")
    assert np.nanmax(np.abs(a.x - b.x)) < 1e-9 * np.nanmax(np.abs(a.x))


def test_an_ideal_vehicle_gives_the_plain_lqr_with_no_actuator_states(ideal):
    aware = design_for("fruit_fly", _aware_spec())
    assert aware.design.K_actuators.shape == (len(ideal.inputs), 0)
    np.testing.assert_allclose(aware.K, ideal.K, rtol=1e-12)


@pytest.mark.parametrize("extra, key", [('type = "mpc"', "actuator_states"),
                                        ('time = "continuous"', "actuator_states"),
                                        ('actuator_states = 1', "actuator_states")])
def test_bad_actuator_states_keys_are_one_line_errors(tmp_path, extra, key):
    from mavctl.controllers.spec import load_spec
    from mavctl.errors import SpecFileError

    text = _files.resolve("lqr", "controllers", SpecFileError).read_text()
    key_line = "actuator_states = true\n"
    if extra.startswith("actuator_states"):
        key_line = extra + "\n"
    else:
        name = extra.split(" ")[0]
        text = "\n".join(line for line in text.splitlines() if not line.startswith(f"{name} ")) + "\n"
        key_line += extra + "\n"
    text = text.replace("integral_action = true\n", "integral_action = true\n" + key_line)
    path = tmp_path / "spec.toml"
    path.write_text(text)
    with pytest.raises(SpecFileError) as err:
        load_spec(path)
    assert str(err.value).startswith(f"{path}: {key}") and "\n" not in str(err.value)


def test_a_law_with_actuator_states_is_not_exported_half(tmp_path):
    from mavctl.errors import ExportError
    from mavctl.export import export_controller

    aware = design_for(_vehicle(stroke_offset={"bandwidth_per_beat": 0.1}), _aware_spec())
    with pytest.raises(ExportError) as err:
        export_controller(aware, tmp_path / "out", fmt="json")
    assert "actuator_states" in str(err.value) and not (tmp_path / "out").exists()
