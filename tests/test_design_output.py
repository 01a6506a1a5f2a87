"""``mavctl design`` text and JSON: aligned tables, round-off shown as 0, the spec summary, and
MPC/NMPC horizon, bounds and solver (not only the unconstrained K)."""

from __future__ import annotations

import dataclasses
import json
import math
import re

import numpy as np
import pytest

from mavctl import cli
from mavctl.controllers import Controller, design, load_spec
from mavctl.design_text import design_summary, format_design
from mavctl.formatting import ROUNDOFF, aligned_table, fmt_number, roundoff_zero


def text_of(controller) -> str:
    return format_design(controller, {**controller.to_dict(), "spec": design_summary(controller)})


def blocks(text: str) -> dict[str, list[str]]:
    """The output's blocks (separated by blank lines), by their title's first word(s)."""
    out = {}
    for block in text.split("\n\n"):
        lines = block.splitlines()
        out[lines[0]] = lines[1:]
    return out


def block(text: str, title: str) -> list[str]:
    found = [lines for head, lines in blocks(text).items() if head.startswith(title)]
    assert len(found) == 1, f"no single block titled {title!r} in:\n{text}"
    return found[0]


def cells(line: str) -> list[tuple[int, int, str]]:
    """(start, end, text) of each cell: runs of text separated by two or more spaces."""
    return [(m.start(), m.end(), m.group()) for m in re.finditer(r"\S+(?: \S+)*", line)]


def misaligned(lines: list[str]) -> str | None:
    """Why the lines are not a table of aligned columns (None if they are): every line must have
    the same number of cells, and each column the same start (left-aligned) or end (right)."""
    spans = [cells(line) for line in lines]
    if len({len(s) for s in spans}) != 1:
        return f"rows have {sorted({len(s) for s in spans})} cells"
    for k, column in enumerate(zip(*spans)):
        if len({c[0] for c in column}) > 1 and len({c[1] for c in column}) > 1:
            return f"column {k} ({column[0][2]!r}) has neither one start nor one end"
    return None


def cell(lines: list[str], row: str, column: str) -> str:
    """The cell of a table (header first) in the row named ``row`` and the column ``column``."""
    header = [c[2] for c in cells(lines[0])]
    line = next(line for line in lines[1:] if cells(line)[0][2] == row)
    return cells(line)[header.index(column)][2]


@pytest.fixture(scope="module")
def controllers(plants):
    """The bundled specs, each designed on its own design model's plant."""
    return {kind: design(plants("fruit_fly", load_spec(kind).design_model), kind)
            for kind in ("lqr", "pole_placement", "mpc")}


# -- round-off ---------------------------------------------------------------------------

def test_roundoff_zero_keeps_what_is_above_the_threshold():
    a = np.array([[1.0, 1e-15, -1e-13], [2.0, -3.0, 1e-11]])
    z = roundoff_zero(a)
    assert z[0, 1] == 0 and z[0, 2] == 0 and not np.signbit(z[0, 2])    # -1e-13 of 3: round-off, +0
    assert z[1, 2] == 1e-11                                                # 3.3e-12 of the largest: kept
    c = roundoff_zero(np.array([0.95 + 1e-17j, 0.9 - 0.08j]))
    assert c[0].imag == 0 and c[1].imag == -0.08


def test_a_gain_entry_of_1e_15_prints_0_and_one_above_round_off_does_not(plants, controllers):
    plant = plants("fruit_fly")
    K = np.array(controllers["lqr"].K)
    big = np.max(np.abs(K))
    K[0, 3] = 1e-15                     # stroke_amplitude from p
    K[2, 1] = 1e3 * ROUNDOFF * big      # stroke_offset from v: 1e-9 of the largest, not round-off
    mine = Controller.from_gain(plant, K, dt=plant.dt, name="mine")
    table = block(text_of(mine), "Gain K")
    assert cell(table, "p", "stroke_amplitude") == "0"
    assert cell(table, "v", "stroke_offset") == fmt_number(K[2, 1]) != "0"
    assert float(cell(table, "integral_z", "stroke_amplitude")) == pytest.approx(K[0, 14], rel=1e-3)


# -- the spec summary ----------------------------------------------------------------------

def test_every_controller_shows_its_spec(controllers):
    for kind, c in controllers.items():
        text = text_of(c)
        spec = dict(cells(line)[0][2:] + cells(line)[1][2:] for line in block(text, "Spec"))
        assert spec["type"] == kind
        assert spec["design model"].startswith(f"{c.spec.design_model} (") and c.design_model_name == c.spec.design_model
        assert spec["sample time"].startswith(f"1 wingbeat = {fmt_number(c.dt)} s")
        assert spec["integral action"].startswith("yes")


def test_bryson_weights_in_si_are_the_spec_fractions_of_the_scales(controllers):
    c = controllers["lqr"]
    v = c.plant.vehicle
    w = design_summary(c)["weights"]
    assert w["velocity"]["si"] == pytest.approx(0.1 * v.mean_flapping_speed, rel=1e-12)
    spec = c.spec.weights
    assert w["attitude"]["value"] == pytest.approx(math.degrees(spec.attitude))
    assert w["attitude"]["si"] == pytest.approx(spec.attitude, rel=1e-12)
    assert w["position"]["si"] == pytest.approx(spec.position * v.wing_length, rel=1e-12)
    half = 0.5 * (c.plant.limits.upper - c.plant.limits.lower)
    assert list(w["input"]["si"].values()) == pytest.approx(0.5 * half, rel=1e-12)
    table = block(text_of(c), "Bryson weights")
    assert cell(table, "velocity", "SI") == fmt_number(0.1 * v.mean_flapping_speed)


def test_a_gain_from_elsewhere_has_no_spec(plants, controllers):
    plant = plants("fruit_fly")
    mine = Controller.from_gain(plant, controllers["lqr"].K, dt=plant.dt)
    summary = design_summary(mine)
    assert summary["spec"] is None and "weights" not in summary
    assert "none (a gain designed elsewhere)" in text_of(mine)


# -- MPC and NMPC: horizon, bounds, solver ---------------------------------------------------

def test_mpc_output_has_its_horizon_bounds_and_solver(plants):
    spec = load_spec("mpc")
    spec = dataclasses.replace(spec, mpc=dataclasses.replace(spec.mpc, horizon=7, max_iterations=321))
    c = design(plants("fruit_fly"), spec)
    text = text_of(c)
    mpc = block(text, "MPC")
    assert any(re.search(r"horizon\s+7 samples", line) for line in mpc)
    assert any("≤ 30 deg" in line and "soft" in line for line in mpc)
    assert any(f"eps_abs {fmt_number(spec.mpc.tolerance)}" in line and "at most 321 iterations" in line
               for line in mpc)
    inputs = block(text, "Inputs")
    limits = c.plant.limits
    for j, name in enumerate(c.inputs):
        assert cell(inputs, name, "min") == fmt_number(limits.lower[j])
        assert cell(inputs, name, "max") == fmt_number(limits.upper[j])
        assert cell(inputs, name, "rate limit") == fmt_number(limits.rate[j])
    assert "rate limits enforced" in text


def test_nmpc_output_has_its_horizon_and_solver(plants):
    spec = load_spec("nmpc")
    spec = dataclasses.replace(spec, nmpc=dataclasses.replace(spec.nmpc, horizon=6))
    c = design(plants("fruit_fly"), spec)
    lines = block(text_of(c), "NMPC")
    assert any(re.search(r"horizon\s+6 samples", line) for line in lines)
    assert any(f"{spec.nmpc.solver} (QP solver {spec.nmpc.qpsol})" in line for line in lines)
    assert any("real-time iteration" in line for line in lines)


# -- alignment -------------------------------------------------------------------------------

def test_the_alignment_check_fails_a_misaligned_table():
    assert misaligned(["  a    b", "  ccc  dd", "  e  f"]) is not None          # column 1: no common edge
    assert misaligned(["  a  b", "  c"]) is not None                              # a missing cell
    assert misaligned(aligned_table(["x", "long header"], [["1", "2"], ["333", "4.5e-07"]])) is None


def test_every_table_of_the_design_output_is_aligned(controllers):
    for kind, c in controllers.items():
        text = text_of(c)
        for title, lines in blocks(text).items():
            if lines:
                assert misaligned(lines) is None, (kind, title, misaligned(lines))
        gain = block(text, "Gain K")
        assert len({len(line) for line in gain}) == 1, "the gain table's rows differ in width"
        assert len(gain) == 1 + len(c.states)


# -- the command line ----------------------------------------------------------------------

def test_design_json_carries_the_spec_summary(capsys):
    assert cli.main(["design", "fruit_fly", "mpc", "--json", "--no-floquet-check"]) == 0
    data = json.loads(capsys.readouterr().out)
    spec = data["spec"]
    assert spec["type"] == "mpc" and spec["design_model"] == data["design_model"]
    assert spec["mpc"]["horizon"] == 20 == data["horizon"]
    assert spec["mpc"]["max_iterations"] == load_spec("mpc").mpc.max_iterations
    assert set(spec["inputs"]) == set(data["inputs"])
    assert {"velocity", "rate", "attitude", "heading", "position", "position_integral", "input"} <= set(spec["weights"])
