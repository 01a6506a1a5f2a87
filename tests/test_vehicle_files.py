"""Vehicle files: bundled ones load; every kind of bad input gets its named error."""

import math
import re

import pytest

from mavctl.errors import VehicleFileError
from mavctl.vehicle import bundled_vehicles, load_vehicle

from conftest import ROOT, SPECIES


def test_bundled_vehicles_are_the_papers_four():
    assert set(SPECIES) <= set(bundled_vehicles())


def test_table_ii_values_in_si(species):
    v = load_vehicle(species)
    expected = {  # Table II, converted by hand: mass g→kg, lengths mm→m, Φ deg→rad
        "fruit_fly": (9.6e-7, 2.39e-3, 0.8e-3, 218, 140, 0.20 * 2.5e-3, 45),
        "hawkmoth": (1.62e-3, 48.8e-3, 18.6e-3, 26, 98, 0.27 * 39.5e-3, 50),
        "stalk_eyed_fly": (7.0e-6, 4.46e-3, 0.94e-3, 170, 140, 0.25 * 6.23e-3, 70),
        "bumblebee": (1.75e-4, 13.2e-3, 4.01e-3, 155, 116, 0.21 * 18.6e-3, 57.5),
    }[species]
    m, R, c, n, Phi, l1, chi = expected
    assert v.mass == pytest.approx(m)
    assert v.wing_length == pytest.approx(R)
    assert v.mean_chord == pytest.approx(c)
    assert v.flap_frequency == pytest.approx(n)
    assert v.stroke_amplitude == pytest.approx(math.radians(Phi))
    assert v.wing_base_height == pytest.approx(l1)
    assert v.free_body_angle == pytest.approx(math.radians(chi))
    assert v.source and "Table II" in v.source


def test_load_by_path_equals_load_by_name():
    assert load_vehicle(ROOT / "plants" / "hawkmoth.toml") == load_vehicle("hawkmoth")
    assert load_vehicle(str(ROOT / "plants" / "hawkmoth.toml")) == load_vehicle("hawkmoth")


def _write(tmp_path, text):
    path = tmp_path / "vehicle.toml"
    path.write_text(text)
    return path


def _sub(text, pattern, repl):
    new, count = re.subn(pattern, repl, text, count=1, flags=re.M)
    assert count == 1, pattern
    return new


CASES = [
    # (id, pattern, replacement, key named in the error, words the error must hold)
    ("mass zero", r"^mass = .*$", 'mass = { value = 0, unit = "g" }', "body.mass", ["0", "> 0"]),
    ("mass negative", r"^mass = .*$", 'mass = { value = -1e-3, unit = "g" }', "body.mass", ["-0.001", "> 0"]),
    ("body length negative", r"^length = \{ value = 2.5.*$", 'length = { value = -2.5, unit = "mm" }',
     "body.length", ["-2.5", "> 0"]),
    ("wing length zero", r"^length = \{ value = 2.39.*$", 'length = { value = 0, unit = "mm" }',
     "wing.length", ["> 0"]),
    ("chord negative", r"^mean_chord = .*$", 'mean_chord = { value = -0.8, unit = "mm" }', "wing.mean_chord",
     ["> 0"]),
    ("frequency zero", r"^flap_frequency = .*$", 'flap_frequency = { value = 0, unit = "Hz" }',
     "kinematics.flap_frequency", ["> 0"]),
    ("amplitude zero", r"^stroke_amplitude = .*$", 'stroke_amplitude = { value = 0, unit = "deg" }',
     "kinematics.stroke_amplitude", ["(0, 180]"]),
    ("amplitude above 180", r"^stroke_amplitude = .*$", 'stroke_amplitude = { value = 181, unit = "deg" }',
     "kinematics.stroke_amplitude", ["181", "(0, 180]"]),
    ("amplitude in rad above pi", r"^stroke_amplitude = .*$", 'stroke_amplitude = { value = 3.2, unit = "rad" }',
     "kinematics.stroke_amplitude", ["3.2", "(0, 180]"]),
    ("r1 above r2", r"^r1 = .*$", "r1 = 0.56", "wing.r1, wing.r2, wing.r3", ["r1 < r2 < r3"]),
    ("r2 above r3", r"^r2 = .*$", "r2 = 0.60", "wing.r1, wing.r2, wing.r3", ["r1 < r2 < r3"]),
    ("r3 above 1", r"^r3 = .*$", "r3 = 1.2", "wing.r3", ["1.2", "(0, 1]"]),
    ("inertia not positive definite", r"^Ixz = .*$", 'Ixz = { value = -4e-13, unit = "kg*m^2" }',
     "body.inertia", ["not positive definite"]),
    ("inertia diagonal negative", r"^Iyy = .*$", 'Iyy = { value = -5.06e-13, unit = "kg*m^2" }',
     "body.inertia.Iyy", ["> 0"]),
    ("nan", r"^mass = .*$", 'mass = { value = nan, unit = "g" }', "body.mass", ["not a finite number"]),
    ("inf", r"^r2 = .*$", "r2 = inf", "wing.r2", ["not a finite number"]),
    ("missing key", r"^mass = .*$\n", "", "body.mass", ["missing required key"]),
    ("missing section", r"^\[wing\]$", "[wings]", "wings", ["unknown key"]),
    ("unknown key", r"^r3 = .*$", "r3 = 0.59\nr4 = 0.7", "wing.r4", ["unknown key", "allowed"]),
    ("wrong type number", r"^r1 = .*$", 'r1 = "0.49"', "wing.r1", ["expected a number", "str"]),
    ("wrong type string", r"^name = .*$", "name = 3", "name", ["expected a string"]),
    ("bool is not a number", r"^r1 = .*$", "r1 = true", "wing.r1", ["expected a number"]),
    ("unit missing", r"^mass = .*$", "mass = 9.6e-4", "body.mass", ["unit"]),
    ("unit wrong kind", r"^mass = .*$", 'mass = { value = 9.6e-4, unit = "mm" }', "body.mass",
     ["'mm'", "allowed: kg, g, mg"]),
    ("split cycle outside", r"^split_cycle = .*$", "split_cycle = 1.0", "kinematics.split_cycle", ["(0, 1)"]),
    # physical ranges (generous, finite)
    ("wing base 399 body lengths", r"^wing_base_height = .*$", 'wing_base_height = { value = 399, unit = "body_length" }',
     "body.wing_base_height", ["399 body lengths", "within ±1 body length"]),
    ("wing base below by more than the body", r"^wing_base_height = .*$",
     'wing_base_height = { value = -3, unit = "mm" }', "body.wing_base_height", ["-1.2 body lengths"]),
    ("mass one tonne", r"^mass = .*$", 'mass = { value = 1000, unit = "kg" }', "body.mass", ["1000 kg", "<= 100 kg"]),
    ("body 20 m long", r"^length = \{ value = 2.5, unit = \"mm\" \}$", 'length = { value = 20, unit = "m" }',
     "body.length", ["<= 10 m"]),
    ("frequency 1 MHz", r"^flap_frequency = .*$", 'flap_frequency = { value = 1e6, unit = "Hz" }',
     "kinematics.flap_frequency", ["<= 1000 Hz"]),
    ("inertia huge", r"^Iyy = .*$", 'Iyy = { value = 1e9, unit = "kg*m^2" }', "body.inertia.Iyy", ["<= 10000"]),
    ("free body angle 200 deg", r"^free_body_angle = .*$", 'free_body_angle = { value = 200, unit = "deg" }',
     "body.free_body_angle", ["200 deg", "[-90, 90] deg"]),
    ("air density of lead", r"^air_density = .*$", 'air_density = { value = 11340, unit = "kg/m^3" }',
     "environment.air_density", ["<= 2000"]),
    # names: they become file names and python-control system names
    ("name an absolute path", r"^name = .*$", 'name = "/tmp/evil"', "name", ["'/tmp/evil'", "letters, digits"]),
    ("name with a dot", r"^name = .*$", 'name = "fruit.fly"', "name", ["'fruit.fly'", "starting with a letter"]),
    ("name from a digit", r"^name = .*$", 'name = "1fly"', "name", ["'1fly'", "not allowed"]),
    ("name empty", r"^name = .*$", 'name = ""', "name", ["''", "not allowed"]),
    ("name too long", r"^name = .*$", f'name = "{"f" * 65}"', "name", ["at most 64 characters"]),
    # a huge value is quoted short
    ("huge name", r"^name = .*$", f'name = "{"x" * 100_000}"', "name", ["(100002 characters)"]),
    ("huge unit", r"^mass = .*$", f'mass = {{ value = 1, unit = "{"u" * 100_000}" }}', "body.mass",
     ["(100002 characters)"]),
]


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_validation_errors_name_file_key_and_value(tmp_path, fruit_fly_text, case):
    _id, pattern, repl, key, words = case
    path = _write(tmp_path, _sub(fruit_fly_text, pattern, repl))
    with pytest.raises(VehicleFileError) as info:
        load_vehicle(path)
    message = str(info.value)
    assert str(path) in message
    assert key in message
    for word in words:
        assert word in message, (word, message)
    assert "\n" not in message


def test_not_toml(tmp_path):
    path = _write(tmp_path, "this is [not toml\n")
    with pytest.raises(VehicleFileError, match="not valid TOML"):
        load_vehicle(path)


def test_missing_file_and_unknown_name(tmp_path):
    with pytest.raises(VehicleFileError, match="no such file"):
        load_vehicle(tmp_path / "absent.toml")
    with pytest.raises(VehicleFileError, match="bundled.*fruit_fly"):
        load_vehicle("dragonfly")


def test_units_convert(tmp_path, fruit_fly_text):
    text = _sub(fruit_fly_text, r"^mass = .*$", 'mass = { value = 0.96, unit = "mg" }')
    text = _sub(text, r"^stroke_amplitude = .*$", f'stroke_amplitude = {{ value = {math.radians(140)!r}, unit = "rad" }}')
    text = _sub(text, r"^wing_base_height = .*$", 'wing_base_height = { value = 0.5, unit = "mm" }')
    v = load_vehicle(_write(tmp_path, text))
    ref = load_vehicle("fruit_fly")
    assert v.mass == pytest.approx(ref.mass)
    assert v.stroke_amplitude == pytest.approx(ref.stroke_amplitude)
    assert v.wing_base_height == pytest.approx(ref.wing_base_height)


def test_optional_sections_default(tmp_path, fruit_fly_text):
    text = fruit_fly_text.split("[environment]")[0]
    text = _sub(text, r"^split_cycle = .*$\n", "")
    v = load_vehicle(_write(tmp_path, text))
    assert v.air_density == 1.2 and v.gravity == 9.81 and v.split_cycle == 0.5


def test_impossible_area_moments_are_refused(tmp_path, fruit_fly_text):
    """r̂1 < r̂2 < r̂3 ≤ 1 holds, but no chord on [0, R] has E[r³] ≥ E[r²]."""
    text = _sub(_sub(fruit_fly_text, r"^r2 = .*$", "r2 = 0.6"), r"^r3 = .*$", "r3 = 0.72")
    with pytest.raises(VehicleFileError, match=r"r3\^3 < r2\^2 < r1"):
        load_vehicle(_write(tmp_path, text))


# -- measured chord tables ---------------------------------------------------------------------

def _table(radius, chord):
    fmt = lambda xs: "[" + ", ".join(repr(float(x)) for x in xs) + "]"  # noqa: E731
    return f"\n[wing.chord_table]\nradius = {fmt(radius)}\nchord = {fmt(chord)}\n"


def _measured_like_fruit_fly(n=41):
    """A 'measured' chord: the moment-matched shape of the fruit fly sampled at n points."""
    import numpy as np

    from mavctl.blade_element import chord_shape

    r = np.linspace(0.0, 1.0, n)
    c = chord_shape(0.49, 0.545, 0.59)(r)
    return r, c / np.trapezoid(c, r)


def _with_table(text, radius, chord):
    return text.replace("\n[kinematics]", _table(radius, chord) + "\n[kinematics]", 1)


def test_chord_table_drives_the_strip_model(tmp_path, fruit_fly_text):

    from mavctl import blade_element as be
    from mavctl import kinematics as kin
    from mavctl.vehicle import chord_table_moments

    r, c = _measured_like_fruit_fly()
    v = load_vehicle(_write(tmp_path, _with_table(fruit_fly_text, r, c)))
    assert v.chord_table is not None and len(v.chord_table[0]) == 41
    _area, r1, r2, r3 = chord_table_moments(*v.chord_table)
    s = be.strips(v, 4)
    assert len(s.radii) >= be.TABLE_STRIPS and s.shape is None
    for k, want in ((1, r1), (2, r2), (3, r3)):  # the table's own moments, exactly
        assert s.moment_radius(k, v.wing_length) == pytest.approx(want, rel=1e-10)
    assert s.areas.sum() == pytest.approx(v.mean_chord * v.wing_length, rel=1e-12)
    # the hover derivatives depend on the chord through its moments: within the table's
    # departure from the file's r1, r2, r3 of the moment-only model
    k = kin.from_vehicle(v)
    J_table = be.BladeElementModel(v).stability_jacobian(k)
    J_moments = be.BladeElementModel(load_vehicle("fruit_fly")).stability_jacobian(k)
    for i, j in ((0, 0), (1, 1), (2, 2), (3, 3), (4, 4), (5, 5)):
        assert J_table[i, j] == pytest.approx(J_moments[i, j], rel=2e-2)


@pytest.mark.parametrize("radius, chord, words", [
    ([0.0, 0.5, 1.0], [0.0, 1.0], ["3 entries", "2"]),
    ([0.1, 0.5, 1.0], [0.0, 2.0, 0.0], ["increase strictly from 0 to 1"]),
    ([0.0, 0.6, 0.5, 1.0], [0.0, 1.0, 1.0, 0.0], ["increase strictly"]),
    ([0.0, 0.5, 1.0], [0.0, -1.0, 0.0], ["chord[1]", ">= 0"]),
    ([0.0, 1.0], [1.0, 1.0], ["r1 = 0.5", "0.49", "agree within"]),
])
def test_bad_chord_tables(tmp_path, fruit_fly_text, radius, chord, words):
    with pytest.raises(VehicleFileError) as info:
        load_vehicle(_write(tmp_path, _with_table(fruit_fly_text, radius, chord)))
    message = str(info.value)
    assert "wing.chord_table" in message
    for word in words:
        assert word in message, (word, message)


def test_huge_values_are_quoted_short(tmp_path, fruit_fly_text):
    """A 1 MB value gives an error line of a few hundred characters, not a megabyte."""
    path = _write(tmp_path, _sub(fruit_fly_text, r"^source = .*$", f"source = {'1' * 1_000_000}"))
    with pytest.raises(VehicleFileError) as info:
        load_vehicle(path)
    assert len(str(info.value)) < len(str(path)) + 200


def test_names_that_are_allowed(tmp_path, fruit_fly_text):
    for name in ("f", "fruit_fly", "Drosophila-2", "a" * 64):
        assert load_vehicle(_write(tmp_path, _sub(fruit_fly_text, r"^name = .*$", f'name = "{name}"'))).name == name


def test_every_kind_refuses_the_units_of_every_other_kind():
    """Quantity accepts exactly its kind's units: each unit of another kind is refused (unless shared)."""
    from mavctl._schema import UNITS, Quantity, Validator

    v = Validator("f.toml", VehicleFileError)
    for kind, units in UNITS.items():
        for other, other_units in UNITS.items():
            for unit in set(other_units) - set(units):
                with pytest.raises(VehicleFileError, match=f"not allowed for a {kind}"):
                    v.quantity({"value": 1.0, "unit": unit}, Quantity(kind), "k", {})
        for unit, factor in units.items():
            assert v.quantity({"value": 2.0, "unit": unit}, Quantity(kind), "k", {}) == 2.0 * factor


def test_shown_cuts_long_values():
    from mavctl._schema import shown, shown_text

    assert shown("abc") == "'abc'" and shown(1.5) == "1.5"
    long = shown("x" * 10_000)
    assert len(long) <= 80 and "(10002 characters)" in long
    assert shown_text("y" * 81).endswith("(81 characters)")


@pytest.mark.parametrize("text", ["$x^2$", "cost: $5", r"a \$ b", "$\\frac{1}{", "plain"])
def test_plain_text_is_shown_literally_by_matplotlib(text):
    """plain_text(s) renders as s itself: no mathtext, no parse error."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    from mavctl._schema import plain_text

    fig = Figure()
    label = fig.text(0, 0, plain_text(text))
    shown_as, is_math = label._preprocess_math(label.get_text())
    assert is_math is False and shown_as == text
    fig.canvas.draw() if hasattr(fig.canvas, "draw") else None
