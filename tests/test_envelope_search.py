"""The envelope's guided search (mavctl.envelope_search): a verified bracket to the same tolerance as
bisection, on synthetic pass/fail functions and on real controllers, in fewer runs; the ratios it is
guided by (mavctl.metrics.criterion_ratios, mavctl.envelope.guide_ratios)."""

import dataclasses
import math

import numpy as np
import pytest

from mavctl import envelope_search as es
from mavctl.closed_loop import simulate
from mavctl.controllers import design_for
from mavctl.envelope import envelope, envelope_scenario, guide_ratios, survives
from mavctl.envelope_search import Bracket, Probe, SearchError, bracket_problem, search
from mavctl.errors import ArgumentError
from mavctl.metrics import compute_metrics, criterion_ratios, verdict

TOL, SMALLEST, LARGEST = 0.02, 1e-4, 10.0


def _linear(b):
    """A peak metric of a linear loop: ratio ∝ size, failing beyond ``b``."""
    return lambda s: Probe(s <= b, None if s <= b else "peak", {"peak": s / b})


def _settling(b, beats_per_efold=20.0, limit=100.0):
    """A settling time: a step function of log size (whole beats), failing beyond ``b``."""
    def passes(s):
        beats = math.ceil(limit + beats_per_efold * math.log(s / b))
        return Probe(beats <= limit, None if beats <= limit else "settle", {"settle": max(beats, 0) / limit})
    return passes


def _wavy(b):
    """A non-monotone ratio: it crosses 1 more than once (several boundaries)."""
    def passes(s):
        r = s / b * (1 + 0.3 * math.sin(25 * math.log(s)))
        return Probe(r <= 1, None if r <= 1 else "wavy", {"wavy": r})
    return passes


def _diverging(b):
    """Fails by divergence beyond ``b`` (ratio inf), the pinned input at its limit from b/2 on."""
    def passes(s):
        ok = s <= b
        return Probe(ok, None if ok else "diverged",
                     {"input": min(2 * s / b, 1.0), **({} if ok else {"diverged": math.inf})})
    return passes


def _unknown(b):
    """Runs stopped early: no ratios at all."""
    return lambda s: Probe(s <= b, None if s <= b else "attitude")


def _counted(fn):
    calls = []

    def passes(s):
        calls.append(s)
        return fn(s)
    return passes, calls


def _check(b, passes, start):
    """The verified bracket of both methods, and the probes were the search's only calls."""
    out = {}
    for method in es.METHODS:
        fn, calls = _counted(passes)
        br = search(fn, start, TOL, SMALLEST, LARGEST, method)
        assert bracket_problem(br, TOL, SMALLEST, LARGEST) is None
        assert list(br.sizes) == calls and br.runs == len(calls)
        if br.failing is not None and br.speed > 0:
            assert passes(br.speed).passed and not passes(br.failing).passed
            assert br.failing <= br.speed * (1 + TOL)
        out[method] = br
    return out


@pytest.mark.parametrize("make", [_linear, _settling, _diverging, _unknown])
@pytest.mark.parametrize("b, start", [(0.37, 0.1), (0.37, 3.0), (0.0123, 0.1), (2.93, 0.1), (0.1, 0.1)])
def test_monotone_boundaries_are_bracketed_to_the_tolerance(make, b, start):
    """Both methods bracket the one boundary b: within the tolerance of each other; never more than
    twice bisection's runs (plus two)."""
    out = _check(b, make(b), start)
    g, bi = out["guided"], out["bisect"]
    for br in (g, bi):
        assert br.speed <= b < br.failing
    assert abs(g.speed - bi.speed) <= TOL * max(g.speed, bi.speed)
    assert g.runs <= 2 * bi.runs + 2


def test_a_linear_ratio_is_found_in_three_runs():
    """ratio ∝ size: the first run predicts the boundary exactly; one probe just beyond, one inside."""
    for b in (0.0123, 0.37, 2.93):
        g = _check(b, _linear(b), 0.1)["guided"]
        bi = _check(b, _linear(b), 0.1)["bisect"]
        assert g.runs == 3 < bi.runs


def test_fewer_runs_than_bisection_over_many_boundaries():
    """Over boundaries spread across three decades, for each kind of ratio, fewer runs in total."""
    rng = np.random.default_rng(5)
    for make in (_linear, _settling, _diverging):
        runs = {m: 0 for m in es.METHODS}
        for b in 10 ** rng.uniform(-2, 0.5, 25):
            for method, br in _check(b, make(b), 0.1).items():
                runs[method] += br.runs
        assert runs["guided"] < runs["bisect"], (make.__name__, runs)
    runs = {m: sum(_check(b, _unknown(b), 0.1)[m].runs for b in 10 ** rng.uniform(-2, 0.5, 25)) for m in es.METHODS}
    assert runs["guided"] <= 2 * runs["bisect"]          # no ratios: bisection steps (in log size)


@pytest.mark.parametrize("b", [0.05, 0.37, 1.3])
def test_a_non_monotone_ratio_still_gives_a_verified_bracket(b):
    _check(b, _wavy(b), 0.1)


def test_the_zero_and_largest_ends():
    """Failing at every size: envelope 0 below 2 × the smallest size; passing at every size: the largest."""
    never = lambda s: Probe(False, "diverged", {"diverged": math.inf})
    always = lambda s: Probe(True, None, {"peak": s / 1e3})
    for method in es.METHODS:
        zero = search(never, 0.1, TOL, SMALLEST, LARGEST, method)
        assert zero.speed == 0.0 and zero.failing < 2 * SMALLEST and zero.criterion == "diverged"
        top = search(always, 0.1, TOL, SMALLEST, LARGEST, method)
        assert top.speed == LARGEST and top.failing is None and top.criterion is None
    finite = lambda s: Probe(s < 1e-5, None if s < 1e-5 else "peak", {"peak": s / 1e-5})   # below the smallest
    assert search(finite, 0.1, TOL, SMALLEST, LARGEST).speed == 0.0


def test_the_same_inputs_give_the_same_probes():
    a, b = (search(_settling(0.23), 0.1, TOL, SMALLEST, LARGEST) for _ in range(2))
    assert a == b
    # ratios that differ in their last bits (another BLAS split on a Dask worker) give the same probes
    noisy = lambda s: Probe(s <= 0.23, None if s <= 0.23 else "peak", {"peak": s / 0.23 * (1 + 1e-13)})
    assert search(noisy, 0.1, TOL, SMALLEST, LARGEST) == search(_linear(0.23), 0.1, TOL, SMALLEST, LARGEST)


@pytest.mark.parametrize("bad, problem", [
    (Bracket(1.0, 1.1, "peak", 2, (1.0, 1.1)), "wider than the tolerance"),
    (Bracket(1.0, None, None, 1, (1.0,)), "not the largest allowed"),
    (Bracket(0.0, 0.5, "peak", 1, (0.5,)), "not below 2 ×"),
    (Bracket(1.0, 1.01, "peak", 3, (1.0, 1.01)), "3 runs counted but 2 sizes"),
    (Bracket(1.0, 1.01, "peak", 2, (1.0, 1.005)), "never probed"),
])
def test_a_bracket_that_is_not_verified_is_caught(bad, problem, monkeypatch):
    """The check every search's result goes through names what is wrong (here: a defective search)."""
    assert problem in bracket_problem(bad, TOL, SMALLEST, LARGEST)
    monkeypatch.setattr(es, "guided_search", lambda *args: bad)
    with pytest.raises(SearchError, match=problem):
        search(_linear(1.0), 0.1, TOL, SMALLEST, LARGEST)
    assert bracket_problem(Bracket(1.0, 1.01, "peak", 2, (1.0, 1.01)), TOL, SMALLEST, LARGEST) is None


# -- the ratios ----------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def lqr():
    return design_for("fruit_fly", "lqr")


def test_an_unknown_method_is_refused(lqr):
    with pytest.raises(ArgumentError, match="search 'newton' is not known"):
        envelope(lqr, ("gust",), search="newton")


def _gust(lqr, size_U, **criteria):
    from mavctl.scenarios import load_scenarios
    from mavctl.scenario_kinds import Scaled

    gust = next(s for s in load_scenarios() if s.name == "gust_side")
    return dataclasses.replace(gust, speed=Scaled(size_U, "U"), criteria=dataclasses.replace(gust.criteria,
                                                                                           **criteria))


@pytest.mark.parametrize("size_U, criteria", [(0.1, {}), (0.3, {}), (0.1, {"attitude_limit": math.radians(1)}),
                                              (8.0, {})])
def test_criterion_ratios_are_each_verdict_failure_value_over_limit(lqr, size_U, criteria):
    """Every failure of the verdict has ratio > 1 (value ÷ limit, inf when it never settled or diverged),
    every other criterion ≤ 1; a passing run has every ratio ≤ 1."""
    run = simulate(lqr, _gust(lqr, size_U, **criteria), "linear", lqr.plant)
    m = compute_metrics(run, lqr.plant)
    v, ratios = verdict(m, run), criterion_ratios(m, run)
    failed = {f.criterion for f in v.failures}
    assert failed and not v.passed or not failed and v.passed
    for f in v.failures:
        expected = math.inf if f.value is None else f.value / f.limit
        assert ratios[f.criterion] == pytest.approx(expected) and ratios[f.criterion] > 1
    assert all(r <= 1 + 1e-9 for k, r in ratios.items() if k not in failed)
    assert "attitude_limit" in ratios and ratios["attitude_limit"] == pytest.approx(
        m.peak_attitude / run.scenario.criteria.attitude_limit)
    if size_U == 8.0:
        assert ratios["diverged"] == math.inf


def test_the_settling_guide_is_continuous_and_proportional_on_a_linear_loop(lqr):
    """The settling criterion guides by the largest normalised error from the limit on ÷ the tolerance:
    ≤ 1 exactly when the run settled in time, and — a linear closed loop inside its input limits —
    twice the gust gives twice the ratio (to 1e-4: the linear fidelity is linear to ~2e-6 here), where the settling time itself moves by whole beats."""
    g = {}
    for size in (0.05, 0.1, 0.19, 0.21):
        run = simulate(lqr, _gust(lqr, size), "linear", lqr.plant)
        m = compute_metrics(run, lqr.plant)
        g[size] = (guide_ratios(m, run, lqr.plant), verdict(m, run), m)
    assert g[0.1][0]["settle_wingbeats"] == pytest.approx(2 * g[0.05][0]["settle_wingbeats"], rel=1e-4)
    assert g[0.1][0]["attitude_limit"] == pytest.approx(2 * g[0.05][0]["attitude_limit"], rel=1e-4)
    for ratios, v, m in g.values():
        settled = "settle_wingbeats" not in {f.criterion for f in v.failures}
        assert (ratios["settle_wingbeats"] <= 1) == settled
    assert not g[0.21][1].passed and g[0.19][1].passed


# -- real controllers --------------------------------------------------------------------------

_POINTS = dict(families=("gust_curve",), directions=("+x", "+z"), durations=(10.0, 50.0))


@pytest.mark.parametrize("spec", ["lqr", "pole_placement", pytest.param("nmpc", marks=pytest.mark.slow)])
def test_on_real_controllers_the_same_envelope_in_fewer_runs(spec):
    """Guided and bisection on the fruit fly: each point within the tolerance of the other, each a verified
    bracket (passes at speed_U, fails at failing_speed_U with the criterion named), fewer runs in total."""
    c = design_for("fruit_fly", spec)
    guided, bisect = (envelope(c, search=m, **_POINTS) for m in ("guided", "bisect"))
    tol = guided.tolerance
    for g, b in zip(guided.points, bisect.points):
        assert (g.direction, g.duration_beats) == (b.direction, b.duration_beats)
        assert abs(g.speed_U - b.speed_U) <= tol * max(g.speed_U, b.speed_U), (g, b)
        assert g.speed_U < g.failing_speed_U <= g.speed_U * (1 + tol) * (1 + 1e-12)
        assert survives(c, envelope_scenario(g, g.speed_U), "linear", c.plant) == (True, None)
        assert survives(c, envelope_scenario(g, g.failing_speed_U), "linear", c.plant) == (False, g.criterion)
    assert sum(p.runs for p in guided.points) < sum(p.runs for p in bisect.points)


def test_the_severity_is_the_largest_ratio():
    assert Probe(False, "peak", {"peak": 1.5, "settle": 0.2, "diverged": math.inf}).severity == math.inf
    assert Probe(True, None, {"peak": 0.5, "settle": 0.7}).severity == 0.7
    assert Probe(True).severity is None and Probe(True, None, {}).severity == 0.0
