"""Numerical trouble is never silent, and values from files are checked for their kind and range.

- every controller's ``step`` refuses a non-finite or huge state with one :class:`ArgumentError`
  before any solve (and OSQP prints nothing);
- ``simulate`` ends a run whose state becomes non-finite or leaves the state bound: ``diverged``
  with the reason, and the verdict FAILs naming it;
- MPC/NMPC fallbacks are counted per run and kind, shown by ``verify`` (text and JSON), and a run
  above ``max_fallback_share`` FAILs naming that criterion;
- scenario amplitudes carry the units of the state they perturb, within bounds; correlation times,
  names and Bryson weights are bounded;
- the Monte Carlo streams its samples (same results), refuses more than ``MAX_SAMPLES`` up front;
  ``check_scheduler`` refuses a malformed or unreachable scheduler in one line.
"""

from __future__ import annotations

import json
import math
import tomllib

import numpy as np
import pytest

from conftest import ROOT
from mavctl import robustness
from mavctl.closed_loop import simulate
from mavctl.controllers import design
from mavctl.controllers.base import STATE_LIMIT, Controller
from mavctl.controllers.spec import INPUT_WEIGHT_FLOOR, WEIGHT_RANGE, parse_spec
from mavctl.errors import ArgumentError, SpecFileError
from mavctl.formatting import format_verification
from mavctl.metrics import compute_metrics, verdict
from mavctl.robustness import MAX_SAMPLES, draw_factors, monte_carlo
from mavctl.scales import state_scales
from mavctl.scenarios import InitialScenario, Scaled, parse_scenarios
from mavctl.scheduler import check_scheduler, scheduler_security
from mavctl.signals import STATE_INDEX
from mavctl.turbulence import dryden_turbulence
from mavctl.verify import RunResult, Verification
from mavctl.closed_loop import SimulationOptions

DEG = math.pi / 180
LQR = tomllib.loads((ROOT / "controllers" / "lqr.toml").read_text())
MPC = tomllib.loads((ROOT / "controllers" / "mpc.toml").read_text())


@pytest.fixture(scope="module")
def plant(plants):
    return plants("fruit_fly")


@pytest.fixture(scope="module")
def laws(plant):
    """One controller of every kind (the NMPC is the cheap default, ~2 s)."""
    lqr = design(plant, "lqr")
    return {"lqr": lqr, "pole_placement": design(plant, "pole_placement"), "mpc": design(plant, "mpc"),
            "nmpc": design(plant, "nmpc"), "from_gain": Controller.from_gain(plant, lqr.K, lqr.dt)}


# -- step() refuses a state it cannot take ------------------------------------------------------

@pytest.mark.parametrize("kind", ["lqr", "pole_placement", "mpc", "nmpc", "from_gain"])
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, 1e200], ids=["nan", "inf", "-inf", "huge"])
def test_step_refuses_a_non_finite_or_huge_state(laws, kind, bad, capfd):
    law = laws[kind]
    law.reset()
    x = np.zeros(12)
    x[STATE_INDEX["w"]] = bad
    with pytest.raises(ArgumentError, match="finite" if not math.isfinite(bad) else "beyond") as err:
        law.step(x)
    assert "\n" not in str(err.value) and "w = " in str(err.value)
    assert capfd.readouterr().err == ""          # no C-level solver message


def test_step_refuses_a_non_finite_reference(laws):
    ref = np.zeros(12)
    ref[STATE_INDEX["x"]] = math.nan
    with pytest.raises(ArgumentError, match="reference x = nan is not finite"):
        laws["lqr"].step(np.zeros(12), ref)


def test_the_state_bound_is_a_multiple_of_the_state_scales(laws, plant):
    """Just inside the bound the law answers; just outside it refuses."""
    scale = state_scales(plant.vehicle, plant.flap_frequency)[STATE_INDEX["u"]]
    x = np.zeros(12)
    for kind in ("lqr", "mpc"):
        laws[kind].reset()
        x[0] = 0.99 * STATE_LIMIT * scale
        assert np.isfinite(laws[kind].step(x)).all()
        x[0] = 1.01 * STATE_LIMIT * scale
        with pytest.raises(ArgumentError, match="beyond"):
            laws[kind].step(x)


# -- simulate: divergence with its reason ---------------------------------------------------------

class _Broken:
    """A control law that returns NaN from its third sample on."""

    def __init__(self, plant):
        self.plant, self.inputs, self.dt, self.name = plant, plant.inputs, None, "broken"

    def reset(self):
        self.k = 0

    def step(self, x, reference=None):
        self.k += 1
        return np.full(len(self.inputs), math.nan if self.k > 2 else 0.0)


def test_a_run_whose_state_becomes_non_finite_is_diverged_with_the_reason(plant):
    run = simulate(_Broken(plant), InitialScenario(name="rest", beats=20, state="u", amplitude=Scaled(0.0)))
    assert run.diverged and run.divergence.startswith("at beat 3:") and "not finite" in run.divergence
    v = verdict(compute_metrics(run, plant), run)
    assert not v.passed and any("diverged (at beat 3:" in f for f in v.messages)


def test_a_run_that_leaves_the_state_bound_is_diverged(laws, plant):
    scale = state_scales(plant.vehicle, plant.flap_frequency)[STATE_INDEX["x"]]
    sc = InitialScenario(name="far", beats=20, state="x", amplitude=Scaled(2 * STATE_LIMIT * scale))
    run = simulate(laws["lqr"], sc)                  # refused at beat 0: the controller never runs
    assert run.diverged and run.samples == 0 and "beyond" in run.divergence
    v = verdict(compute_metrics(run, plant), run)
    assert not v.passed and "beyond" in v.failures[0].message


# -- fallbacks ------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def infeasible_run(plant):
    """A hard 2° attitude bound that a 25° pitch cannot meet: the MPC falls back to the relaxed QP
    (in 9 of 60 samples)."""
    spec = parse_spec({**MPC, "mpc": {**MPC["mpc"], "soft_constraints": False,
                                      "attitude_bound": {"value": 2, "unit": "deg"}}}, "<hard mpc>")
    mpc = design(plant, spec)
    sc = InitialScenario(name="pitch25", beats=60, state="theta_b", amplitude=Scaled(25 * DEG))
    return simulate(mpc, sc), mpc


def test_fallbacks_are_counted_per_run_and_kind(infeasible_run):
    run, mpc = infeasible_run
    assert run.samples == 60 and sum(run.fallbacks.values()) == mpc.info["fallbacks"] >= 2
    assert set(run.fallbacks) == {"relaxed (primal infeasible)"}
    assert run.fallback_share == pytest.approx(mpc.info["fallbacks"] / 60)


def test_a_linear_law_has_no_fallbacks(laws):
    run = simulate(laws["lqr"], InitialScenario(name="u", beats=10, state="u", amplitude=Scaled(0.01)))
    assert run.fallbacks == {} and run.fallback_share == 0.0 and run.samples == 10


def test_a_run_above_max_fallback_share_fails_naming_the_criterion(infeasible_run, plant):
    run, _ = infeasible_run
    m = compute_metrics(run, plant)
    failures = verdict(m, run).messages
    assert any("max_fallback_share 5.0%" in f and "relaxed (primal infeasible)" in f for f in failures)
    # overridden per scenario: the same run under a looser limit has no fallback failure
    from dataclasses import replace
    loose = replace(run, scenario=replace(run.scenario, criteria=replace(run.scenario.criteria,
                                                                         max_fallback_share=1.0)))
    assert not any("max_fallback_share" in f for f in verdict(m, loose).messages)


def test_verify_shows_the_fallbacks_in_text_and_json(infeasible_run, plant):
    run, mpc = infeasible_run
    m = compute_metrics(run, plant)
    v = verdict(m, run)
    result = Verification(plant="fruit_fly", controller="mpc",
                          runs=[RunResult(run.scenario.name, run.fidelity, v.passed, v.failures, m, run)],
                          fidelity_comparison=[], margins=None, monte_carlo=None, options=SimulationOptions())
    text = format_verification(result)
    n = mpc.info["fallbacks"]
    assert f"pitch25 [linear]: {n} of 60 samples" in text and f"{n} relaxed (primal infeasible)" in text
    d = json.loads(json.dumps(result.to_dict()))
    assert d["runs"][0]["samples"] == 60
    assert d["runs"][0]["metrics"]["fallbacks"] == {"relaxed (primal infeasible)": n}
    assert d["runs"][0]["metrics"]["fallback_share"] == pytest.approx(n / 60)


# -- scenario files ---------------------------------------------------------------------------------

def _scenario(**entry) -> dict:
    return {"scenario": [{"name": "s", "beats": 100, **entry}]}


@pytest.mark.parametrize("entry, message", [
    (dict(kind="mode", mode=5, amplitude={"value": 5, "unit": "m/s"}), "unit 'm/s' is not allowed here: an angle"),
    (dict(kind="mode", mode=3, amplitude={"value": 5, "unit": "deg"}), "w/U (mode 3)"),
    (dict(kind="initial", state="phi_b", amplitude={"value": 0.1, "unit": "U"}), "'U' is not allowed"),
    (dict(kind="initial", state="u", amplitude={"value": 5, "unit": "deg"}), "a speed"),
    (dict(kind="initial", state="p", amplitude={"value": 5, "unit": "m"}), "an angular rate"),
    (dict(kind="initial", state="x", amplitude={"value": 5, "unit": "rad"}), "a length"),
    (dict(kind="heading_step", amplitude={"value": 1, "unit": "m"}), "an angle"),
    (dict(kind="mode", mode=5, amplitude={"value": 100, "unit": "deg"}), "at most 1.5708 rad"),
    (dict(kind="heading_step", amplitude={"value": 200, "unit": "deg"}), "at most 3.14159 rad"),
    (dict(kind="gust", speed={"value": 20, "unit": "U"}), "at most 10 U"),
    (dict(kind="gust", speed={"value": 1000, "unit": "m/s"}), "at most 10 U"),
    (dict(kind="position_step", axis="x", distance={"value": 1e5, "unit": "R"}), "at most 10000 R"),
    (dict(kind="turbulence", speed={"value": 0.02, "unit": "U"}, correlation_beats=1e-300), "correlation_beats"),
    (dict(kind="gust", speed={"value": 0.1, "unit": "U"}, duration_beats=0.1), "duration_beats"),
    (dict(kind="gust", speed={"value": 0.1, "unit": "U"}, name="../x"), "letters, digits"),
    (dict(kind="gust", speed={"value": 0.1, "unit": "U"}, name="a.b"), "letters, digits"),
    (dict(kind="gust", speed={"value": 0.1, "unit": "U"}, criteria={"max_fallback_share": 1.5}),
     "max_fallback_share"),
], ids=["roll-in-m/s", "heave-in-deg", "angle-in-U", "speed-in-deg", "rate-in-m", "position-in-rad",
        "heading-in-m", "roll-100deg", "heading-200deg", "gust-20U", "gust-1000m/s", "step-1e5R",
        "correlation_beats-1e-300", "duration_beats-0.1", "name-slash", "name-dot", "fallback-share-1.5"])
def test_a_scenario_value_of_the_wrong_kind_or_range_is_refused(entry, message):
    with pytest.raises(SpecFileError, match="scenario") as err:
        parse_scenarios(_scenario(**entry))
    assert message in str(err.value) and "\n" not in str(err.value)


@pytest.mark.parametrize("entry", [
    dict(kind="mode", mode=5, amplitude={"value": 5, "unit": "deg"}),
    dict(kind="mode", mode=3, amplitude={"value": 0.05, "unit": "-"}),
    dict(kind="initial", state="u", amplitude={"value": 0.05, "unit": "U"}),
    dict(kind="initial", state="q", amplitude={"value": 10, "unit": "deg/s"}),
    dict(kind="initial", state="z", amplitude={"value": 1, "unit": "mm"}),
    dict(kind="turbulence", speed={"value": 0.02, "unit": "U"}, correlation_beats=0.5),
], ids=["mode-deg", "heave-ratio", "u-in-U", "q-in-deg/s", "z-in-mm", "correlation-0.5"])
def test_a_scenario_value_of_the_right_kind_is_accepted(entry):
    (sc,) = parse_scenarios(_scenario(**entry))
    assert sc.criteria.max_fallback_share == 0.05


def test_max_fallback_share_is_overridable_per_scenario():
    data = {"criteria": {"max_fallback_share": 0.2},
            "scenario": [{"name": "a", "kind": "gust", "speed": {"value": 0.1, "unit": "U"}, "beats": 50},
                         {"name": "b", "kind": "gust", "speed": {"value": 0.1, "unit": "U"}, "beats": 50,
                          "criteria": {"max_fallback_share": 0.0}}]}
    a, b = parse_scenarios(data)
    assert a.criteria.max_fallback_share == 0.2 and b.criteria.max_fallback_share == 0.0


@pytest.mark.parametrize("tau", [1e-300, 0.49, 1e6, math.nan])
def test_dryden_turbulence_refuses_a_correlation_time_out_of_range(tau):
    with pytest.raises(ArgumentError, match="correlation time"):
        dryden_turbulence(10, 0.1, tau, 0)


# -- controller specs -------------------------------------------------------------------------------

@pytest.mark.parametrize("key, value", [("velocity", 1e300), ("input", 1e-200), ("rate", 0.05 / WEIGHT_RANGE / 1.01),
                                        ("input", 0.5 * INPUT_WEIGHT_FLOOR / 1.01),
                                        ("position", 1.0 * WEIGHT_RANGE * 1.01),
                                        ("attitude", {"value": 1e-9, "unit": "deg"})])
def test_a_bryson_weight_out_of_range_is_refused_naming_key_value_and_range(key, value, recwarn):
    with pytest.raises(SpecFileError, match=rf"weights\.{key}: .* must be in \[") as err:
        parse_spec({**LQR, "weights": {**LQR["weights"], key: value}}, "<spec>")
    assert "\n" not in str(err.value)
    assert not [w for w in recwarn if issubclass(w.category, RuntimeWarning)]


#: the spec schema's default of each Bryson weight: its range is [1/WEIGHT_RANGE, WEIGHT_RANGE] × that
NOMINAL_WEIGHTS = {"velocity": 0.1, "rate": 0.05, "position": 1.0, "input": 0.5}


@pytest.mark.parametrize("key", ["velocity", "rate", "position", "input"])
def test_bryson_weights_at_the_ends_of_their_range_design(plant, key, recwarn):
    for factor in (INPUT_WEIGHT_FLOOR if key == "input" else 1 / WEIGHT_RANGE, WEIGHT_RANGE):
        spec = parse_spec({**LQR, "weights": {**LQR["weights"], key: NOMINAL_WEIGHTS[key] * factor}}, "<spec>")
        assert design(plant, spec).stable
    assert not [w for w in recwarn if "Warning" in w.category.__name__ and "Deprecation" not in w.category.__name__]


@pytest.mark.parametrize("name", ["../../lqr", "lqr.v2", "", "9lives", "a" * 65])
def test_a_spec_name_must_be_a_safe_identifier(name):
    with pytest.raises(SpecFileError, match="name: .*letters, digits"):
        parse_spec({**LQR, "name": name}, "<spec>")


# -- Monte Carlo: streamed, bounded -------------------------------------------------------------------

def test_monte_carlo_streams_its_samples_with_the_same_results(laws, monkeypatch):
    c = laws["lqr"]
    whole = monte_carlo(c, samples=130, spread=0.4, seed=5, workers=1, batch_size=10)
    monkeypatch.setattr(robustness, "CHUNK_SAMPLES", 20)
    drawn = []
    real = robustness._factor_chunks

    def spy(*args):
        for chunk in real(*args):
            drawn.append(len(chunk))
            yield chunk

    monkeypatch.setattr(robustness, "_factor_chunks", spy)
    streamed = monte_carlo(c, samples=130, spread=0.4, seed=5, workers=1, batch_size=10)
    assert drawn == [20] * 6 + [10]                  # never more than a chunk drawn at a time
    np.testing.assert_array_equal(streamed.values, whole.values)
    assert streamed.worst_factors == whole.worst_factors and streamed.fraction_stable == whole.fraction_stable
    # and the same as drawing every sample up front (the pre-streaming algorithm)
    nom = robustness._nominal(c, c.plant)
    upfront = [robustness._closed_loop_measure(nom, f) for f in draw_factors(nom, 130, 0.4, 5)]
    np.testing.assert_array_equal(streamed.values, upfront)


@pytest.mark.parametrize("samples", [MAX_SAMPLES + 1, 10**9, 0, 2.5, True])
def test_monte_carlo_refuses_a_sample_count_out_of_range_up_front(samples):
    with pytest.raises(ArgumentError, match=f"whole number in \\[1, {MAX_SAMPLES}\\]"):
        monte_carlo(None, samples=samples)           # refused before the controller is looked at


# -- Dask schedulers ----------------------------------------------------------------------------------

@pytest.mark.parametrize("address", ["not a host:port:x", "inproc://127.0.0.1/1/2", "tcp://127.0.0.1",
                                     "tcp://127.0.0.1:0", "tcp://127.0.0.1:70000", "http://h:1", 8786, None])
def test_check_scheduler_refuses_a_malformed_address(address):
    with pytest.raises(ArgumentError, match="is not tcp://HOST:PORT or tls://HOST:PORT"):
        check_scheduler(address)


def test_check_scheduler_refuses_an_unreachable_scheduler_in_one_line(capfd):
    with pytest.raises(ArgumentError, match="not reachable within 1 s") as err:
        check_scheduler("tcp://127.0.0.1:9", timeout=1.0)
    assert "\n" not in str(err.value) and capfd.readouterr().err == ""


def test_tls_uses_dasks_security_settings(tmp_path):
    dask = pytest.importorskip("dask")
    with pytest.raises(ArgumentError, match="DASK_DISTRIBUTED__COMM__TLS__CA_FILE"):
        scheduler_security("tls://127.0.0.1:8786")
    ca, cert = tmp_path / "ca.pem", tmp_path / "cert.pem"
    with dask.config.set({"distributed.comm.tls.ca-file": str(ca), "distributed.comm.tls.client.cert": str(cert)}):
        security = scheduler_security("tls://127.0.0.1:8786")
    assert security.tls_ca_file == str(ca) and security.tls_client_cert == str(cert)
    assert scheduler_security("tcp://127.0.0.1:8786") is None


def test_check_scheduler_accepts_a_running_scheduler():
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=1, processes=False, protocol="tcp://", dashboard_address=None,
                                  silence_logs=40) as cluster:
        check_scheduler(cluster.scheduler_address)


def test_verify_checks_the_scheduler_before_any_compute(laws, monkeypatch):
    import mavctl.verify as verify_module

    def no_compute(*a, **k):
        raise AssertionError("simulated before the scheduler was checked")

    monkeypatch.setattr(verify_module, "simulate", no_compute)
    sc = InitialScenario(name="u", beats=10, state="u", amplitude=Scaled(0.01))
    with pytest.raises(ArgumentError, match="scheduler address"):
        verify_module.verify(laws["lqr"], [sc], ("linear",), monte_carlo_samples=2, scheduler="not an address")
    with pytest.raises(ArgumentError, match="Monte Carlo samples"):
        verify_module.verify(laws["lqr"], [sc], ("linear",), monte_carlo_samples=MAX_SAMPLES + 1)
