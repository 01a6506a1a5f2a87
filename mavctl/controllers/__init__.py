"""Controller synthesis: LQR, pole placement, linear MPC (OSQP), nonlinear MPC (CasADi).

Every method takes a :class:`~mavctl.plant.Plant` and a validated
:class:`~mavctl.controllers.spec.ControllerSpec` and returns a
:class:`~mavctl.controllers.base.Controller` — one interface for the closed-loop
simulator: ``step(x, reference) -> u``, ``reset()``.

>>> from mavctl.controllers import design_for
>>> controller = design_for("fruit_fly", "lqr")        # doctest: +SKIP
>>> u = controller.step(x)                              # doctest: +SKIP
"""

from __future__ import annotations

from typing import Callable

from ..plant import Plant, build_plant
from ..vehicle import Vehicle
from .base import Controller, bryson_weights, design_matrices
from .lqr import LQRResult, design_lqr, lqr_gain
from .pole_placement import design_pole_placement
from .spec import ControllerSpec, bundled_specs, load_spec

__all__ = ["Controller", "ControllerSpec", "LQRResult", "bryson_weights", "bundled_specs", "design",
           "design_for", "design_lqr", "design_matrices", "design_pole_placement", "load_spec", "lqr_gain"]


def _designers() -> dict[str, Callable[[Plant, ControllerSpec], Controller]]:
    out: dict[str, Callable[[Plant, ControllerSpec], Controller]] = {
        "lqr": design_lqr, "pole_placement": design_pole_placement}
    try:
        from .mpc import design_mpc
        out["mpc"] = design_mpc
    except ImportError:  # pragma: no cover - module added by the MPC work
        pass
    try:
        from .nmpc import design_nmpc
        out["nmpc"] = design_nmpc
    except ImportError:  # pragma: no cover
        pass
    return out


def design(plant: Plant, spec: ControllerSpec | str) -> Controller:
    """Synthesise the controller a spec describes on ``plant``."""
    spec = load_spec(spec)
    designers = _designers()
    if spec.type not in designers:
        from ..errors import SpecFileError
        raise SpecFileError(f"{spec.path}: type: {spec.type!r} has no synthesis routine here "
                            f"(available: {', '.join(designers)})")
    return designers[spec.type](plant, spec)


def design_for(vehicle: Vehicle | str, spec: ControllerSpec | str, plant: Plant | None = None) -> Controller:
    """Build the design plant the spec asks for (``design_model``) and synthesise on it."""
    spec = load_spec(spec)
    if plant is None or plant.method != spec.design_model:
        plant = build_plant(vehicle, method=spec.design_model,
                            model=None if plant is None else plant.model, trim=None if plant is None else plant.trim)
    return design(plant, spec)
