"""Controller synthesis: LQR, pole placement, linear MPC (OSQP), nonlinear MPC (CasADi), LQG (an LQR on the
estimate).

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

import importlib
from typing import TYPE_CHECKING, Any, Callable

from ..errors import SpecFileError
from .spec import ControllerSpec, MPCOptions, NMPCOptions, Weights, bundled_specs, load_spec

if TYPE_CHECKING:
    from ..plant import Plant
    from ..vehicle import Vehicle
    from .base import Controller

__all__ = ["ControlLaw", "Controller", "ControllerSpec", "Design", "LQRDesign", "LQRResult", "MPCController",
           "MPCDesign", "MPCOptions", "NMPCController", "NMPCDesign", "NMPCOptions", "PolePlacementDesign", "Weights",
           "bryson_weights", "bundled_specs", "design", "design_for", "design_lqg", "design_lqr", "design_matrices", "design_mpc",
           "design_nmpc", "design_pole_placement", "linear_design_model", "load_spec", "lqr_gain"]

#: where each name lives: imported on first use, so that loading a spec (a bad spec file's
#: error) does not wait for python-control, CasADi and OSQP
_LAZY: dict[str, str] = {
    **dict.fromkeys(("ControlLaw", "Controller", "Design", "bryson_weights", "design_matrices",
                     "linear_design_model"), ".base"),
    **dict.fromkeys(("LQRDesign", "LQRResult", "design_lqr", "lqr_gain"), ".lqr"),
    **dict.fromkeys(("MPCController", "MPCDesign", "design_mpc"), ".mpc"),
    **dict.fromkeys(("NMPCController", "NMPCDesign", "design_nmpc"), ".nmpc"),
    **dict.fromkeys(("PolePlacementDesign", "design_pole_placement"), ".pole_placement"),
    "design_lqg": ".lqg",
}


def __getattr__(name: str) -> Any:
    if name == "DESIGNERS":
        #: The synthesis routine of each spec ``type``.
        value: Any = {"lqr": __getattr__("design_lqr"), "pole_placement": __getattr__("design_pole_placement"),
                      "mpc": __getattr__("design_mpc"), "nmpc": __getattr__("design_nmpc"),
                             "lqg": __getattr__("design_lqg")}
    elif name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name], __name__), name)
    else:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    globals()[name] = value
    return value


def design(plant: Plant, spec: ControllerSpec | str) -> Controller:
    """Synthesise the controller a spec describes on ``plant``.

    Raises :class:`~mavctl.errors.NotStabilizableError` (naming the modes) before any synthesis
    when the plant's inputs leave an unstable mode uncontrollable."""
    spec = load_spec(spec)
    designers: dict[str, Callable[[Plant, ControllerSpec], Controller]] = __getattr__("DESIGNERS")
    if spec.type not in designers:
        raise SpecFileError(f"{spec.path}: type: {spec.type!r} has no synthesis routine here "
                            f"(available: {', '.join(designers)})")
    plant.require_stabilizable()
    return designers[spec.type](plant, spec)


def design_for(vehicle: Vehicle | str, spec: ControllerSpec | str, plant: Plant | None = None) -> Controller:
    """Build the design plant the spec asks for (``design_model``) and synthesise on it."""
    from ..plant import build_plant

    spec = load_spec(spec)
    if plant is None or plant.method != spec.plant_method:
        plant = build_plant(vehicle, method=spec.plant_method,
                            model=None if plant is None else plant.model, trim=None if plant is None else plant.trim)
    return design(plant, spec)
