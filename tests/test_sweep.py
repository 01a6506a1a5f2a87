"""Sweep files, the sweep runner and its outputs."""

import csv
import math

import numpy as np
import pytest

from mavctl import sweep as sweep_mod
from mavctl.errors import ArgumentError, SpecFileError
from mavctl.sweep import run_sweep
from mavctl.sweep_report import pareto_front, write_outputs
from mavctl.sweep_spec import load_sweep, parse_sweep, sample

from conftest import ROOT, run_cli

EXAMPLE = ROOT / "sweeps" / "fruit_fly_hinge_amplitude.toml"


def _spec(parameters, rules=(), **top):
    data = {"schema": 1, "name": "t", "vehicle": "fruit_fly", **top, "parameter": list(parameters)}
    if rules:
        data["rule"] = list(rules)
    return data


L1 = {"name": "wing_base_height", "min": {"value": 0.1, "unit": "body_length"},
      "max": {"value": 0.3, "unit": "body_length"}, "points": 3}
PHI = {"name": "kinematics.stroke_amplitude", "min": {"value": 120, "unit": "deg"},
       "max": {"value": 160, "unit": "deg"}, "points": 4}
TRIM_N = {"kind": "trim", "variable": "flap_frequency"}


@pytest.mark.parametrize("data, message", [
    (_spec([{**L1, "name": "wing_span"}]), "parameter[0].name: 'wing_span' is not allowed"),
    (_spec([{**L1, "max": {"value": 0.1, "unit": "body_length"}}]), "empty range"),
    (_spec([{**L1, "min": {"value": 3, "unit": "kg"}}]), "parameter[0].min: unit 'kg' is not allowed"),
    (_spec([L1, PHI]), "cannot be satisfied: the trim variable 'stroke_amplitude' is swept"),
    (_spec([L1], [{"kind": "hold_product", "parameters": ["stroke_amplitude", "flap_frequency"],
                   "adjust": "flap_frequency"}]), "cannot be satisfied: trimming stroke_amplitude"),
    (_spec([PHI], [{"kind": "hold_product", "parameters": ["stroke_amplitude", "flap_frequency"],
                    "adjust": "stroke_amplitude"}, {"kind": "trim", "variable": "none"}]),
     "cannot be satisfied: 'stroke_amplitude' is swept"),
    (_spec([{**PHI, "min": {"value": 10, "unit": "deg"}}], [{"kind": "hold_product", "parameters": [
        "stroke_amplitude", "flap_frequency"], "adjust": "flap_frequency"}, {"kind": "trim", "variable": "none"}]),
     "cannot be satisfied: at the corner (stroke_amplitude = 0.174533) flap_frequency would be 3052"),
    (_spec([{**L1, "min": {"value": -1.5, "unit": "body_length"}}]), "not a valid vehicle"),
    (_spec([L1, L1]), "varied twice"),
    (_spec([{k: v for k, v in L1.items() if k != "points"}]), "a grid needs points"),
    (_spec([{k: v for k, v in L1.items() if k != "points"}], sampling="sobol", samples=100), "not a power of 2"),
    (_spec([L1], sampling="latin_hypercube"), "parameter[0].points: applies to grid sampling only"),
    (_spec([L1], plot={"x": "mass"}), "plot.x"),
    (_spec([L1], vehicle="no_such_vehicle"), "vehicle"),
    (_spec([]), "at least one [[parameter]]"),
    ({**_spec([L1]), "extra": 1}, "extra: unknown key"),
])
def test_bad_sweep_files_get_one_clear_error(data, message):
    with pytest.raises(SpecFileError) as info:
        parse_sweep(data, "s.toml")
    text = str(info.value)
    assert message in text and "\n" not in text and text.startswith("s.toml: ")


def test_bad_sweep_file_exits_2_with_one_line(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text('schema = 1\nname = "b"\nvehicle = "fruit_fly"\n[[parameter]]\nname = "mass"\n'
                    'min = { value = 2, unit = "mg" }\nmax = { value = 1, unit = "mg" }\npoints = 3\n')
    r = run_cli("sweep", str(path), "-o", str(tmp_path))
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr.count("\n") == 1 and "empty range" in r.stderr
    assert list(tmp_path.iterdir()) == [path]


def test_sampling_covers_the_ranges():
    grid = parse_sweep(_spec([L1, {**PHI, "name": "mass", "min": {"value": 0.8, "unit": "mg"},
                                   "max": {"value": 1.2, "unit": "mg"}, "scale": "log"}], [TRIM_N]))
    values, d = sample(grid)
    assert len(d) == grid.size == 12
    assert sorted(set(values["wing_base_height"])) == pytest.approx([0.1, 0.2, 0.3])
    assert np.allclose(d.wing_base_height, values["wing_base_height"] * d.body_length)
    assert sorted(set(values["mass"])) == pytest.approx(np.geomspace(0.8e-6, 1.2e-6, 4))
    no_points = {k: v for k, v in L1.items() if k != "points"}
    for sampling in ("latin_hypercube", "sobol"):
        s = parse_sweep(_spec([no_points], [TRIM_N], sampling=sampling, samples=64, seed=3))
        values, _ = sample(s)
        v = values["wing_base_height"]
        assert len(v) == 64 and 0.1 <= v.min() and v.max() <= 0.3
        # stratified: each of the 64 equal bins holds one sample (both LHS and a base-2 Sobol set)
        assert np.array_equal(np.sort(np.floor((v - 0.1) / 0.2 * 64).astype(int)), np.arange(64))
        assert np.array_equal(sample(s)[0]["wing_base_height"], v)  # seeded


def test_hold_product_rule_holds_phi_times_n():
    s = parse_sweep(_spec([PHI], [{"kind": "hold_product", "parameters": ["stroke_amplitude", "flap_frequency"],
                                   "adjust": "flap_frequency"}, {"kind": "trim", "variable": "none"}]))
    _, d = sample(s)
    base = s.vehicle.stroke_amplitude * s.vehicle.flap_frequency
    assert np.allclose(d.stroke_amplitude * d.flap_frequency, base, rtol=1e-14)
    r = run_sweep(s)
    # the lift goes as (Φ·n)², so holding Φ·n holds lift/weight
    assert np.allclose(r.columns["lift_over_weight"], r.columns["lift_over_weight"][0], rtol=1e-12)


def test_untrimmable_designs_are_reported_not_fatal(tmp_path):
    mass = {"name": "mass", "min": {"value": 0.5, "unit": "mg"}, "max": {"value": 2.9, "unit": "mg"}, "points": 6}
    s = parse_sweep(_spec([mass]))
    r = run_sweep(s)
    bad = ~r.trimmed
    assert bad.any() and not bad.all()
    assert all("above the limit" in p for p, b in zip(r.trim_problem, bad) if b)
    assert np.isnan(r.columns["growth_rate"][bad]).all() and np.isfinite(r.columns["growth_rate"][~bad]).all()
    assert (r.columns["mass"][bad] > r.columns["mass"][~bad].max()).all()  # heavy ones need Φ > 180°
    csv_path = write_outputs(r, tmp_path)[0]
    rows = list(csv.DictReader(open(csv_path)))
    assert len(rows) == r.size and rows[-1]["trim_problem"] == r.trim_problem[-1] != ""
    assert float(rows[0]["growth_rate"]) == r.columns["growth_rate"][0]


def test_results_do_not_depend_on_the_workers(monkeypatch):
    monkeypatch.setattr(sweep_mod, "CHUNK", 5)
    s = parse_sweep(_spec([L1, {**PHI, "points": 4}], [TRIM_N]))
    serial, pooled = run_sweep(s, workers=1), run_sweep(s, workers=2)
    for k, v in serial.columns.items():
        assert np.array_equal(v, pooled.columns[k], equal_nan=v.dtype.kind == "f"), k


@pytest.mark.slow
def test_blade_element_method_trims_the_same_strip_model():
    s = parse_sweep(_spec([{**L1, "points": 2}], [TRIM_N]))
    a, b = run_sweep(s), run_sweep(s, method="blade-element")
    assert np.allclose(a.columns["trim_value"], b.columns["trim_value"], rtol=1e-12)
    # the strip model's A differs from the closed forms by a few per cent (base translation)
    assert np.allclose(a.columns["mode2_re"], b.columns["mode2_re"], rtol=0.15)
    assert (np.sign(a.columns["mode2_re"]) == np.sign(b.columns["mode2_re"])).all()


def test_pareto_front():
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=200), rng.normal(size=200)
    front = pareto_front(a, b)
    dominated = lambda i: np.any((a <= a[i]) & (b <= b[i]) & ((a < a[i]) | (b < b[i])))  # noqa: E731
    assert not any(dominated(i) for i in front)
    assert all(dominated(i) for i in set(range(200)) - set(front))


@pytest.mark.slow
def test_example_sweep_runs_from_the_readme(tmp_path):
    from pypdf import PdfReader

    readme = (ROOT / "README.md").read_text()
    assert "mavctl sweep sweeps/fruit_fly_hinge_amplitude.toml" in readme
    r = run_cli("sweep", str(EXAMPLE), "-o", str(tmp_path / "out"), "--json")
    assert r.returncode == 0, r.stderr
    out = tmp_path / "out"
    assert sorted(p.name for p in out.iterdir() if p.suffix != ".parquet") == [
        "fruit_fly_hinge_amplitude.csv", "fruit_fly_hinge_amplitude.pdf"]
    assert len(PdfReader(out / "fruit_fly_hinge_amplitude.pdf").pages) == 5
    rows = list(csv.DictReader(open(out / "fruit_fly_hinge_amplitude.csv")))
    spec = load_sweep(EXAMPLE)
    assert len(rows) == spec.size
    # mode 2 turns stable where the wing base passes below the centre of mass (l̂1 < 0): the
    # boundary the PDF draws lies inside the range; with l̂1 > 0 the fruit fly's mode 2 is unstable
    l1 = np.array([float(x["wing_base_height_per_body_length"]) for x in rows])
    re2 = np.array([float(x["mode2_re"]) if x["mode2_re"] else math.nan for x in rows])
    assert (re2[l1 > 0.01] > 0).all() and (re2[l1 < -0.01] < 0).all()


def test_bad_runs_are_refused_before_any_compute():
    s = parse_sweep(_spec([L1], [{"kind": "trim", "variable": "none"}]))
    with pytest.raises(ArgumentError, match="blade-element method needs a trim"):
        run_sweep(s, method="blade-element")
    with pytest.raises(ArgumentError, match="method 'exact' is not known"):
        run_sweep(s, method="exact")
    with pytest.raises(ArgumentError, match="workers"):
        run_sweep(s, workers=0)


@pytest.mark.slow
def test_envelope_column_is_the_envelope_of_each_design():
    from mavctl.controllers import design_for
    from mavctl.envelope import envelope

    s = parse_sweep(_spec([{**L1, "points": 2}], [TRIM_N], outputs={"envelope": True}))
    r = run_sweep(s)
    _, d = sample(s)
    for i in range(2):
        v = d.vehicle(i).with_kinematics(trim_variable="flap_frequency")
        env = envelope(design_for(v, "lqr"), ["gust"], ["linear"])
        assert r.columns["envelope_gust_U"][i] == min(p.speed_U for p in env.points) > 0


def _legend_and_labels(result):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from mavctl.sweep_report import _map, _plane

    fig, ax = plt.subplots()
    _map(ax, fig, result, _plane(result), result.columns["growth_rate_per_n"], "t", "viridis")
    legend = [t.get_text() for t in ax.get_legend().get_texts()] if ax.get_legend() else []
    labels = [t.get_text() for t in ax.texts]
    plt.close(fig)
    return legend, labels


def test_maps_draw_the_mode_2_boundary_only_where_it_is_and_mark_the_species():
    """Boundary criterion: drawn where Re λ₂ changes sign in the range (l̂1 through 0), not otherwise."""
    crossing = {**L1, "min": {"value": -0.2, "unit": "body_length"}, "points": 5}
    legend, labels = _legend_and_labels(run_sweep(parse_sweep(_spec([crossing, PHI], [TRIM_N]))))
    assert any("mode 2 turns stable" in t for t in legend)
    assert "Fruit fly" in labels and "Stalk-eyed fly" in labels  # l̂1 0.2 and 0.25 at Φ = 140°
    legend, labels = _legend_and_labels(run_sweep(parse_sweep(_spec([L1, PHI], [TRIM_N]))))
    assert not any("mode 2" in t for t in legend)


def test_parquet_table_when_pyarrow_is_installed(tmp_path):
    pq = pytest.importorskip("pyarrow.parquet")
    from mavctl.sweep_report import write_parquet

    r = run_sweep(parse_sweep(_spec([L1], [TRIM_N])))
    table = pq.read_table(write_parquet(r, tmp_path / "t.parquet"))
    assert table.num_rows == r.size and np.array_equal(table["growth_rate"].to_numpy(), r.columns["growth_rate"])
