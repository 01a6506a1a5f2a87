"""The ``mavctl analyze`` command, run as a user runs it."""

import json

import pytest

from mavctl import paper
from mavctl.analysis import analyze

from conftest import run_cli


def run(*args, check=False):
    proc = run_cli(*args)
    if check:
        assert proc.returncode == 0, proc.stderr
    return proc


def test_analyze_json_schema():
    data = json.loads(run("analyze", "fruit_fly", "--json", check=True).stdout)
    assert data["plant"] == "fruit_fly"
    keys = {"X_u", "Y_v", "Z_w", "L_p", "L_v", "M_q", "M_u", "N_r"}
    assert set(data["derivatives"]["nondimensional"]) == keys
    assert set(data["derivatives"]["dimensional"]) == keys
    assert data["A_longitudinal"]["states"] == ["u", "w", "q", "theta_b"]
    assert data["A_lateral"]["states"] == ["v", "p", "r", "phi_b"]
    assert len(data["A_longitudinal"]["matrix"]) == 4 and all(len(r) == 4 for r in data["A_lateral"]["matrix"])
    assert data["A_longitudinal"]["matrix"][0][3] == pytest.approx(9.81)  # +g, the corrected typo
    numbers = sorted(m["number"] for m in data["modes"])
    assert numbers == [1, 2, 3, 4, 5, 6]
    for m in data["modes"]:
        assert {"number", "subsystem", "eigenvalue", "eigenvalue_nondimensional", "kind", "stable"} <= set(m)
        ref = paper.TABLE_IV["fruit_fly"][m["number"]]
        assert complex(*m["eigenvalue"]) == pytest.approx(ref, rel=0.03)


def test_analyze_text_has_tables():
    out = run("analyze", "hawkmoth", check=True).stdout
    assert "Stability derivatives" in out and "Modes" in out
    assert "oscillation" in out and "X_u" in out and "N_r" in out


def test_bad_vehicle_file_is_one_line_exit_2(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\n')
    proc = run("analyze", str(bad))
    assert proc.returncode == 2
    assert proc.stdout == ""
    assert len(proc.stderr.strip().splitlines()) == 1
    assert "Traceback" not in proc.stderr and str(bad) in proc.stderr


@pytest.mark.parametrize("args", [("analyze",), ("analyze", "fruit_fly", "--method", "cfd"),
                                  ("analyze", "no_such_vehicle"), ("frobnicate",), ()])
def test_bad_arguments_are_one_line_exit_2(args):
    proc = run(*args)
    assert proc.returncode == 2
    assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert "Traceback" not in proc.stderr


def test_help_describes_every_option():
    top = run("--help", check=True).stdout
    assert "analyze" in top
    sub = run("analyze", "--help", check=True).stdout
    for option in ("--method", "--json", "PLANT"):
        assert option in sub


def test_blade_element_extras_are_typed_and_keep_their_json():
    """The blade-element results are named fields; to_dict() keeps the JSON keys the CLI prints."""
    result = analyze("fruit_fly", method="blade-element")
    ex = result.blade_element
    assert result.trim is None and result.base_translation_estimate is None
    assert ex.base_translation is not None and not ex.neglect_base_translation
    assert ex.couplings[ex.largest_coupling] == max(ex.couplings.values(), key=abs)
    name, worst = ex.largest_closed_form_difference
    assert worst.relative_difference == pytest.approx(worst.blade_element / worst.closed_form - 1.0, rel=1e-12)
    data = result.to_dict()
    for key in ("jacobian", "lift_over_weight", "mean_wrench", "neglect_base_translation", "resolution",
                "closed_form_comparison", "couplings", "base_translation"):
        assert key in data, key
    assert data["jacobian"]["dimensional"] == result.jacobian.tolist()
    assert data["closed_form_comparison"][name]["relative_difference"] == worst.relative_difference
    assert data["couplings"]["largest"] == {"name": ex.largest_coupling, "value": ex.couplings[ex.largest_coupling]}
