"""``mavctl analyze --floquet``, ``mavctl trim --periodic`` and the Floquet warnings of
``analyze``, ``plant`` and ``design``, run as a user runs them."""

import json

import pytest

from mavctl.controllers import load_spec

from conftest import run_cli


def run(*args):
    proc = run_cli(*args)
    assert proc.returncode == 0, proc.stderr
    return proc


def warnings_of(proc) -> list[str]:
    return [line for line in proc.stderr.splitlines() if line.startswith("mavctl: warning: ")]


def test_analyze_floquet_json_has_the_issue_keys_and_warns_on_stderr():
    proc = run("analyze", "hawkmoth", "--floquet", "--json")
    data = json.loads(proc.stdout)  # stdout is clean JSON
    assert data["plant"] == "hawkmoth" and len(data["modes"]) == 6
    assert {"variable", "value", "residual", "peak_to_peak"} <= set(data["periodic_trim"])
    assert data["periodic_trim"]["residual"] <= 1e-9
    assert data["averaging_valid"] is False
    for m in data["floquet"]:
        assert {"multiplier", "exponent", "exponent_nondimensional", "averaged_eigenvalue", "relative_difference",
                "stable", "agrees"} <= set(m)
    mode5 = next(m for m in data["floquet"] if m["number"] == 5)
    assert mode5["agrees"] is False and mode5["stable"] is True and mode5["averaged_stable"] is False
    # one stderr line per failing mode: the mode, both answers, the fidelity to trust
    lines = warnings_of(proc)
    assert len(lines) == len(data["warnings"]) >= 1
    assert "mode 5 (lateral oscillation)" in lines[0] and "(unstable)" in lines[0] and "(stable)" in lines[0]
    assert "trust the resolved fidelity" in lines[0]


def test_analyze_floquet_text_table():
    out = run("analyze", "stalk_eyed_fly", "--floquet").stdout
    assert "Floquet analysis of the periodic hover" in out
    for head in ("averaged λ/n", "Floquet λ/n", "|λ|/n", "rel. diff", "stable", "agrees"):
        assert head in out
    assert "averaging valid (every mode agrees on stability and within 10%): yes" in out


def test_analyze_without_floquet_does_not_compute_it():
    proc = run("analyze", "hawkmoth", "--json")
    assert "floquet" not in json.loads(proc.stdout) and not warnings_of(proc)


def test_trim_periodic_prints_the_periodic_trim():
    out = run("trim", "fruit_fly", "--periodic").stdout
    assert "periodic hover trim" in out and "Δ from the averaged trim" in out
    assert "stroke_amplitude" in out and "scaled residual" in out and "peak-to-peak" in out
    for s in ("u", "w", "q", "theta_b"):
        assert f"    {s} " in out
    data = json.loads(run("trim", "fruit_fly", "--periodic", "--json").stdout)
    assert data["plant"] == "fruit_fly" and data["residual"] <= 1e-9 and data["delta"] != 0


def test_trim_periodic_refuses_a_variable_override():
    proc = run_cli("trim", "fruit_fly", "--periodic", "--variable", "flap_frequency")
    assert proc.returncode == 2 and "--periodic" in proc.stderr and "Traceback" not in proc.stderr


@pytest.mark.parametrize("argv, warned", [(("plant", "hawkmoth", "--json"), True),
                                          (("plant", "hawkmoth", "--json", "--no-floquet-check"), False),
                                          (("plant", "bumblebee", "--json"), False)])
def test_plant_warns_where_averaging_fails(argv, warned):
    proc = run(*argv)
    json.loads(proc.stdout)
    assert bool(warnings_of(proc)) is warned
    if warned:
        assert any("mode 5" in line for line in warnings_of(proc))


def test_design_warns_where_averaging_fails():
    proc = run("design", "hawkmoth", "lqr", "--json")
    assert json.loads(proc.stdout)["design_model"] == load_spec("lqr").design_model != "floquet"
    assert any("hawkmoth: mode 5" in line for line in warnings_of(proc))
