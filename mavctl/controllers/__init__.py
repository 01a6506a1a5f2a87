"""Controller synthesis: LQR, pole placement, linear MPC (OSQP), nonlinear MPC (CasADi).

Every method takes a :class:`~mavctl.plant.Plant` and a validated
:class:`~mavctl.controllers.spec.ControllerSpec` and returns a
:class:`~mavctl.controllers.base.Controller` (a frozen design plus its runtime state) — one
interface for the closed-loop simulator, :class:`~mavctl.controllers.base.ControlLaw`:
``step(x, reference) -> u``, ``reset()``, ``inputs``, ``dt``.

>>> from mavctl.controllers import design_for
>>> controller = design_for("fruit_fly", "lqr")        # doctest: +SKIP
>>> u = controller.step(x)                              # doctest: +SKIP
"""

from __future__ import annotations

from typing import Callable

from ..errors import SpecFileError
from ..plant import Plant, build_plant
from ..vehicle import Vehicle
from .base import ControlLaw, Controller, Design, bryson_weights, design_matrices, linear_design_model
from .lqr import LQRDesign, LQRResult, design_lqr, lqr_gain
from .mpc import MPCController, MPCDesign, design_mpc
from .nmpc import NMPCController, NMPCDesign, design_nmpc
from .pole_placement import PolePlacementDesign, design_pole_placement
from .spec import ControllerSpec, MPCOptions, NMPCOptions, Weights, bundled_specs, load_spec

__all__ = ["ControlLaw", "Controller", "ControllerSpec", "Design", "LQRDesign", "LQRResult", "MPCController",
           "MPCDesign", "MPCOptions", "NMPCController", "NMPCDesign", "NMPCOptions", "PolePlacementDesign", "Weights",
           "bryson_weights", "bundled_specs", "design", "design_for", "design_lqr", "design_matrices", "design_mpc",
           "design_nmpc", "design_pole_placement", "linear_design_model", "load_spec", "lqr_gain"]

#: The synthesis routine of each spec ``type``.
DESIGNERS: dict[str, Callable[[Plant, ControllerSpec], Controller]] = {
    "lqr": design_lqr, "pole_placement": design_pole_placement, "mpc": design_mpc, "nmpc": design_nmpc}


def design(plant: Plant, spec: ControllerSpec | str) -> Controller:
    """Synthesise the controller a spec describes on ``plant``.

    Raises :class:`~mavctl.errors.NotStabilizableError` (naming the modes) before any synthesis
    when the plant's inputs leave an unstable mode uncontrollable."""
    spec = load_spec(spec)
    if spec.type not in DESIGNERS:
        raise SpecFileError(f"{spec.path}: type: {spec.type!r} has no synthesis routine here "
                            f"(available: {', '.join(DESIGNERS)})")
    plant.require_stabilizable()
    return DESIGNERS[spec.type](plant, spec)


def design_for(vehicle: Vehicle | str, spec: ControllerSpec | str, plant: Plant | None = None) -> Controller:
    """Build the design plant the spec asks for (``design_model``) and synthesise on it."""
    spec = load_spec(spec)
    if plant is None or plant.method != spec.plant_method:
        plant = build_plant(vehicle, method=spec.plant_method,
                            model=None if plant is None else plant.model, trim=None if plant is None else plant.trim)
    return design(plant, spec)
