"""Scenarios: the Dryden turbulence has its stated intensity and correlation, the gust is
1 − cos, relative units scale with the vehicle, and bad scenario files fail with one
clear message."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mavctl.errors import SpecFileError
from mavctl.scenarios import (KINDS, SCENARIO_KINDS, GustScenario, Scaled, Scenario, TurbulenceScenario,
                              dryden_turbulence, load_scenarios)
from mavctl.signals import STATE_INDEX as I
from mavctl.vehicle import load_vehicle


# -- scenarios ----------------------------------------------------------------------------------

def _autocorrelation(x, lag):
    x = x - x.mean()
    return float(np.mean(x[:-lag] * x[lag:]) / np.var(x))


@pytest.mark.slow
def test_dryden_turbulence_intensity_and_correlation():
    sigma, tau = 0.3, 20.0
    series = dryden_turbulence(200_000, sigma, tau, seed=11)
    assert series.shape == (200_000, 3)
    assert np.allclose(series.std(axis=0), sigma, rtol=0.03)
    assert np.all(np.abs(series.mean(axis=0)) < 0.05 * sigma)
    along, cross1, cross2 = series.T
    # along-wind 1/(1 + τs): R(t) = σ² e^{−t/τ}
    assert _autocorrelation(along, int(tau)) == pytest.approx(math.exp(-1), abs=0.03)
    assert _autocorrelation(along, int(2 * tau)) == pytest.approx(math.exp(-2), abs=0.03)
    # cross-wind (1 + √3 τs)/(1 + τs)²: R(t) = σ² (1 − t/2τ) e^{−t/τ}
    for c in (cross1, cross2):
        assert _autocorrelation(c, int(tau)) == pytest.approx(0.5 * math.exp(-1), abs=0.03)
        assert _autocorrelation(c, int(2 * tau)) == pytest.approx(0.0, abs=0.03)
    # the three components are independent
    assert abs(np.corrcoef(series.T)[np.triu_indices(3, 1)]).max() < 0.03
    short = dryden_turbulence(1000, sigma, tau, seed=11)
    assert np.array_equal(short, dryden_turbulence(1000, sigma, tau, seed=11))
    assert not np.allclose(short, dryden_turbulence(1000, sigma, tau, seed=12))


def test_turbulence_scenario_maps_the_series_onto_the_direction():
    v = load_vehicle("fruit_fly")
    U = v.mean_flapping_speed
    sc = TurbulenceScenario(name="t", beats=300, speed=Scaled(0.02, "U"), direction=(0.0, 3.0, 4.0),
                  correlation_beats=15.0, start_beat=40, seed=4)
    wind = sc.wind(v)
    series = dryden_turbulence(300, 0.02 * U, 15.0, 4)
    d = np.array([0.0, 0.6, 0.8])
    assert np.all(wind[:40] == 0)
    tol = 1e-12 * 0.02 * U
    assert np.allclose(wind[40:] @ d, series[40:, 0], rtol=0, atol=tol)
    assert np.allclose(np.linalg.norm(wind[40:] - np.outer(wind[40:] @ d, d), axis=1),
                       np.linalg.norm(series[40:, 1:], axis=1), rtol=0, atol=tol)


def test_gust_is_one_minus_cosine():
    v = load_vehicle("hawkmoth")
    U = v.mean_flapping_speed
    sc = GustScenario(name="g", beats=60, speed=Scaled(0.1, "U"), direction=(0.0, 3.0, 4.0),
                  duration_beats=20.0, start_beat=10)
    wind = sc.wind(v)
    k = np.arange(60)
    t = (k - 10) / 20
    shape = np.where((k >= 10) & (k <= 30), 0.5 * (1 - np.cos(2 * np.pi * t)), 0.0)
    assert np.allclose(wind, np.outer(0.1 * U * shape, [0.0, 0.6, 0.8]), rtol=1e-12, atol=0)
    assert np.linalg.norm(wind[20]) == pytest.approx(0.1 * U, rel=1e-12)        # the peak, mid-gust
    assert np.all(np.linalg.norm(wind, axis=1) <= 0.1 * U * (1 + 1e-12))
    assert np.all(wind[:11] == 0) and np.all(wind[30:] == 0)


def test_speeds_in_U_and_lengths_in_R_scale_with_the_vehicle(tmp_path):
    path = tmp_path / "scaled.toml"
    path.write_text("""
[[scenario]]
name = "gust"
kind = "gust"
speed = { value = 0.1, unit = "U" }
direction = [-1, 0, 0]
beats = 80

[[scenario]]
name = "gust_si"
kind = "gust"
speed = { value = 0.2, unit = "m/s" }
beats = 80

[[scenario]]
name = "climb"
kind = "position_step"
axis = "z"
distance = { value = 2, unit = "R" }
beats = 80
""")
    gust, gust_si, climb = load_scenarios(path)
    fly, moth = load_vehicle("fruit_fly"), load_vehicle("hawkmoth")
    assert fly.mean_flapping_speed != pytest.approx(moth.mean_flapping_speed, rel=0.1)
    wf, wm = gust.wind(fly), gust.wind(moth)
    assert np.allclose(wf / fly.mean_flapping_speed, wm / moth.mean_flapping_speed, rtol=1e-12, atol=0)
    assert np.abs(wf).max() == pytest.approx(0.1 * fly.mean_flapping_speed, rel=1e-12)
    assert np.array_equal(gust_si.wind(fly), gust_si.wind(moth))
    assert np.abs(gust_si.wind(fly)).max() == pytest.approx(0.2, rel=1e-12)
    rf, rm = climb.reference(fly, 79), climb.reference(moth, 79)
    assert rf[I["z"]] == pytest.approx(2 * fly.wing_length, rel=1e-12)
    assert rm[I["z"]] == pytest.approx(2 * moth.wing_length, rel=1e-12)


GUST = '[[scenario]]\nname = "g"\nkind = "gust"\nspeed = { value = 0.1, unit = "U" }\nbeats = 100\n'
BAD_SCENARIOS = {
    "unknown_key": (GUST + 'colour = "red"\n', ["scenario[0].colour", "unknown key"]),
    "unknown_top_level_key": ('colour = "red"\n' + GUST, ["colour"]),
    "unknown_kind": (GUST.replace('"gust"', '"storm"'), ["kind", "'storm'", "gust", "turbulence"]),
    "missing_speed": ('[[scenario]]\nname = "g"\nkind = "gust"\nbeats = 100\n', ["'g'.speed", "missing", "gust"]),
    "missing_mode": ('[[scenario]]\nname = "m"\nkind = "mode"\namplitude = { value = 5, unit = "deg" }\nbeats = 100\n',
                     ["'m'.mode", "missing"]),
    "missing_distance": ('[[scenario]]\nname = "p"\nkind = "position_step"\naxis = "x"\nbeats = 100\n',
                         ["'p'.distance", "missing"]),
    "bad_unit": (GUST.replace('unit = "U"', 'unit = "furlong"'), ["'g'.speed", "'furlong'", "U", "m/s"]),
    "length_unit_for_speed": (GUST.replace('unit = "U"', 'unit = "R"'), ["'g'.speed", "'R'"]),
    "bad_direction": (GUST + "direction = [0, 0, 0]\n", ["'g'.direction", "three"]),
    "short_direction": (GUST + "direction = [1, 0]\n", ["'g'.direction"]),
    "start_after_end": (GUST + "start_beat = 150\n", ["'g'.start_beat", "150", "100"]),
    "duplicate_name": (GUST + GUST, ["'g'", "twice"]),
    "bad_criterion": (GUST + "[scenario.criteria]\nsettle_wingbeats = -1\n", ["criteria.settle_wingbeats", "> 0"]),
}


STEP = ('[[scenario]]\nname = "late"\nkind = "position_step"\naxis = "x"\ndistance = { value = 1, unit = "R" }\n'
        'start_beat = 500\nbeats = 300\n')
BAD_SCENARIOS["step_start_after_end"] = (STEP, ["'late'.start_beat", "500", "300"])


@pytest.mark.parametrize("case", list(BAD_SCENARIOS))
def test_bad_scenario_file(tmp_path, case):
    text, needles = BAD_SCENARIOS[case]
    path = tmp_path / f"{case}.toml"
    path.write_text(text)
    with pytest.raises(SpecFileError) as err:
        load_scenarios(path)
    msg = str(err.value)
    assert msg.startswith(str(path))
    for needle in needles:
        assert needle in msg, f"{needle!r} not in {msg!r}"


def test_each_kind_is_its_own_class_and_the_base_is_the_undisturbed_hover(plants):
    by_kind = {s.kind: type(s) for s in load_scenarios()}
    assert set(by_kind) == set(KINDS) and all(SCENARIO_KINDS[k] is c for k, c in by_kind.items())
    assert by_kind["gust"] is GustScenario and by_kind["turbulence"] is TurbulenceScenario
    p = plants("fruit_fly")
    hover = Scenario(name="hover", beats=7)
    assert hover.kind == "hover" and hover.kind not in KINDS and hover.onset_beat == 0
    assert np.all(hover.wind(p.vehicle) == 0) and hover.wind(p.vehicle).shape == (7, 3)
    assert np.all(hover.reference(p.vehicle, 3) == 0) and np.all(hover.initial_state(p) == 0)
    assert hover.overshoot(np.ones((7, 12)), np.ones((8, 12))) is None
