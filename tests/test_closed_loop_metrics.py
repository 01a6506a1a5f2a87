"""Metrics and verdicts, checked on hand-made runs whose answers are known."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from mavctl.closed_loop import Run
from mavctl.metrics import compute_metrics, verdict
from mavctl.scenarios import Criteria, PositionStepScenario, Scaled, load_scenarios
from mavctl.signals import STATE_INDEX as I


# -- metrics and verdicts on hand-made runs -----------------------------------------------------------

BEATS, ONSET = 100, 5


def hand_made_run(plant, criteria=Criteria(), *, settle_at=25, overshoot=0.15, theta_deg=0.5,
                  saturated_beats=7, command_ratio=0.5, diverge_at=None, ramp_beats=20):
    """A 1-R step in x at beat 5: x̄ = 0 until beat 15, (1 + overshoot)·R until ``settle_at``,
    then R; pitch ``theta_deg`` at beat 30; input 0 commanded in a triangle over beats
    40 ± ``ramp_beats``, peak ``command_ratio`` × its limit at beat 40, applied clipped to the limit."""
    v = plant.vehicle
    R = v.wing_length
    sc = PositionStepScenario(name="hand_made", beats=BEATS, axis="x", distance=Scaled(1.0, "R"),
                  start_beat=ONSET, criteria=criteria)
    ref = np.array([sc.reference(v, k) for k in range(BEATS + 1)])
    xm = np.zeros((BEATS, 12))
    xm[15:settle_at, I["x"]] = (1 + overshoot) * R
    xm[settle_at:, I["x"]] = R
    xm[30, I["theta_b"]] = math.radians(theta_deg)
    x = np.vstack([np.zeros(12), xm])              # beat-start states, one beat behind the means
    m = len(plant.inputs)
    u_command = np.zeros((BEATS, m))
    limit = np.maximum(np.abs(plant.limits.lower), np.abs(plant.limits.upper))
    u_command[:, 0] = command_ratio * limit[0] * np.clip(1 - np.abs(np.arange(BEATS) - 40) / ramp_beats, 0, 1)
    u = np.clip(u_command, plant.limits.lower, plant.limits.upper)
    sat = np.zeros(BEATS, dtype=bool)
    sat[50:50 + saturated_beats] = True
    diverged = diverge_at is not None
    if diverged:
        x[diverge_at + 1:] = np.nan
        xm[diverge_at:] = np.nan
        u[diverge_at:] = u_command[diverge_at:] = np.nan
    return Run(scenario=sc, fidelity="linear", controller="hand", t=np.arange(BEATS + 1) * plant.dt, x=x,
               x_mean=xm, u_command=u_command, u=u, saturated=sat, reference=ref, wind=np.zeros((BEATS, 3)),
               diverged=diverged, inputs=tuple(plant.inputs))


def test_metrics_of_a_hand_made_step(plants):
    p = plants("fruit_fly")
    run = hand_made_run(p)
    m = compute_metrics(run, p)
    assert m.settling_beats == 25 - ONSET                  # counted from the onset
    assert m.settling_time == pytest.approx((25 - ONSET) * p.dt, rel=1e-12)
    assert m.overshoot == pytest.approx(0.15, rel=1e-12)
    assert m.saturation_fraction == pytest.approx(7 / BEATS, rel=1e-12)
    assert m.peak_attitude == pytest.approx(math.radians(0.5), rel=1e-12)
    assert m.peak_input == pytest.approx(0.5, rel=1e-12) and m.peak_command == pytest.approx(0.5, rel=1e-12)
    limit0 = max(-p.limits.lower[0], p.limits.upper[0])
    assert m.input_rate == pytest.approx(0.5 * limit0 / 20 / p.limits.per_beat(p.dt)[0], rel=1e-12)
    triangle = 0.5 * np.clip(1 - np.abs(np.arange(BEATS) - 40) / 20, 0, 1)   # input 0 ÷ its limit
    assert m.rms_input == pytest.approx(math.sqrt(np.mean(triangle ** 2)), rel=1e-12)
    assert m.final_position_error_R == pytest.approx(0.0, abs=1e-12)
    assert m.peak_position_deviation == pytest.approx(p.vehicle.wing_length, rel=1e-12)
    assert m.final_position_error == pytest.approx(0.0, abs=1e-15) and m.final_error == pytest.approx(0.0, abs=1e-12)
    assert not m.diverged
    assert verdict(m, run).passed


def test_metrics_settling_and_overshoot_variants(plants):
    p = plants("fruit_fly")
    no_overshoot = compute_metrics(hand_made_run(p, overshoot=0.0, settle_at=40), p)
    assert no_overshoot.overshoot == 0.0
    assert no_overshoot.settling_beats == 15 - ONSET      # within tolerance from beat 15 on
    small = compute_metrics(hand_made_run(p, overshoot=0.05, settle_at=40), p)
    assert small.overshoot == pytest.approx(0.05, rel=1e-9) and small.settling_beats == 15 - ONSET
    never = hand_made_run(p, settle_at=BEATS)              # still 15% over at the end
    m = compute_metrics(never, p)
    assert m.settling_beats is None and m.settling_time is None
    assert m.final_error == pytest.approx(0.15, rel=1e-9) and m.final_position_error_R == pytest.approx(0.15, rel=1e-9)
    v = verdict(m, never)
    assert not v.passed and any("did not settle" in f for f in v.messages)
    unsettled = [f for f in v.failures if f.criterion == "settle_wingbeats"]
    assert len(unsettled) == 1 and unsettled[0].value is None and unsettled[0].limit == Criteria().settle_wingbeats
    assert {f.criterion for f in v.failures} == {"settle_wingbeats", "max_final_error", "max_final_position_error"}


#: case -> (run arguments, criteria overrides, the failure's criterion, a phrase of its message)
VERDICT_CASES = {
    "attitude": (dict(theta_deg=35.0), {}, "attitude_limit", "peak attitude 35.0° > attitude_limit 30.0°"),
    "settling": (dict(), dict(settle_wingbeats=10.0), "settle_wingbeats", "settling time 20 wingbeats"),
    "saturation": (dict(saturated_beats=30), {}, "max_saturation_fraction", "saturated"),
    "input_excess": (dict(command_ratio=1.5), dict(input_excess=0.2), "input_excess", "commanded input"),
    "diverged": (dict(diverge_at=60), {}, "diverged", "diverged"),
}


@pytest.mark.parametrize("case", list(VERDICT_CASES))
def test_verdict_fails_each_criterion(plants, case):
    p = plants("fruit_fly")
    run_args, criteria, criterion, needle = VERDICT_CASES[case]
    base = hand_made_run(p)
    assert verdict(compute_metrics(base, p), base).passed
    if criteria:   # the run alone passes the default criteria: the tightened one decides
        alone = hand_made_run(p, **run_args)
        assert verdict(compute_metrics(alone, p), alone).passed
    run = hand_made_run(p, Criteria(**criteria), **run_args)
    v = verdict(compute_metrics(run, p), run)
    assert not v.passed
    assert v.failures[0].criterion == criterion and needle in str(v.failures[0]), v.failures
    if case != "diverged":
        assert len(v.failures) == 1, v.failures


def test_criteria_defaults_and_overrides_from_a_file(tmp_path, plants):
    path = tmp_path / "criteria.toml"
    path.write_text("""
[criteria]
settle_wingbeats = 150
max_saturation_fraction = 0.5

[[scenario]]
name = "lenient"
kind = "position_step"
axis = "x"
distance = { value = 1, unit = "R" }
start_beat = 5
beats = 100

[[scenario]]
name = "strict"
kind = "position_step"
axis = "x"
distance = { value = 1, unit = "R" }
start_beat = 5
beats = 100
[scenario.criteria]
settle_wingbeats = 10
attitude_limit = { value = 0.25, unit = "deg" }

[[scenario]]
name = "turb"
kind = "turbulence"
speed = { value = 0.01, unit = "U" }
beats = 100
""")
    lenient, strict, turb = load_scenarios(path)
    assert lenient.criteria.settle_wingbeats == 150 and lenient.criteria.max_saturation_fraction == 0.5
    assert lenient.criteria.attitude_limit == pytest.approx(math.radians(30))
    assert strict.criteria.settle_wingbeats == 10 and strict.criteria.max_saturation_fraction == 0.5
    assert strict.criteria.attitude_limit == pytest.approx(math.radians(0.25))
    assert turb.criteria.settle_wingbeats is None        # turbulence needs no settling unless asked
    p = plants("fruit_fly")
    for scenario, passes in ((lenient, True), (strict, False)):
        run = dataclasses.replace(hand_made_run(p), scenario=scenario)
        v = verdict(compute_metrics(run, p), run)
        assert v.passed is passes
        if not passes:
            assert {f.criterion for f in v.failures} == {"settle_wingbeats", "attitude_limit"}, v.failures
