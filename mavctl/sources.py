"""What a worker rebuilds a closed loop from: the vehicle and spec, never the built objects.

A controller and its plant hold CasADi functions and solver instances, which must not travel
to worker processes or a Dask cluster.  A :class:`LoopSource` holds what they are made from —
the vehicle, the controller spec, the design plant's inputs, and the simulated plant's vehicle,
method, inputs and limits — all small frozen dataclasses.  :meth:`LoopSource.build` designs the
controller and builds the simulated plant once per worker process (:func:`mavctl.jobs.worker_cache`);
the design is deterministic, so a rebuilt controller gives the same runs as the original.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from .controllers import Controller, ControllerSpec, design
from .errors import ArgumentError
from .jobs import worker_cache
from .plant import InputLimits, Plant, build_plant
from .vehicle import Vehicle

__all__ = ["LoopSource"]


@dataclass(frozen=True)
class LoopSource:
    """A closed loop as its ingredients.

    vehicle, spec, design_method, design_inputs : the controller: ``spec`` designed on the plant of
        ``vehicle`` with that method and those inputs
    plant_vehicle, method, inputs, limits : the simulated plant (the design plant, or another:
        a perturbed vehicle, other input limits)
    """

    vehicle: Vehicle
    spec: ControllerSpec
    design_method: str
    design_inputs: tuple[str, ...]
    plant_vehicle: Vehicle
    method: str
    inputs: tuple[str, ...]
    limits: InputLimits

    @classmethod
    def of(cls, controller: Controller, plant: Plant | None = None) -> "LoopSource | None":
        """The source of ``controller`` on ``plant`` (default its design plant); None when the
        controller has no spec to rebuild it from (e.g. :meth:`Controller.from_gain`, a user's law)."""
        spec = getattr(controller, "spec", None)
        if spec is None or not isinstance(controller, Controller):
            return None
        plant = controller.plant if plant is None else plant
        return cls(vehicle=controller.plant.vehicle, spec=spec, design_method=controller.plant.method, design_inputs=tuple(controller.plant.inputs),
                   plant_vehicle=plant.vehicle, method=plant.method, inputs=tuple(plant.inputs), limits=plant.limits)

    @classmethod
    def require(cls, controller: Controller, plant: Plant | None = None, what: str = "workers") -> "LoopSource":
        """:meth:`of`, or a one-line error saying that only ``workers = 1`` can run this controller."""
        source = cls.of(controller, plant)
        if source is None:
            raise ArgumentError(f"controller {getattr(controller, 'name', controller)!r} has no spec for the {what} "
                                "to rebuild it from: run it with workers = 1 (here)")
        return source

    def build(self) -> tuple[Controller, Plant]:
        """The controller and the simulated plant, built once per process."""
        return worker_cache(self, self._build)

    def _build(self) -> tuple[Controller, Plant]:
        design_plant = build_plant(self.vehicle, method=self.design_method, inputs=self.design_inputs)
        controller = design(design_plant, self.spec)
        plant = controller.plant
        if (self.plant_vehicle != self.vehicle or plant.method != self.method
                or tuple(plant.inputs) != self.inputs):
            plant = build_plant(self.plant_vehicle, method=self.method, inputs=self.inputs)
        return controller, replace(plant, limits=self.limits)
