"""Hover trim on the blade-element model (conventions §6).

The trimmed wrench balances the weight; the untrimmed lift is checked against the lift
integral written out here with numpy (the moment r̂2² is all the strips need, so the
comparison is exact); the two trim variables carry the weight alike; a trim beyond the
vehicle's limit is refused with a message that names the limit.
"""

import math
import re

import numpy as np
import pytest

from mavctl import blade_element as be
from mavctl import kinematics as kin
from mavctl import trim as tr
from mavctl.errors import MavctlError, TrimError
from mavctl.vehicle import load_vehicle

from conftest import ROOT, SPECIES

_CACHE: dict = {}


def model(name: str) -> be.BladeElementModel:
    if name not in _CACHE:
        _CACHE[name] = be.BladeElementModel(load_vehicle(name))
    return _CACHE[name]


def trimmed(name: str, variable: str = "stroke_amplitude") -> tr.Trim:
    key = (name, variable)
    if key not in _CACHE:
        _CACHE[key] = tr.trim(load_vehicle(name), model(name), variable=variable)
    return _CACHE[key]


def lift_integral(vehicle, kinematics, points: int = 64) -> float:
    """Mean over a beat of Σ_wings ½ρR³c̄ r̂2² C_N(α) cos α φ̇² [N], from the formulas of §2–§3.

    Independent of mavctl: the kinematics and Dickinson's fits are written out here.
    """
    deg = math.pi / 180
    x, w = np.polynomial.legendre.leggauss(points)
    total = 0.0
    for wing in (kinematics.left, kinematics.right):
        sig, amp, eta, n = wing.split_cycle, wing.stroke_amplitude, wing.rotation_amplitude, kinematics.flap_frequency
        for lo, hi, theta0 in ((0.0, sig, 0.0), (sig, 1.0, math.pi)):
            t = lo + (hi - lo) * 0.5 * (x + 1)
            weight = (hi - lo) * 0.5 * w
            theta = theta0 + math.pi * (t - lo) / (hi - lo)
            phidot = -0.5 * amp * math.pi / (hi - lo) * n * np.sin(theta)   # d/dt of (Φ/2) cos θ
            alpha = math.pi / 2 - eta * np.abs(np.sin(theta))
            a = alpha / deg
            cl = 0.225 + 1.58 * np.sin((2.13 * a - 7.20) * deg)
            cd = 1.92 - 1.55 * np.cos((2.04 * a - 9.82) * deg)
            cn = np.hypot(cl, cd)
            total += np.dot(weight, 0.5 * vehicle.air_density * vehicle.wing_length**3 * vehicle.mean_chord
                            * vehicle.r2**2 * cn * np.cos(alpha) * phidot**2)
    return total


def test_trim_residual_is_tiny(species):
    t = trimmed(species)
    assert t.residual.shape == (6,)
    assert np.max(np.abs(t.residual)) <= 1e-9
    assert t.trim_variable == "stroke_amplitude"
    assert t.value == t.kinematics.left.stroke_amplitude == t.kinematics.right.stroke_amplitude


def test_trimmed_lift_equals_the_weight(species):
    v = load_vehicle(species)
    t = trimmed(species)
    w = model(species).mean_wrench(t.kinematics)
    assert w[2] == pytest.approx(v.weight, rel=1e-9)
    assert np.max(np.abs(w[:2])) < 1e-9 * v.weight
    assert np.max(np.abs(w[3:])) < 1e-9 * v.weight * v.wing_length
    # symmetric file kinematics: no stroke offset is needed (wing base straight above the CoM);
    # only the trim variable moves
    assert abs(t.kinematics.left.stroke_offset) < 1e-9
    file_k = kin.from_vehicle(v)
    for side in ("left", "right"):
        a, b = getattr(t.kinematics, side), getattr(file_k, side)
        assert (a.split_cycle, a.rotation_amplitude) == (b.split_cycle, b.rotation_amplitude)
    assert t.kinematics.flap_frequency == v.flap_frequency


def test_untrimmed_lift_matches_the_lift_integral(species):
    """lift_over_weight_untrimmed equals Σ ½ρR³c̄ r̂2² ⟨C_N cos α φ̇²⟩ / mg (strips match r̂2 exactly)."""
    v = load_vehicle(species)
    t = trimmed(species)
    expected = lift_integral(v, kin.from_vehicle(v)) / v.weight
    assert t.lift_over_weight_untrimmed == pytest.approx(expected, rel=1e-9)
    # and the trimmed kinematics carry the weight by the same integral
    assert lift_integral(v, t.kinematics) == pytest.approx(v.weight, rel=1e-9)


def test_untrimmed_lift_differs_from_weight_for_the_papers_kinematics():
    """Conventions §4: the paper's kinematics do not carry the weight under this model."""
    ratios = {name: trimmed(name).lift_over_weight_untrimmed for name in SPECIES}
    assert max(abs(r - 1) for r in ratios.values()) > 0.2


def test_trim_amplitude_follows_the_lift_ratio(species):
    """Lift ∝ (Φn)² at hover, so Φ_trim = Φ_file / sqrt(lift/weight)."""
    v = load_vehicle(species)
    t = trimmed(species)
    assert t.value == pytest.approx(v.stroke_amplitude / math.sqrt(t.lift_over_weight_untrimmed), rel=1e-9)


def test_trimming_on_flap_frequency_gives_the_same_lift(species):
    v = load_vehicle(species)
    by_n = trimmed(species, "flap_frequency")
    by_amp = trimmed(species)
    assert by_n.trim_variable == "flap_frequency"
    assert np.max(np.abs(by_n.residual)) <= 1e-9
    assert by_n.value == by_n.kinematics.flap_frequency
    assert by_n.kinematics.left.stroke_amplitude == pytest.approx(v.stroke_amplitude, rel=1e-15)
    assert model(species).mean_wrench(by_n.kinematics)[2] == pytest.approx(v.weight, rel=1e-9)
    assert lift_integral(v, by_n.kinematics) == pytest.approx(v.weight, rel=1e-9)
    # the same stroke speed Φn carries the weight whichever variable moves
    assert by_n.value * v.stroke_amplitude == pytest.approx(v.flap_frequency * by_amp.value, rel=1e-9)
    assert by_n.lift_over_weight_untrimmed == by_amp.lift_over_weight_untrimmed


def _vehicle_with_limit(tmp_path, max_deg: float):
    text = (ROOT / "plants" / "stalk_eyed_fly.toml").read_text()
    text, count = re.subn(r"(?m)^max_stroke_amplitude\s*=.*$",
                          f'max_stroke_amplitude = {{ value = {max_deg:g}, unit = "deg" }}', text)
    assert count == 1
    path = tmp_path / "limited_stalk_eyed_fly.toml"
    path.write_text(text)
    v = load_vehicle(path)
    assert v.max_stroke_amplitude == pytest.approx(math.radians(max_deg))
    return v


def test_trim_beyond_the_stroke_limit_is_refused(tmp_path):
    """The stalk-eyed fly needs Φ ≈ 160° to hover; with a 120° limit the trim must fail."""
    assert math.degrees(trimmed("stalk_eyed_fly").value) == pytest.approx(160, abs=2)
    v = _vehicle_with_limit(tmp_path, 120)
    coarse = be.BladeElementModel(v, n_strips=4, points_per_halfstroke=8)
    with pytest.raises(TrimError) as info:
        tr.trim(v, coarse)
    message = str(info.value)
    assert isinstance(info.value, MavctlError)
    assert "120 deg" in message
    assert "max_stroke_amplitude" in message
    assert v.name in message
    # the same file with room to spare trims
    roomy = _vehicle_with_limit(tmp_path, 170)
    assert math.degrees(tr.trim(roomy, be.BladeElementModel(roomy, n_strips=4, points_per_halfstroke=8)).value) < 170


def test_unknown_trim_variable_is_refused():
    with pytest.raises(TrimError, match="stroke_amplitude, flap_frequency"):
        tr.trim(load_vehicle("fruit_fly"), model("fruit_fly"), variable="rotation_amplitude")


def test_trim_to_dict_is_plain():
    d = trimmed("fruit_fly").to_dict()
    assert d["trim_variable"] == "stroke_amplitude"
    assert set(d["residual"]) == set(be.WRENCH)
    assert d["kinematics"]["left"]["stroke_amplitude"] == d["value"]
