"""Gust-tolerance envelopes (mavctl.envelope): bracketing, monotonicity, symmetry, open loop, workers."""

import dataclasses
import json

import numpy as np
import pytest

from mavctl.closed_loop import open_loop
from mavctl.controllers import Controller, design_for
from mavctl import cli
from mavctl.envelope import FAMILIES, envelope, envelope_scenario, survives
from mavctl.errors import ArgumentError
from mavctl.scenario_kinds import GustScenario

Y = ("+y", "-y")


@pytest.fixture(scope="module")
def lqr():
    return design_for("fruit_fly", "lqr")


@pytest.fixture(scope="module")
def gust_y(lqr):
    return envelope(lqr, ("gust",), directions=Y)


def test_bisection_brackets_the_envelope(lqr, gust_y):
    """The size at the envelope passes, × (1 + tolerance) fails, and the failing size found
    lies within the tolerance with the criterion reported."""
    tol = gust_y.tolerance
    for p in gust_y.points:
        assert p.speed_U > 0 and p.failing_speed_U is not None
        assert p.failing_speed_U <= p.speed_U * (1 + tol) * (1 + 1e-12)
        assert p.speed_m_per_s == pytest.approx(p.speed_U * lqr.plant.vehicle.mean_flapping_speed)
        assert survives(lqr, envelope_scenario(p, p.speed_U), "linear", lqr.plant) == (True, None)
        ok, why = survives(lqr, envelope_scenario(p, p.speed_U * (1 + tol)), "linear", lqr.plant)
        assert not ok and why
        assert survives(lqr, envelope_scenario(p, p.failing_speed_U), "linear", lqr.plant) == (False, p.criterion)


def test_symmetric_directions_agree(gust_y):
    """The fruit fly is left-right symmetric: the ±y gust envelopes agree to the tolerance."""
    plus, minus = (gust_y.select("gust")[k].speed_U for k in range(2))
    assert abs(plus - minus) <= gust_y.tolerance * max(plus, minus)


def test_envelope_shrinks_with_the_input_limits(lqr, gust_y):
    """Quartering the simulated plant's input range and rate limits shrinks the envelope (halving
    them does not: at the nominal edge the gust fails on settling time, not on the inputs)."""
    lim = lqr.plant.limits
    small = dataclasses.replace(lqr.plant, limits=dataclasses.replace(
        lim, lower=0.25 * lim.lower, upper=0.25 * lim.upper, rate=0.25 * lim.rate))
    env = envelope(lqr, ("gust",), directions=("+y",), plant=small)
    nominal = gust_y.select("gust")[0]
    assert env.points[0].speed_U < nominal.speed_U / (1 + gust_y.tolerance)


def test_open_loop_envelope_is_zero(lqr):
    """The open-loop vehicle (unstable hover) fails at the smallest size tried."""
    env = envelope(open_loop(lqr.plant), ("gust",), directions=("+y",))
    p = env.points[0]
    assert p.speed_U == 0.0 and p.speed_m_per_s == 0.0
    assert p.criterion and p.failing_speed_U is not None and p.failing_speed_U < 2e-4


@pytest.mark.slow
def test_serial_equals_parallel(lqr):
    """Workers rebuild the controller from the vehicle and spec, and the simulated plant with
    its limits: the same points."""
    lim = lqr.plant.limits
    small = dataclasses.replace(lqr.plant, limits=dataclasses.replace(lim, lower=0.8 * lim.lower,
                                                                      upper=0.8 * lim.upper))
    kw = dict(families=("gust", "wind_step"), directions=("+z",), tolerance=0.05, plant=small)
    serial = envelope(lqr, **kw)
    parallel = envelope(lqr, workers=2, **kw)
    assert serial.to_dict() == parallel.to_dict()


def test_to_dict_has_one_entry_per_family_direction_fidelity(gust_y):
    d = json.loads(json.dumps(gust_y.to_dict()))
    assert [(e["family"], e["direction"], e["fidelity"]) for e in d["entries"]] == [
        ("gust", "+y", "linear"), ("gust", "-y", "linear")]
    for e in d["entries"]:
        assert {"speed_U", "speed_m_per_s", "criterion"} <= set(e)
    assert d["schema"] == 1 and d["mavctl_version"] and d["units"]["speed_m_per_s"] == "m/s"
    assert gust_y.worst("gust").speed_U == min(e["speed_U"] for e in d["entries"])


def test_gust_curve_scenarios_keep_the_tail(lqr):
    """A longer gust gets a longer run with the template's tail after it; the shape is 1-cosine."""
    env = envelope(open_loop(lqr.plant), ("gust_curve",), directions=("+x",), durations=(5, 100), tolerance=0.5)
    assert [p.duration_beats for p in env.points] == [5.0, 100.0]
    short, long = (envelope_scenario(p, 0.1) for p in env.points)
    assert isinstance(long, GustScenario) and long.duration_beats == 100.0
    assert long.beats - long.start_beat - 100 == short.beats - short.start_beat - 20
    wind = long.wind(lqr.plant.vehicle)[:, 0]
    assert np.argmax(wind) == long.start_beat + 50
    assert wind.max() == pytest.approx(0.1 * lqr.plant.vehicle.mean_flapping_speed)


@pytest.mark.parametrize("kwargs, key", [
    (dict(families=("hurricane",)), "family 'hurricane'"),
    (dict(fidelities=("exact",)), "fidelity 'exact'"),
    (dict(directions=("up",)), "direction 'up'"),
    (dict(tolerance=0.0), "tolerance"),
    (dict(workers=0), "workers"),
    (dict(min_speed_U=1.0, max_speed_U=0.5), "min_speed_U"),
])
def test_bad_requests_are_refused(lqr, kwargs, key):
    with pytest.raises(ArgumentError, match=key):
        envelope(lqr, **{"families": ("gust",), **kwargs})


def test_workers_need_a_spec(lqr):
    bare = Controller.from_gain(lqr.plant, lqr.K, lqr.dt)
    with pytest.raises(ArgumentError, match="no spec"):
        envelope(bare, ("gust",), directions=Y, workers=2)


def test_command_prints_json(capsys):
    assert cli.main(["envelope", "fruit_fly", "lqr", "--family", "turbulence", "--tolerance", "0.1", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert [(e["family"], e["fidelity"]) for e in d["entries"]] == [("turbulence", "linear")]
    assert d["entries"][0]["speed_U"] > 0 and d["entries"][0]["criterion"]
    assert set(FAMILIES) == {"gust", "gust_curve", "wind_step", "turbulence"}


def test_text_table(gust_y):
    from mavctl.envelope import format_envelope

    text = format_envelope(gust_y)
    p = gust_y.points[0]
    assert f"{p.speed_U:.4g}" in text and f"{p.speed_m_per_s:.4g}" in text and p.criterion in text
    assert len(text.splitlines()) == 2 + len(gust_y.points)


@pytest.mark.slow
def test_dask_cluster_equals_serial(lqr):
    """The points leave the machine through a Dask scheduler and come back identical."""
    distributed = pytest.importorskip("distributed")
    kw = dict(families=("wind_step",), directions=("+x", "+z"), tolerance=0.05)
    serial = envelope(lqr, **kw)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                  silence_logs=40) as cluster:
        remote = envelope(lqr, scheduler=cluster.scheduler_address, **kw)
    assert remote.to_dict() == serial.to_dict()


def test_templates_must_exist(lqr):
    """A scenario list without a turbulence entry cannot build the turbulence family."""
    from mavctl.scenarios import load_scenarios

    only_gusts = [s for s in load_scenarios() if isinstance(s, GustScenario)]
    with pytest.raises(ArgumentError, match="no 'turbulence' entry"):
        envelope(lqr, ("gust", "turbulence"), scenarios=only_gusts)
    assert envelope(lqr, ("gust",), directions=("+x",), tolerance=0.5, scenarios=only_gusts).points[0].speed_U > 0
