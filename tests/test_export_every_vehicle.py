"""Every bundled vehicle × the solver-based bundled controllers (MPC, NMPC), exported through the
public path (`mavctl.export.export_controller`, `mavctl.sil.load`): the package builds with its own
Makefile flags (mavctl's files `-std=c99 -Wall -Wextra -Werror`), and in a default gust at the
linear and averaged fidelities the C inputs equal the Python ones within the package's
`input_tolerance` (MPC: 10 eps_abs of the half range; NMPC against its own qrqp: 1e-9, against
another QP solver 1e-6; tests/test_export_mpc.py and tests/test_export_nmpc.py say why).  LQR
and pole placement are covered for every vehicle in tests/test_export.py and tests/test_sil.py."""

from __future__ import annotations

import shutil

import pytest

from mavctl.controllers import design_for
from mavctl.export import export_controller
from mavctl.scenarios import load_scenarios
from mavctl.sil import compare, load, tolerance

pytestmark = [pytest.mark.slow, pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc not installed")]

GUST = [s for s in load_scenarios() if s.name == "gust_side"]


@pytest.mark.parametrize("spec", ["mpc", "nmpc"])
@pytest.mark.parametrize("species", ["bumblebee", "stalk_eyed_fly"])
def test_exported_solver_laws_build_and_match_python(species, spec, tmp_path):
    controller = design_for(species, spec)
    export_controller(controller, tmp_path / "pkg")
    c_law = load(tmp_path / "pkg", controller)
    assert (tolerance(c_law) > 0).all()
    for d in compare(controller, c_law, GUST, ("linear", "averaged")):
        assert d.agrees, (d.scenario, d.fidelity, d.largest_input_difference)
