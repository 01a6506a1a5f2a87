"""One sample of the Monte Carlo on performance: a perturbed vehicle built, (re)designed and flown.

:func:`sample_performance` is what :func:`mavctl.performance.performance_monte_carlo` runs per
sample, here or in a worker: it replaces the drawn quantities in the vehicle, re-trims it and
rebuilds its plant, flies the nominal controller on it (:class:`Retimed`: the law samples
every ``sample_wingbeats`` beats of the vehicle it flies) or designs the spec anew, and runs
every scenario at every fidelity.  A job carries only the :class:`Campaign` (vehicle, spec,
scenarios, fidelities, options: small and picklable, no CasADi objects) and the drawn values;
a worker designs the nominal controller once per process.  :func:`map_samples` evaluates jobs
here, in a local process pool or on a Dask cluster, in order.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from .closed_loop import SimulationOptions, simulate
from .controllers import Controller, ControllerSpec, design_for
from .errors import MavctlError
from .metrics import Metrics, compute_metrics, verdict
from .perturbation import in_file_units, perturbed_vehicle
from .plant import Plant, build_plant
from .scenarios import Scenario
from .jobs import MAX_WORKERS, Executor, worker_cache
from .vehicle import Vehicle

__all__ = ["Campaign", "PerformanceSample", "Retimed", "SampleRun", "map_samples", "metric_fields",
           "nominal_controller", "sample_job", "sample_performance"]


def metric_fields() -> tuple[str, ...]:
    """The float fields of :class:`~mavctl.metrics.Metrics` (optional ones included), in order."""
    hints = typing.get_type_hints(Metrics)
    return tuple(f.name for f in dataclasses.fields(Metrics)
                 if hints[f.name] is float or (float in typing.get_args(hints[f.name])
                                               and bool not in typing.get_args(hints[f.name])))


@dataclass(frozen=True)
class SampleRun:
    """One run of a sample: its verdict and metrics (None if the run raised an error)."""

    scenario: str
    fidelity: str
    passed: bool
    failures: tuple[str, ...]
    metrics: Metrics | None


@dataclass(frozen=True)
class PerformanceSample:
    """One perturbed vehicle.

    index : the sample's number (its draw comes from ``default_rng([seed, index])``)
    parameters : (quantity, value in the unit of :data:`mavctl.perturbation.QUANTITIES`) per quantity
    passed : every run passed;  failures : "scenario@fidelity: message" per failed criterion,
        or "vehicle: …", "trim: …", "design: …" when the sample could not be built
    trim_value : the perturbed vehicle's trimmed trim variable, SI (rad or Hz; None if not trimmed)
    peak_attitude_ratio : largest peak attitude ÷ the scenario's attitude limit over its runs [-]
        (∞ if the sample could not be built)
    runs : its runs (empty if it could not be built)
    """

    index: int
    parameters: tuple[tuple[str, float], ...]
    passed: bool
    failures: tuple[str, ...]
    trim_value: float | None = None
    peak_attitude_ratio: float = math.inf
    runs: tuple[SampleRun, ...] = ()

    @property
    def built(self) -> bool:
        return bool(self.runs)

    @property
    def failing_runs(self) -> int:
        return sum(not r.passed for r in self.runs) if self.runs else math.inf

    def to_dict(self) -> dict[str, Any]:
        return {"index": self.index, "parameters": dict(self.parameters), "passed": self.passed,
                "failures": list(self.failures), "trim_value": self.trim_value,
                "peak_attitude_ratio": self.peak_attitude_ratio,
                "runs": [{"scenario": r.scenario, "fidelity": r.fidelity, "passed": r.passed,
                          "failures": list(r.failures), "metrics": None if r.metrics is None else
                          {k: getattr(r.metrics, k) for k in metric_fields()}} for r in self.runs]}


# -- one sample ----------------------------------------------------------------------------

@dataclass(frozen=True)
class Campaign:
    """What a worker needs for a sample (small, picklable: no CasADi objects)."""

    vehicle: Vehicle
    spec: ControllerSpec
    scenarios: tuple[Scenario, ...]
    fidelities: tuple[str, ...]
    redesign: bool
    options: SimulationOptions


class Retimed:
    """The nominal controller flying another plant: it samples every ``sample_wingbeats`` beats
    of that plant (its clock is the wingbeat), so its ``dt`` follows the plant's beat."""

    def __init__(self, controller: Controller, plant: Plant):
        self._law, self.inputs, self.name = controller, controller.inputs, controller.name
        self.dt = None if controller.dt is None else controller.sample_wingbeats * plant.dt

    @property
    def preview_samples(self) -> int:
        """The wrapped law's (see :mod:`mavctl.closed_loop`)."""
        return int(getattr(self._law, "preview_samples", 0) or 0)

    def step(self, x: np.ndarray, reference: np.ndarray | None = None, **preview) -> np.ndarray:
        return self._law.step(x, reference, **preview)

    def reset(self) -> None:
        self._law.reset()

    @property
    def fallback_counts(self) -> dict[str, int]:
        return self._law.fallback_counts


def nominal_controller(campaign: Campaign) -> Controller:
    """The spec designed on the nominal vehicle, once per process."""
    return worker_cache(("nominal", campaign.vehicle, campaign.spec),
                        lambda: design_for(campaign.vehicle, campaign.spec))


def _failed(index: int, parameters, stage: str, exc: Exception, trim_value: float | None = None) -> PerformanceSample:
    reason = str(exc) if isinstance(exc, MavctlError) else f"{type(exc).__name__}: {exc}"
    return PerformanceSample(index=index, parameters=in_file_units(parameters), passed=False,
                             failures=(f"{stage}: {reason}",), trim_value=trim_value)


def _run(law: Any, plant: Plant, scenario: Scenario, fidelity: str, options: SimulationOptions) -> SampleRun:
    try:
        run = simulate(law, scenario, fidelity, plant=plant, options=options)
        metrics = compute_metrics(run, plant)
    except MavctlError as exc:
        return SampleRun(scenario.name, fidelity, False, (f"error: {exc}",), None)
    v = verdict(metrics, run)
    return SampleRun(scenario.name, fidelity, v.passed, tuple(v.failures), metrics)


def sample_performance(campaign: Campaign, index: int, parameters: tuple[tuple[str, float], ...],
                       plants: dict | None = None) -> PerformanceSample:
    """Build, (re)design and fly one sample (``parameters``: quantity, value SI).  ``plants``: the
    perturbed vehicle's plants already built for other controllers, by (method, inputs) (filled here)."""
    try:
        vehicle = perturbed_vehicle(campaign.vehicle, parameters)
    except Exception as exc:  # noqa: BLE001 - a sample that cannot be built fails, never the campaign
        return _failed(index, parameters, "vehicle", exc)
    nominal = None if campaign.redesign else nominal_controller(campaign)
    method, inputs = ((campaign.spec.plant_method, None) if campaign.redesign else
                      (nominal.plant.method, tuple(nominal.plant.inputs)))
    plants = {} if plants is None else plants
    try:
        if (method, inputs) not in plants:
            plants[(method, inputs)] = build_plant(vehicle, method=method, inputs=inputs)
        plant = plants[(method, inputs)]
    except Exception as exc:  # noqa: BLE001
        return _failed(index, parameters, "trim", exc)
    try:
        law = design_for(vehicle, campaign.spec, plant=plant) if campaign.redesign else Retimed(nominal, plant)
    except Exception as exc:  # noqa: BLE001
        return _failed(index, parameters, "design", exc, plant.trim.value)
    runs = tuple(_run(law, plant, s, f, campaign.options) for s in campaign.scenarios for f in campaign.fidelities)
    failures = tuple(f"{r.scenario}@{r.fidelity}: {msg}" for r in runs for msg in r.failures)
    limits = {s.name: s.criteria.attitude_limit for s in campaign.scenarios}
    ratio = max((r.metrics.peak_attitude / limits[r.scenario] if r.metrics is not None else math.inf) for r in runs)
    return PerformanceSample(index=index, parameters=in_file_units(parameters), passed=not failures, failures=failures,
                             trim_value=plant.trim.value, peak_attitude_ratio=float(ratio), runs=runs)


def sample_job(args: tuple[tuple[Campaign, ...], int, tuple[tuple[str, float], ...]]) -> tuple[PerformanceSample, ...]:
    """One perturbed vehicle flown by every campaign's controller (its plants built once)."""
    campaigns, index, parameters = args
    plants: dict = {}
    return tuple(sample_performance(c, index, parameters, plants) for c in campaigns)


def map_samples(jobs: list, workers: int, scheduler: str | None, advance: Callable[[], None],
                executor: Executor | None = None) -> list:
    """The samples of ``jobs``, in order: here, in a local pool of ``workers``, or on a Dask cluster
    (the job graph's executor, :class:`mavctl.jobs.Executor`; ``executor``: an open one instead)."""
    if executor is None:
        executor = Executor(workers=max(1, min(workers, MAX_WORKERS)), scheduler=scheduler, progress=False)
    return executor.map(sample_job, jobs, desc="performance Monte Carlo", on_done=advance)
