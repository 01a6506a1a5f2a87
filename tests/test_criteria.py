"""Performance criteria: each criterion fails a hand-made run built to break it, with the
criterion named and its value and limit; criteria from files (defaults, per-scenario
overrides, kinds they do not apply to, bad input); structured failures in JSON; the time
series written by ``mavctl verify --timeseries``; a weak controller fails the defaults."""

from __future__ import annotations

import dataclasses
import json
import math
import os
from pathlib import Path

import numpy as np
import pytest

from mavctl import __version__
from mavctl.closed_loop import SimulationOptions
from mavctl.errors import ArgumentError, SpecFileError
from mavctl.metrics import METRIC_UNITS, Failure, Metrics, compute_metrics, verdict
from mavctl.scenario_kinds import CRITERIA_UNITS
from mavctl.scenarios import Criteria, GustScenario, Scaled, parse_scenarios
from mavctl.signals import INPUT_UNITS, STATE_UNITS, STATES
from mavctl.verify import RunResult, Verification, check_timeseries_directory, verify, write_timeseries

from closed_loop_support import default_scenarios  # noqa: F401
from conftest import run_cli
from test_closed_loop_metrics import BEATS, hand_made_run

WEAK = Path(__file__).with_name("weak_lqr.toml")

#: criterion -> (run arguments, criteria overrides): a run that fails that criterion alone
FAILING = {
    "overshoot_limit": (dict(overshoot=0.3), {}),
    "settle_seconds": (dict(), dict(settle_seconds="10 beats")),
    "max_final_error": (dict(settle_at=BEATS), dict(settle_wingbeats=None, max_final_position_error=None)),
    "max_final_position_error": (dict(settle_at=BEATS), dict(settle_wingbeats=None, max_final_error=None)),
    "max_peak_input": (dict(), dict(max_peak_input=0.4)),
    "max_rms_input": (dict(), dict(max_rms_input=0.1)),
    "max_input_rate": (dict(ramp_beats=1), {}),
    "max_saturation_fraction": (dict(saturated_beats=11), {}),
}


def _criteria(plant, overrides):
    o = dict(overrides)
    if o.get("settle_seconds") == "10 beats":
        o["settle_seconds"] = 10 * plant.dt
    return Criteria(**o)


@pytest.mark.parametrize("criterion", list(FAILING))
def test_each_criterion_fails_a_run_built_to_break_it(plants, criterion):
    p = plants("fruit_fly")
    run_args, overrides = FAILING[criterion]
    criteria = _criteria(p, overrides)
    base = hand_made_run(p)
    assert verdict(compute_metrics(base, p), base).passed      # the ordinary run passes the defaults
    off = 1.0 if criterion == "max_saturation_fraction" else None          # the criterion not checked
    without = hand_made_run(p, dataclasses.replace(criteria, **{criterion: off}), **run_args)
    assert verdict(compute_metrics(without, p), without).passed   # the run fails this criterion alone
    run = hand_made_run(p, criteria, **run_args)
    m = compute_metrics(run, p)
    v = verdict(m, run)
    assert not v.passed and [f.criterion for f in v.failures] == [criterion], v.failures
    f = v.failures[0]
    assert f.limit == pytest.approx(getattr(criteria, criterion)) and f.value > f.limit
    assert criterion in f.message and str(f) == f.message and v.messages == (f.message,)


def test_failure_values_are_the_metrics(plants):
    p = plants("fruit_fly")
    run = hand_made_run(p, overshoot=0.3, ramp_beats=1)
    m = compute_metrics(run, p)
    by = {f.criterion: f for f in verdict(m, run).failures}
    o = by["overshoot_limit"]
    assert o.value == pytest.approx(0.3, rel=1e-12) and o.limit == Criteria().overshoot_limit == 0.25
    assert o.unit == "-" and "30.0% > overshoot_limit 25.0%" in o.message
    limit0 = max(-p.limits.lower[0], p.limits.upper[0])      # a jump of half the limit in one beat
    assert by["max_input_rate"].value == pytest.approx(0.5 * limit0 / p.limits.per_beat(p.dt)[0], rel=1e-12)


def test_input_rate_without_a_rate_limit_is_against_the_half_range(plants):
    p = plants("fruit_fly")
    free = dataclasses.replace(p, limits=dataclasses.replace(p.limits, rate=np.full(len(p.inputs), math.inf)))
    m = compute_metrics(hand_made_run(free, ramp_beats=1), free)
    half = 0.5 * (free.limits.upper[0] - free.limits.lower[0])
    assert m.input_rate == pytest.approx(0.5 * max(-free.limits.lower[0], free.limits.upper[0]) / half, rel=1e-12)


def test_a_criterion_a_kind_has_no_value_for_is_not_checked(plants):
    """A gust has no command: its overshoot is None and overshoot_limit is not checked."""
    p = plants("fruit_fly")
    run = hand_made_run(p, Criteria(overshoot_limit=0.0), overshoot=0.3)
    gust = GustScenario(name="g", beats=BEATS, speed=Scaled(0.1, "U"), criteria=Criteria(overshoot_limit=0.0))
    run = dataclasses.replace(run, scenario=gust)
    m = compute_metrics(run, p)
    assert m.overshoot is None
    assert "overshoot_limit" not in {f.criterion for f in verdict(m, run).failures}


# -- criteria from files ------------------------------------------------------------------------------

FILE = """
[criteria]
overshoot_limit = 0.3
max_rms_input = 0.25

[[scenario]]
name = "step"
kind = "position_step"
axis = "x"
distance = { value = 1, unit = "R" }
beats = 100
[scenario.criteria]
settle_seconds = 0.2
max_input_rate = 0.5

[[scenario]]
name = "turb"
kind = "turbulence"
speed = { value = 0.01, unit = "U" }
beats = 100

[[scenario]]
name = "turb_settling"
kind = "turbulence"
speed = { value = 0.01, unit = "U" }
beats = 100
[scenario.criteria]
max_final_position_error = 0.5
"""


def test_criteria_defaults_overrides_and_kinds_from_a_file():
    import tomllib

    step, turb, turb_settling = parse_scenarios(tomllib.loads(FILE))
    c = step.criteria
    assert (c.overshoot_limit, c.max_rms_input, c.settle_seconds, c.max_input_rate) == (0.3, 0.25, 0.2, 0.5)
    assert c.settle_wingbeats == Criteria().settle_wingbeats and c.max_peak_input == Criteria().max_peak_input
    # turbulence does not settle: the settling criteria are off unless its own table asks for one
    t = turb.criteria
    assert (t.settle_wingbeats, t.settle_seconds, t.max_final_error, t.max_final_position_error) == (None,) * 4
    assert t.overshoot_limit == 0.3 and t.max_rms_input == 0.25
    assert turb_settling.criteria.max_final_position_error == 0.5 and turb_settling.criteria.settle_wingbeats is None
    assert set(CRITERIA_UNITS) == {f.name for f in dataclasses.fields(Criteria)}
    assert "settle_wingbeats" not in turb.criteria.checked() and turb.criteria.checked()["max_rms_input"] == 0.25


@pytest.mark.parametrize("key, value, needle", [
    ("overshoot_limit", "-0.1", ">= 0"), ("settle_seconds", "0", "> 0"), ("max_input_rate", '"fast"', "number"),
    ("max_rms_input", "-1", "> 0"), ("max_final_position_error", "0", "> 0"), ("max_peak_inputs", "1", "unknown"),
])
def test_a_bad_criterion_is_one_error_naming_the_key(key, value, needle):
    import tomllib

    text = f"[criteria]\n{key} = {value}\n" + FILE.split("\n", 4)[4]
    with pytest.raises(SpecFileError) as e:
        parse_scenarios(tomllib.loads(text), "bad.toml")
    message = str(e.value)
    assert "bad.toml" in message and key in message and needle in message, message


# -- JSON ---------------------------------------------------------------------------------------------

def _verification(p, runs):
    results = []
    for run in runs:
        m = compute_metrics(run, p)
        v = verdict(m, run)
        results.append(RunResult(run.scenario.name, run.fidelity, v.passed, v.failures, m, run))
    return Verification(plant=p.vehicle.name, controller="hand", runs=results, fidelity_comparison=[],
                        margins=None, monte_carlo=None, options=SimulationOptions())


def test_verify_json_has_version_schema_units_and_structured_failures(plants):
    p = plants("fruit_fly")
    d = json.loads(json.dumps(_verification(p, [hand_made_run(p, overshoot=0.3)]).to_dict()))
    assert d["mavctl_version"] == __version__ and d["schema"] == "mavctl.verify/1"
    (f,) = d["runs"][0]["failures"]
    assert f == {"criterion": "overshoot_limit", "value": pytest.approx(0.3, rel=1e-12), "limit": 0.25,
                 "unit": "-", "message": "overshoot 30.0% > overshoot_limit 25.0%"}
    metrics = d["runs"][0]["metrics"]
    assert set(metrics["units"]) == set(metrics) - {"units", "diverged", "divergence"} == set(METRIC_UNITS)
    assert {f.name for f in dataclasses.fields(Metrics)} - {"diverged", "divergence"} <= set(METRIC_UNITS)
    assert metrics["units"]["peak_attitude"] == "rad" and metrics["units"]["settling_time"] == "s"


# -- time series --------------------------------------------------------------------------------------

def test_write_timeseries_writes_one_file_per_run_with_names_and_units(plants, tmp_path):
    p = plants("fruit_fly")
    runs = [hand_made_run(p), dataclasses.replace(hand_made_run(p), fidelity="averaged")]
    result = _verification(p, runs)
    out = tmp_path / "new" / "series"                        # created, parents too
    paths = write_timeseries(result, out)
    assert [x.name for x in paths] == ["hand_made__linear.npz", "hand_made__averaged.npz"]
    assert sorted(os.listdir(out)) == sorted(x.name for x in paths)         # no temporaries left
    with np.load(paths[0]) as z:
        run = runs[0]
        for key in ("t", "x", "x_mean", "u", "u_command", "wind", "reference", "saturated"):
            assert np.array_equal(z[key], getattr(run, key), equal_nan=key != "saturated"), key
        assert np.array_equal(z["beats"], np.arange(BEATS + 1))
        assert tuple(z["states"]) == STATES and tuple(z["inputs"]) == tuple(p.inputs)
        units = json.loads(str(z["units"]))
        assert units["t"] == "s" and units["wind"] == "m/s" and units["x"] == [STATE_UNITS[s] for s in STATES]
        assert units["u"] == [INPUT_UNITS[n] for n in p.inputs]
        assert str(z["mavctl_version"]) == __version__ and str(z["fidelity"]) == "linear"


def test_a_timeseries_directory_that_is_a_file_is_refused(tmp_path):
    f = tmp_path / "taken"
    f.write_text("")
    with pytest.raises(ArgumentError, match="not a directory"):
        check_timeseries_directory(f)
    with pytest.raises(ArgumentError, match="cannot write"):
        check_timeseries_directory(f / "below")
    assert check_timeseries_directory(tmp_path / "a" / "b") == tmp_path / "a" / "b"
    assert not (tmp_path / "a").exists()                   # checking creates nothing


def test_verify_cli_timeseries_file_is_refused_before_any_compute(tmp_path):
    f = tmp_path / "series.npz"
    f.write_text("")
    proc = run_cli("verify", "fruit_fly", "lqr", "--fidelity", "linear", "--timeseries", str(f))
    assert proc.returncode == 2 and proc.stdout == ""
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "not a directory" in lines[0] and "Traceback" not in proc.stderr


def test_verify_cli_writes_the_timeseries(tmp_path):
    out = tmp_path / "ts"
    proc = run_cli("verify", "fruit_fly", "lqr", "--fidelity", "linear", "--scenario", "gust_side",
                   "--no-margins", "--json", "--timeseries", str(out))
    assert proc.returncode == 0, proc.stderr
    assert os.listdir(out) == ["gust_side__linear.npz"]
    with np.load(out / "gust_side__linear.npz") as z:
        assert z["x"].shape == (z["t"].size, 12) and z["wind"][:, 1].max() > 0


# -- a weak controller --------------------------------------------------------------------------------

def test_a_weak_controller_fails_the_default_criteria_by_name(default_scenarios):
    from mavctl.controllers import design_for

    weak = design_for("fruit_fly", str(WEAK))
    assert weak.stable                                      # it stabilises the hover
    result = verify(weak, [default_scenarios[n] for n in ("step_x", "gust_side")], ["linear"], margins=False)
    failed = {r.scenario: {f.criterion for f in r.failures} for r in result.runs}
    assert not result.passed
    assert "settle_wingbeats" in failed["step_x"] and "settle_wingbeats" in failed["gust_side"], failed
    assert not any(r.metrics.diverged for r in result.runs)
