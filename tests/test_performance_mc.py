"""Monte Carlo on performance: every sample is a re-trimmed, rebuilt vehicle; without spread it is
the nominal closed loop exactly; the result does not depend on the workers; samples that fail
say which criterion (or which step: vehicle, trim, design) failed."""

from __future__ import annotations

import dataclasses
import json
import math

import pytest

from mavctl.closed_loop import simulate
from mavctl.controllers import design_for
from mavctl.metrics import compute_metrics, verdict
from mavctl.performance import metric_fields, performance_monte_carlo
from mavctl.perturbation import draw, parse_perturbation, perturbed_vehicle
from mavctl.scenarios import load_scenarios
from mavctl.trim import trim
from mavctl.vehicle import load_vehicle


def table(**quantities):
    return parse_perturbation({"schema": 1, "quantity": quantities})


@pytest.fixture(scope="module")
def fly():
    return load_vehicle("fruit_fly")


@pytest.fixture(scope="module")
def short():
    """The side gust and the x step of the shipped file (a sample's cost is mostly its rebuild)."""
    by_name = {s.name: s for s in load_scenarios()}
    return by_name["gust_side"], by_name["step_x"]


@pytest.fixture(scope="module")
def nominal(fly):
    return design_for(fly, "lqr")


ZERO = {"mass": {"distribution": "normal", "std": 0.0}, "Iyy": {"distribution": "lognormal", "std": 0.0},
        "flap_frequency": {"distribution": "uniform", "half_range": 0.0}}


@pytest.mark.parametrize("redesign, fidelities", [(False, ("linear", "averaged")), (True, ("linear",))])
def test_without_spread_every_sample_is_the_nominal_closed_loop_exactly(fly, short, nominal, redesign, fidelities):
    mc = performance_monte_carlo(fly, "lqr", samples=2, scenarios=short, fidelities=fidelities,
                                 perturbation=table(**ZERO), workers=1, redesign=redesign)
    assert mc.redesign is redesign
    verdicts = []
    for s in mc.sample_results:
        assert s.trim_value == nominal.plant.trim.value
        assert len(s.runs) == len(short) * len(fidelities)
        for r in s.runs:
            run = simulate(nominal, next(x for x in short if x.name == r.scenario), r.fidelity)
            m = compute_metrics(run, nominal.plant)
            assert r.metrics == m and r.failures == verdict(m, run).failures
            verdicts.append(r.passed)
    assert mc.pass_fraction == (1.0 if all(verdicts) else 0.0)
    # every distribution is one value: median = p5 = p95 = worst
    assert mc.distributions and all(d.median == d.p5 == d.p95 == d.worst for d in mc.distributions)
    shown = {(d.scenario, d.fidelity, d.metric): d for d in mc.distributions}
    peak = shown[("gust_side", "linear", "peak_attitude")]
    assert peak.unit == "deg" and peak.median == math.degrees(mc.sample_results[0].runs[0].metrics.peak_attitude)
    assert ("step_x", "linear", "overshoot") in shown and ("gust_side", "linear", "overshoot") not in shown
    assert {"peak_attitude", "settling_beats", "peak_input", "rms_input", "final_error",
            "peak_position_deviation"} <= {d.metric for d in mc.distributions} <= set(metric_fields())


def test_each_sample_is_re_trimmed_on_its_perturbed_vehicle(fly, short, nominal):
    t = table(mass={"distribution": "normal", "std": 0.08}, flap_frequency={"distribution": "normal", "std": 0.02})
    mc = performance_monte_carlo(fly, "lqr", samples=2, scenarios=short[:1], fidelities=("linear",),
                                 perturbation=t, seed=5, workers=1)
    nominal_metrics = compute_metrics(simulate(nominal, short[0], "linear"), nominal.plant)
    for s in mc.sample_results:
        drawn = draw(t, fly, 5, s.index)
        assert dict(s.parameters)["mass"] == pytest.approx(dict(drawn)["mass"] * 1e3, rel=1e-12)  # shown in g
        expected = trim(perturbed_vehicle(fly, drawn)).value
        assert s.trim_value == pytest.approx(expected, rel=1e-12)
        heavier = dict(drawn)["mass"] > fly.mass
        assert (s.trim_value > nominal.plant.trim.value) == heavier   # mass changes the trimmed Φ
        assert s.runs[0].metrics != nominal_metrics                     # and the plant flown
        assert not any("error" in f for f in s.failures)                # the retimed law runs at the new beat


@pytest.mark.slow
def test_the_result_does_not_depend_on_the_workers_local_or_dask(fly, short):
    t = table(mass={"distribution": "normal", "std": 0.05}, Ixx={"distribution": "uniform", "half_range": 0.2})
    kw = dict(samples=2, scenarios=short[:1], fidelities=("linear",), perturbation=t, seed=11)
    serial = performance_monte_carlo(fly, "lqr", workers=1, **kw)
    pooled = performance_monte_carlo(fly, "lqr", workers=2, **kw)
    assert pooled.sample_results == serial.sample_results
    assert pooled.distributions == serial.distributions and pooled.worst == serial.worst
    assert pooled.to_dict() == serial.to_dict()
    # Dask's worker processes are fresh interpreters: they rebuild the nominal controller themselves
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                  silence_logs=40) as cluster:
        remote = performance_monte_carlo(fly, "lqr", scheduler=cluster.scheduler_address, **kw)
    assert remote.to_dict() == serial.to_dict()


@pytest.mark.slow
def test_a_wide_perturbation_fails_samples_naming_the_criterion(fly, short, nominal):
    """The side gust with its attitude limit just above the nominal peak: the nominal vehicle
    passes, inertia and mass ±40% make some samples exceed it, and each sample fails exactly when
    its peak attitude exceeds the limit."""
    gust = short[0]
    peak = compute_metrics(simulate(nominal, gust, "linear"), nominal.plant).peak_attitude
    limit = peak * 1.02
    tight = dataclasses.replace(gust, criteria=dataclasses.replace(gust.criteria, attitude_limit=limit))
    t = table(Ixx={"distribution": "uniform", "half_range": 0.4}, mass={"distribution": "uniform", "half_range": 0.4})
    mc = performance_monte_carlo(fly, "lqr", samples=4, scenarios=[tight], fidelities=("linear",), perturbation=t,
                                 seed=1, workers=1)
    failed = [s for s in mc.sample_results if not s.passed]
    assert failed and len(failed) < mc.samples
    assert mc.pass_fraction == (mc.samples - len(failed)) / mc.samples
    assert any(s.failures and not s.failures[0].startswith("gust_side@linear: ") for s in failed) is False
    for s in mc.sample_results:
        over = s.runs[0].metrics.peak_attitude > limit
        assert any(f.startswith("gust_side@linear: peak attitude") for f in s.failures) is over
        assert s.passed is (not s.failures) and s.passed is (s.runs[0].passed)
    assert mc.worst.peak_attitude_ratio == max(s.peak_attitude_ratio for s in mc.sample_results) > 1.0
    assert mc.worst in failed


def test_a_sample_that_cannot_be_trimmed_fails_without_stopping_the_campaign(fly, short):
    # 1.8× to 1.9× the mass: the trim needs a stroke amplitude beyond the fruit fly's 180°
    t = table(mass={"distribution": "uniform", "half_range": 0.9, "min": {"value": 1.8 * fly.mass, "unit": "kg"}})
    mc = performance_monte_carlo(fly, "lqr", samples=2, scenarios=short[:1], fidelities=("linear",), perturbation=t,
                                 workers=1)
    assert mc.pass_fraction == 0.0 and mc.distributions == ()
    for s in mc.sample_results:
        assert not s.passed and s.trim_value is None and s.runs == ()
        assert len(s.failures) == 1 and s.failures[0].startswith("trim: fruit_fly: hover trim needs stroke_amplitude")
    assert json.loads(json.dumps(mc.to_dict()))["pass_fraction"] == 0.0


def test_bad_arguments_are_refused_before_any_sample(fly):
    from mavctl.errors import ArgumentError, SpecFileError

    with pytest.raises(ArgumentError, match="fidelity 'exact' is not known"):
        performance_monte_carlo(fly, "lqr", samples=1, fidelities=("exact",))
    with pytest.raises(ArgumentError, match="scenario 'gust_up' is not in the shipped scenario file"):
        performance_monte_carlo(fly, "lqr", samples=1, scenarios=["gust_up"])
    with pytest.raises(ArgumentError, match=r"samples must be a whole number in \[1, 100000\]"):
        performance_monte_carlo(fly, "lqr", samples=0)
    with pytest.raises(SpecFileError, match="re-solves stroke_amplitude"):
        performance_monte_carlo(fly, "lqr", samples=1,
                                perturbation=table(stroke_amplitude={"distribution": "normal", "std": 0.1}))


def _short_scenario_file(tmp_path):
    path = tmp_path / "short.toml"
    path.write_text("schema = 1\n[[scenario]]\nname = 'gust_side'\nkind = 'gust'\n"
                    "speed = { value = 0.1, unit = 'U' }\ndirection = [0, 1, 0]\nbeats = 250\n")
    return path


@pytest.mark.slow
def test_verify_prints_the_campaign_and_puts_it_in_the_json(cli, tmp_path):
    args = ("verify", "fruit_fly", "lqr", "--fidelity", "linear", "--scenarios", str(_short_scenario_file(tmp_path)),
            "--no-margins", "--performance-samples", "1", "--workers", "1")
    out = cli(*args, "--json")
    assert out.returncode == 0, out.stderr
    mc = json.loads(out.stdout)["performance_monte_carlo"]
    assert mc["samples"] == 1 and mc["scenarios"] == ["gust_side"] and mc["fidelities"] == ["linear"]
    assert {d["metric"] for d in mc["distributions"]} >= {"peak_attitude", "settling_beats"}
    text = cli(*args)
    assert text.returncode == 0 and "Monte Carlo on performance: lqr on fruit_fly" in text.stdout
    assert "gust_side  linear    peak_attitude" in text.stdout


def test_verify_refuses_a_bad_perturbation_table_before_any_compute(cli, tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("schema = 1\n[quantity.wingspan]\ndistribution = 'normal'\nstd = 0.1\n")
    out = cli("verify", "fruit_fly", "lqr", "--performance-samples", "3", "--perturbation", str(bad))
    assert out.returncode == 2 and out.stdout == ""
    assert out.stderr.count("\n") == 1 and "quantity.wingspan: unknown quantity (allowed: mass" in out.stderr
    out = cli("verify", "fruit_fly", "lqr", "--perturbation", str(bad))
    assert out.returncode == 2 and "go with --performance-samples N" in out.stderr


def test_campaigns_of_several_controllers_equal_their_own_campaigns():
    """performance_campaigns flies each perturbed vehicle with every controller (its plant built
    once); each result equals that controller's own campaign, sample by sample."""
    from mavctl.performance import performance_campaigns

    scen = ["gust_side"]
    together = performance_campaigns("fruit_fly", ["lqr", "pole_placement"], 2, scen, ("linear",), seed=3, workers=1)
    for spec, joint in zip(("lqr", "pole_placement"), together):
        alone = performance_monte_carlo("fruit_fly", spec, 2, scen, ("linear",), seed=3, workers=1)
        assert joint.spec == spec and joint.distributions == alone.distributions
        assert [s.parameters for s in joint.sample_results] == [s.parameters for s in alone.sample_results]
        assert [s.failures for s in joint.sample_results] == [s.failures for s in alone.sample_results]
