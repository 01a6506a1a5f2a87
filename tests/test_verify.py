"""`mavctl verify` and :func:`mavctl.verify.verify`: the default controllers pass the default
step and gust scenarios, the open-loop vehicle fails them; the CLI's JSON, a user's
scenario file and bad input."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from mavctl import __version__
from mavctl.closed_loop import open_loop
from mavctl.scenarios import Scenario
from mavctl.verify import verify

from closed_loop_support import assert_saturation_respected, controllers, default_scenarios  # noqa: F401
from conftest import SPECIES, run_cli

STEPS_AND_GUSTS = ("step_x", "step_y", "step_z", "step_heading", "gust_head_on", "gust_side", "gust_vertical")
MODES_AND_GUSTS = ("mode2_pitch_oscillation", "mode5_roll_oscillation", "gust_head_on", "gust_side", "gust_vertical")
GUST = '[[scenario]]\nname = "g"\nkind = "gust"\nspeed = { value = 0.1, unit = "U" }\nbeats = 100\n'


# -- the default controllers pass, the open loop fails -----------------------------------------

def _cases(specs):
    for species in SPECIES:
        for spec, fidelities in specs:
            for fidelity in fidelities:
                marks = [pytest.mark.slow] if fidelity != "linear" else []
                yield pytest.param(species, spec, fidelity, marks=marks, id=f"{species}-{spec}-{fidelity}")


@pytest.mark.parametrize("species, spec, fidelity", list(_cases((
    ("lqr", ("linear", "averaged", "resolved")), ("pole_placement", ("linear", "averaged")),
    ("mpc", ("linear", "averaged")), ("nmpc", ("linear", "averaged"))))))
def test_default_controllers_pass_steps_and_gusts(controllers, default_scenarios, species, spec, fidelity):
    c = controllers(species, spec)
    result = verify(c, [default_scenarios[n] for n in STEPS_AND_GUSTS], [fidelity], margins=False)
    assert [r.scenario for r in result.runs] == list(STEPS_AND_GUSTS)
    failures = {r.scenario: {f.criterion for f in r.failures} for r in result.runs if not r.passed}
    if (species, fidelity) == ("hawkmoth", "resolved"):
        # averaging fails for the hawkmoth's lateral axis (README, "Averaging validity"): the gain designed
        # on the averaged model overshoots the sideways step by 28% there (the Floquet design: below)
        assert failures == {"step_y": {"overshoot_limit"}}, failures
    else:
        assert result.passed and not failures, failures
    for r in result.runs:
        assert not r.metrics.diverged and r.metrics.settling_beats is not None
        assert_saturation_respected(r.run, c.plant)


@pytest.mark.slow
def test_the_floquet_design_meets_the_hawkmoths_resolved_sideways_step(default_scenarios):
    """Where averaging fails, designing on the once-per-wingbeat Floquet plant keeps the overshoot
    of the sideways step within overshoot_limit at the resolved fidelity."""
    import dataclasses

    from mavctl.controllers import design_for
    from mavctl.controllers.spec import load_spec

    c = design_for("hawkmoth", dataclasses.replace(load_spec("lqr"), design_model="floquet"))
    (r,) = verify(c, [default_scenarios["step_y"]], ["resolved"], margins=False).runs
    assert r.passed, r.failures
    assert r.metrics.overshoot < default_scenarios["step_y"].criteria.overshoot_limit


def test_without_its_reference_filter_pole_placement_overshoots_the_steps(default_scenarios):
    """The pole-placement spec integrates the position error with real poles close to the position
    poles: a raw step overshoots ~30% (fails overshoot_limit); its 20-beat reference filter keeps it
    under 25% with the same closed-loop poles."""
    import dataclasses

    from mavctl.controllers import design_for
    from mavctl.controllers.spec import load_spec

    spec = load_spec("pole_placement")
    assert spec.reference_filter_wingbeats == 20
    filtered = design_for("fruit_fly", spec)
    raw = design_for("fruit_fly", dataclasses.replace(spec, reference_filter_wingbeats=0.0))
    np.testing.assert_array_equal(raw.closed_loop_eigenvalues, filtered.closed_loop_eigenvalues)
    step = default_scenarios["step_x"]
    (r_raw,) = verify(raw, [step], ["linear"], margins=False).runs
    (r_filtered,) = verify(filtered, [step], ["linear"], margins=False).runs
    assert "overshoot_limit" in {f.criterion for f in r_raw.failures}
    assert r_filtered.passed and r_filtered.metrics.overshoot < step.criteria.overshoot_limit < r_raw.metrics.overshoot


@pytest.mark.parametrize("fidelity", ["linear", pytest.param("averaged", marks=pytest.mark.slow)])
@pytest.mark.parametrize("species", SPECIES)
def test_open_loop_fails_mode_and_gust_scenarios(plants, default_scenarios, species, fidelity):
    p = plants(species)
    ol = open_loop(p)
    assert np.all(ol.K == 0)
    assert np.abs(ol.closed_loop_eigenvalues).max() > 1   # unstable modes (2 and 5)
    result = verify(ol, [default_scenarios[n] for n in MODES_AND_GUSTS], [fidelity], margins=False)
    for r in result.runs:
        assert not r.passed, f"{r.scenario} passed open loop"
        u = r.run.u[np.isfinite(r.run.u).all(axis=1)]
        assert len(u) and np.all(u == 0)
    for r in result.runs[:2]:  # an initial 5° along an unstable mode grows
        assert r.metrics.diverged or r.metrics.peak_attitude > math.radians(10)


# -- mavctl verify ------------------------------------------------------------------------------------

def test_verify_cli_json(default_scenarios):
    proc = run_cli("verify", "hawkmoth", "lqr", "--fidelity", "linear", "--no-margins", "--json")
    assert proc.returncode == 0, proc.stderr
    data = json.loads(proc.stdout)
    assert data["passed"] is True and data["margins"] is None
    assert data["schema"] == "mavctl.verify/1" and data["mavctl_version"] == __version__
    assert [r["scenario"] for r in data["runs"]] == list(default_scenarios)
    for r in data["runs"]:
        assert {"scenario", "fidelity", "passed", "metrics"} <= set(r)
        assert r["fidelity"] == "linear" and r["passed"] is True
        assert r["metrics"]["diverged"] is False and r["metrics"]["peak_attitude"] < math.radians(30)


def test_verify_cli_runs_a_users_scenario_file(tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text("""
[[scenario]]
name = "my_gust"
kind = "gust"
speed = { value = 0.05, unit = "U" }
direction = [0, 0, -1]
beats = 200

[[scenario]]
name = "impatient_step"
kind = "position_step"
axis = "y"
distance = { value = 0.5, unit = "R" }
beats = 200
[scenario.criteria]
settle_wingbeats = 1
""")
    proc = run_cli("verify", "hawkmoth", "lqr", "--fidelity", "linear", "--no-margins", "--json",
                   "--scenarios", str(path))
    assert proc.returncode == 1, proc.stderr
    data = json.loads(proc.stdout)
    runs = {r["scenario"]: r for r in data["runs"]}
    assert list(runs) == ["my_gust", "impatient_step"]
    assert runs["my_gust"]["passed"] is True
    assert runs["impatient_step"]["passed"] is False
    (late,) = [f for f in runs["impatient_step"]["failures"] if f["criterion"] == "settle_wingbeats"]
    assert late["limit"] == 1 and late["value"] > 1 and late["unit"] == "wingbeats"
    assert "settle_wingbeats" in late["message"]
    assert data["passed"] is False


@pytest.mark.parametrize("case", ["fidelity", "scenario_file", "missing_file"])
def test_verify_cli_bad_input(tmp_path, case):
    args = ["verify", "hawkmoth", "lqr", "--no-margins", "--json"]
    path = tmp_path / "bad.toml"
    if case == "fidelity":
        args += ["--fidelity", "linear,exact"]
        needle = "exact"
    elif case == "scenario_file":
        path.write_text(GUST.replace('"gust"', '"storm"'))
        args += ["--scenarios", str(path)]
        needle = "storm"
    else:
        args += ["--scenarios", str(path)]
        needle = str(path)
    proc = run_cli(*args)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert needle in lines[0]
    assert proc.stdout == ""


def test_one_hover_baseline_serves_every_run_length(controllers, default_scenarios):
    """The fidelity comparison subtracts one resolved hover as long as the longest scenario; each
    difference equals the one against a hover of the scenario's own length (a prefix, bit for bit)."""
    from mavctl.closed_loop import simulate
    from mavctl.metrics import fidelity_difference

    c = controllers("fruit_fly", "lqr")
    short = dataclasses.replace(default_scenarios["gust_side"], beats=120)
    chosen = [short, default_scenarios["step_x"]]           # 120 and 300 beats
    result = verify(c, chosen, ["averaged", "resolved"], margins=False)
    runs = {(r.scenario, r.fidelity): r.run for r in result.runs}
    for s, comparison in zip(chosen, result.fidelity_comparison):
        own = simulate(c, Scenario(name="hover", beats=s.beats), "resolved")
        assert comparison.difference == fidelity_difference(runs[(s.name, "averaged")], runs[(s.name, "resolved")],
                                                            c.plant, resolved_baseline=own)
