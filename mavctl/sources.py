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
from typing import Any

from .actuators import ActuatorSet, WithActuators
from .controllers import Controller, ControllerSpec, design
from .errors import ArgumentError
from .jobs import worker_cache
from .output_feedback import OutputFeedback, output_feedback
from .plant import InputLimits, Plant, build_plant
from .sensors import SensorSet
from .vehicle import Vehicle

__all__ = ["LawSource", "LoopSource", "SPEC_WRAPPED_TYPES"]

#: spec types whose design returns a law wrapped around a Controller (LQG: an LQR on the Kalman
#: estimate, :class:`~mavctl.output_feedback.OutputFeedback`): rebuilt through ``design()`` as they are
SPEC_WRAPPED_TYPES: tuple[str, ...] = ("lqg",)


def _designed_from_spec(law: Any) -> bool:
    """``law`` is what ``design(plant, law.spec)`` returns: a Controller, or a law of a spec type
    whose design wraps one (:data:`SPEC_WRAPPED_TYPES`)."""
    if isinstance(law, Controller):
        return True
    spec = getattr(law, "spec", None)
    return isinstance(spec, ControllerSpec) and getattr(spec, "type", None) in SPEC_WRAPPED_TYPES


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
    def of(cls, controller: Any, plant: Plant | None = None) -> "LoopSource | None":
        """The source of ``controller`` on ``plant`` (default its design plant); None when the
        controller has no spec to rebuild it from (e.g. :meth:`Controller.from_gain`, a user's law,
        a law wrapped after its design: see :class:`LawSource`).  A law of a spec whose design
        returns a wrapped controller (:data:`SPEC_WRAPPED_TYPES`, e.g. LQG) is rebuilt by ``design()``."""
        spec = getattr(controller, "spec", None)
        if spec is None or not _designed_from_spec(controller):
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

    def keep(self, controller: Any, plant: Plant) -> None:
        """Let this process use ``controller`` and ``plant`` (already built from this source) as
        :meth:`build`'s result, instead of designing them again."""
        worker_cache(self, lambda: (controller, plant))

    def _build(self) -> tuple[Controller, Plant]:
        design_plant = build_plant(self.vehicle, method=self.design_method, inputs=self.design_inputs)
        controller = design(design_plant, self.spec)
        plant = controller.plant
        if (self.plant_vehicle != self.vehicle or plant.method != self.method
                or tuple(plant.inputs) != self.inputs):
            plant = build_plant(self.plant_vehicle, method=self.method, inputs=self.inputs)
        return controller, replace(plant, limits=self.limits)


@dataclass(frozen=True)
class LawSource:
    """A control law as its ingredients: the loop (:class:`LoopSource`) and the hardware in the loop
    around its controller — the actuators (:class:`~mavctl.actuators.WithActuators`), then the
    sensors and the Kalman estimate (:func:`~mavctl.output_feedback.output_feedback`, seeded), as
    ``mavctl verify --actuators FILE --sensors FILE`` stacks them (the estimator kind and the law's
    name kept).  Small and picklable."""

    loop: LoopSource
    actuators: ActuatorSet | None = None
    sensors: SensorSet | None = None
    seed: int = 0
    estimator: str = "kalman"
    name: str | None = None

    @classmethod
    def of(cls, law: Any, plant: Plant | None = None) -> "LawSource | None":
        """The source of ``law`` on ``plant``: a controller from its spec, optionally behind
        WithActuators and/or on an OutputFeedback estimate (with its default Kalman design);
        None when the innermost controller has no spec."""
        sensors, seed, actuators, estimator, name = None, 0, None, "kalman", None
        if not _designed_from_spec(law) and isinstance(law, OutputFeedback):
            estimator = law.__dict__.get("estimator", "kalman")     # "ekf" where the estimator kinds exist
            sensors, seed, name, law = law.sensors, int(law._sampler.seed), law.name, law.law
        if not _designed_from_spec(law) and isinstance(law, WithActuators):
            actuators, law = law.actuators, law.law
        loop = LoopSource.of(law, plant)
        return None if loop is None else cls(loop, actuators, sensors, seed, estimator, name)

    def build(self) -> tuple[Any, Plant]:
        """The law and the simulated plant, built once per process."""
        return worker_cache(self, self._build)

    def keep(self, law: Any, plant: Plant) -> None:
        """As :meth:`LoopSource.keep`, for the whole law."""
        worker_cache(self, lambda: (law, plant))

    def _build(self) -> tuple[Any, Plant]:
        controller, plant = self.loop.build()
        law = controller if self.actuators is None else WithActuators(controller, self.actuators)
        if self.sensors is None:
            return law, plant
        extra = {} if self.estimator == "kalman" else {"estimator": self.estimator}
        law = output_feedback(law, self.sensors, self.seed, **extra)
        if self.name is not None:
            law.name = self.name
        return law, plant
