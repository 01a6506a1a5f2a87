"""Perturbation tables: the draws follow the stated (truncated) distributions, are reproducible
sample by sample, and a malformed table gets one error naming the key and what is allowed."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.stats

from mavctl._schema import shown_text
from mavctl.errors import SpecFileError, VehicleFileError
from mavctl.perturbation import QUANTITIES, draw, load_perturbation, parse_perturbation, perturbed_vehicle
from mavctl.trim import trim
from mavctl.vehicle import load_vehicle

from conftest import SPECIES


def table(**quantities):
    return parse_perturbation({"schema": 1, "quantity": quantities})


@pytest.fixture(scope="module")
def fly():
    return load_vehicle("fruit_fly")


def values(t, vehicle, name, n=4000, seed=3):
    return np.array([dict(draw(t, vehicle, seed, i))[name] for i in range(n)])


@pytest.mark.parametrize("species", SPECIES)
def test_the_default_table_fits_every_bundled_vehicle(species):
    t = load_perturbation()
    t.check(load_vehicle(species))
    assert {"mass", "Ixx", "Iyy", "Izz", "wing_length", "flap_frequency"} <= set(t.names)
    assert set(t.names) <= set(QUANTITIES)


def test_draws_are_reproducible_per_sample_and_differ_between_samples_and_seeds(fly):
    t = load_perturbation()
    assert draw(t, fly, 7, 3) == draw(t, fly, 7, 3)
    assert draw(t, fly, 7, 3) != draw(t, fly, 7, 4)
    assert draw(t, fly, 7, 3) != draw(t, fly, 8, 3)
    # sample i does not depend on how many samples there are, nor on who draws the others
    assert [draw(t, fly, 7, i) for i in range(5)][2] == draw(t, fly, 7, 2)


def test_a_truncated_normal_has_the_truncated_normal_moments(fly):
    t = table(mass={"distribution": "normal", "std": 0.05, "truncate": 2.0})
    x = values(t, fly, "mass") / fly.mass - 1
    ref = scipy.stats.truncnorm(-2, 2, scale=0.05)
    assert np.all(np.abs(x) <= 2 * 0.05 * (1 + 1e-12))
    assert abs(x.mean()) < 4 * ref.std() / math.sqrt(len(x))
    assert x.std() == pytest.approx(ref.std(), rel=0.05)
    # the truncation is felt: a plain normal's std is 14% larger
    assert x.std() < 0.95 * 0.05
    assert scipy.stats.kstest(x, ref.cdf).pvalue > 1e-3


def test_uniform_and_lognormal_draws(fly):
    u = values(table(air_density={"distribution": "uniform", "half_range": 0.1}), fly, "air_density")
    r = u / fly.air_density - 1
    assert r.min() >= -0.1 and r.max() <= 0.1
    assert scipy.stats.kstest(r, scipy.stats.uniform(-0.1, 0.2).cdf).pvalue > 1e-3
    g = values(table(Iyy={"distribution": "lognormal", "std": 0.3}), fly, "Iyy")
    z = np.log(g / fly.Iyy)
    assert np.all(g > 0) and np.abs(z).max() <= 0.9 * (1 + 1e-12)
    assert scipy.stats.kstest(z, scipy.stats.truncnorm(-3, 3, scale=0.3).cdf).pvalue > 1e-3


def test_bounds_cut_the_distribution_and_negative_values_keep_their_sign(fly):
    lo = 1.02 * fly.mass * 1e3   # in g
    t = table(mass={"distribution": "normal", "std": 0.05, "min": {"value": lo, "unit": "g"}},
              Ixz={"distribution": "lognormal", "std": 0.2,
                   "max": {"value": fly.Ixz * 1.1, "unit": "kg*m^2"}})   # Ixz < 0: max 1.1 Ixz cuts the weak side
    t.check(fly)
    m = values(t, fly, "mass", n=500)
    assert m.min() >= lo * 1e-3 * (1 - 1e-12) and m.max() <= fly.mass * 1.15 * (1 + 1e-12)
    ixz = values(t, fly, "Ixz", n=500)
    assert np.all(ixz <= fly.Ixz * 1.1 * (1 - 1e-12) + 0) and np.all(ixz < 0)


def test_zero_spread_draws_the_nominal_value_exactly(fly):
    t = table(mass={"distribution": "normal", "std": 0.0}, wing_length={"distribution": "uniform", "half_range": 0.0},
              Iyy={"distribution": "lognormal", "std": 0.0})
    for i in range(5):
        d = dict(draw(t, fly, 0, i))
        assert (d["mass"], d["wing_length"], d["Iyy"]) == (fly.mass, fly.wing_length, fly.Iyy)
    assert perturbed_vehicle(fly, draw(t, fly, 0, 0)) == fly


def test_a_heavier_vehicle_trims_at_a_larger_stroke_amplitude(fly):
    heavy = perturbed_vehicle(fly, (("mass", 1.1 * fly.mass),))
    assert heavy.mass == 1.1 * fly.mass
    assert trim(heavy).value > trim(fly).value * 1.02   # lift ∝ Φ² roughly: +4.9% for +10% mass


def test_a_combination_that_is_no_vehicle_is_refused_with_the_key(fly):
    with pytest.raises(VehicleFileError, match="r1 < r2 < r3"):
        perturbed_vehicle(fly, (("r2", fly.r3 * 1.01),))


def _write(tmp_path, text):
    p = tmp_path / "perturbation.toml"
    p.write_text("schema = 1\n" + text)
    return p


BAD_TABLES = [
    ("[quantity.masss]\ndistribution = 'normal'\nstd = 0.1\n",
     r"quantity\.masss: unknown quantity \(allowed: mass, body_length, .*Ixx"),
    ("[quantity.mass]\ndistribution = 'normal'\nstd = -0.1\n", r"quantity\.mass\.std: -0\.1 must be >= 0"),
    ("[quantity.mass]\ndistribution = 'gaussian'\nstd = 0.1\n",
     r"quantity\.mass\.distribution: 'gaussian' is not allowed \(allowed: normal, uniform, lognormal\)"),
    ("[quantity.mass]\ndistribution = 'normal'\n", r"quantity\.mass\.std: missing: a normal distribution needs std"),
    ("[quantity.mass]\ndistribution = 'uniform'\nstd = 0.1\n", r"a uniform distribution takes half_range, not std"),
    ("[quantity.mass]\ndistribution = 'uniform'\nhalf_range = 0.1\ntruncate = 2\n",
     r"quantity\.mass\.truncate: a uniform distribution is bounded by its half_range"),
    ("[quantity.mass]\ndistribution = 'normal'\nstd = 0.1\ntruncate = 0\n",
     r"quantity\.mass\.truncate: 0 must be in \(0, 8\]"),
    ("[quantity.mass]\ndistribution = 'normal'\nstd = 1.5\n", r"quantity\.mass\.std: 1\.5 must be < 1"),
    ("[quantity.mass]\ndistribution = 'normal'\nstd = 0.1\nmin = { value = 2, unit = 'mg' }\n"
     "max = { value = 1, unit = 'mg' }\n", r"quantity\.mass\.min: must be below max"),
    ("[quantity.mass]\ndistribution = 'normal'\nstd = 0.1\nmin = { value = 2, unit = 'parsec' }\n",
     r"quantity\.mass\.min: unit 'parsec' is not allowed for a mass"),
    ("[quantity.mass]\ndistribution = 'normal'\nstd = 0.1\nspread = 3\n",
     r"quantity\.mass\.spread: unknown key in quantity\.mass \(allowed: distribution, std, half_range"),
    ("colour = 'red'\n[quantity.mass]\ndistribution = 'normal'\nstd = 0.1\n", r"colour: unknown key in top level"),
    ("", r"quantity: expected \[quantity\.<name>\] tables"),
    ("[quantity.mass\n", r"not valid TOML"),
]


@pytest.mark.parametrize("text, message", BAD_TABLES)
def test_a_malformed_table_is_one_error_naming_the_key(tmp_path, text, message):
    path = _write(tmp_path, text)
    with pytest.raises(SpecFileError, match=message) as info:
        load_perturbation(path)
    message = str(info.value)   # the file named (a TOML parse error cuts a long path) on one line
    assert message.startswith((str(path), shown_text(str(path)))) and "\n" not in message


BAD_FOR_THE_VEHICLE = [
    # bounds that exclude every draw: the normal reaches at most 1.3× (3 std), the bound asks ≥ 2×
    ({"mass": {"distribution": "normal", "std": 0.1, "min": {"value": 2 * 9.6e-4, "unit": "g"}}},
     r"quantity\.mass: min/max exclude every draw: fruit_fly's mass is 0\.00096 g, the draws span \[0\.000672 g, "
     r"0\.001248 g\]"),
    ({"mass": {"distribution": "normal", "std": 0.0, "max": {"value": 9e-4, "unit": "g"}}},
     r"quantity\.mass: min/max exclude the only value, 0\.00096 g"),
    ({"stroke_amplitude": {"distribution": "normal", "std": 0.05}},
     r"quantity\.stroke_amplitude: the hover trim re-solves stroke_amplitude of fruit_fly"),
    ({"stroke_offset": {"distribution": "normal", "std": 0.05}}, r"the hover trim re-solves stroke_offset"),
    # 3 std of 40% reaches a negative mass
    ({"mass": {"distribution": "normal", "std": 0.4}},
     r"quantity\.mass: draws reach -0\.000192 g, which a vehicle file may not hold \(body\.mass must be > 0\)"),
    # e^(3·2) = 403× the fruit fly's 218 Hz
    ({"flap_frequency": {"distribution": "lognormal", "std": 2.0}},
     r"quantity\.flap_frequency: draws reach 879[0-9.]+ Hz, which a vehicle file may not hold "
     r"\(kinematics\.flap_frequency must be <= 1000 Hz"),
]


@pytest.mark.parametrize("quantities, message", BAD_FOR_THE_VEHICLE)
def test_a_table_that_cannot_perturb_the_vehicle_is_refused_before_any_compute(fly, quantities, message):
    with pytest.raises(SpecFileError, match=message) as info:
        table(**quantities).check(fly)
    assert "\n" not in str(info.value)
