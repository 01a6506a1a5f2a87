"""The evidence a design report shows, gathered with the library's own functions (no plotting).

:func:`gather` runs the analysis (closed forms and blade element), the trim and plant, and for
each controller its design, its verification at the requested fidelities (margins, eigenvalue
Monte Carlo), the time its ``step`` takes, its frequency-domain evidence
(:func:`mavctl.frequency.frequency_evidence`), its gust-tolerance envelope at the linear fidelity
(:func:`mavctl.envelope.envelope`, families ``gust_curve`` — whose 20-beat points are the
``gust`` family), its runs on the Kalman estimate of the report's sensors (output feedback) and
the Monte Carlo on performance; plus the provenance of it all (:mod:`mavctl.provenance`).
It is one job graph (:mod:`mavctl.report_graph`): every run, envelope point and performance
sample is submitted to one executor first, this process does its own work meanwhile, then the
results are collected; :func:`gather_all` puts several vehicles in one graph.
:mod:`mavctl.report` lays the result out on pages.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from .actuators import ActuatorSet
from .analysis import Analysis, analyze
from .closed_loop import SimulationOptions, simulate
from .controllers import Controller, bundled_specs, load_spec
from .envelope import Envelope, EnvelopePoint, finish_envelope
from .errors import ArgumentError, MavctlError
from .estimator import KalmanDesign
from .floquet import FloquetAnalysis, floquet_analysis
from .frequency import FrequencyEvidence, frequency_evidence
from .jobs import Executor, JobGraph
from .margins import loop_margins
from .performance import finish_performance
from .plant import Plant, build_plant
from .provenance import Provenance, provenance
from .report_graph import (ControllerJobs, EnvelopeRequest, OutputFeedbackRequest, PerformanceRequest, VehicleJobs,
                           hardware, submit_vehicle)
from .robustness import monte_carlo
from .scenarios import (DEFAULT_SCENARIOS, GustScenario, PositionStepScenario, Scenario, TurbulenceScenario,
                        load_scenarios)
from .sensors import SensorSet
from .signals import FIDELITIES
from .verify import Verification, check_fidelities, finish_verification
from .vehicle import Vehicle, load_vehicle

#: the envelope families a report computes, at this fidelity
ENVELOPE_FAMILIES: tuple[str, ...] = ("gust_curve",)
ENVELOPE_FIDELITY = "linear"
#: the gust duration of the envelope's headline number [wingbeats]
ENVELOPE_DURATION = 20.0
#: the fidelities the Monte Carlo on performance runs, of those the report runs
PERFORMANCE_FIDELITIES: tuple[str, ...] = ("linear", "averaged")
#: the fidelities the output-feedback runs use, of those the report runs
OUTPUT_FEEDBACK_FIDELITIES: tuple[str, ...] = ("linear", "averaged")


@dataclass(frozen=True)
class ControllerEvidence:
    """One controller of a report.

    spec : str — the spec as given (bundled name or path)
    controller : Controller | None — None when the design failed
    verification : Verification | None — None when the design failed
    error : str | None — why the design failed
    step_time_us : median wall time of one ``step`` call [µs] (None: not measured)
    step_time_scenario : the run it was measured on
    frequency : FrequencyEvidence | None
    envelope : Envelope | None — None when not computed (see ``envelope_note``)
    envelope_note : why there is no envelope, or where its templates came from
    performance : a ``PerformanceMonteCarlo`` of :mod:`mavctl.performance`, or None
    performance_note : why there is none
    output_feedback : Verification | None — the same scenarios as ``verification`` at the fidelities of
        :data:`OUTPUT_FEEDBACK_FIDELITIES`, run on the Kalman estimate from ``ReportData.sensors``
        (:func:`mavctl.output_feedback.output_feedback`), behind the actuators if any (None: not run)
    output_feedback_note : why there is none (off, the controller already runs on an estimate, or the error)
    kalman : KalmanDesign | None — the filter the output-feedback runs used
    """

    spec: str
    controller: Controller | None
    verification: Verification | None
    error: str | None = None
    step_time_us: float | None = None
    step_time_scenario: str = ""
    frequency: FrequencyEvidence | None = None
    envelope: Envelope | None = None
    envelope_note: str = ""
    performance: Any = None
    performance_note: str = ""
    output_feedback: Verification | None = None
    output_feedback_note: str = ""
    kalman: KalmanDesign | None = None

    @property
    def passed(self) -> bool:
        return self.verification is not None and self.verification.passed

    @property
    def name(self) -> str:
        """The controller's name (the spec's), else the spec as given."""
        return self.controller.name if self.controller is not None else self.spec

    def envelope_points(self, duration: float | None = None) -> list[EnvelopePoint]:
        """The envelope's gust points (all durations, or at ``duration`` [wingbeats])."""
        if self.envelope is None:
            return []
        pts = self.envelope.select(ENVELOPE_FAMILIES[0], ENVELOPE_FIDELITY)
        return [p for p in pts if duration is None or p.duration_beats == duration]

    def worst_gust(self, duration: float = ENVELOPE_DURATION) -> EnvelopePoint | None:
        """The worst-direction gust envelope point at ``duration`` [wingbeats] (None: none computed)."""
        pts = self.envelope_points(duration)
        return min(pts, key=lambda p: p.speed_U) if pts else None


@dataclass(frozen=True)
class ReportData:
    """Everything a report shows.

    vehicle : Vehicle — as loaded (the file's kinematics)
    analytical : Analysis — closed forms at the file's kinematics
    blade_element : Analysis — strip model with the wing-base translation
    blade_element_neglect : Analysis — strip model without it, as the closed forms
    plant : Plant — the analytical hover plant at trim
    controllers : list[ControllerEvidence]
    scenarios : list[Scenario]
    fidelities : tuple[str] — of :data:`mavctl.signals.FIDELITIES`, those run
    floquet : FloquetAnalysis | None — the periodic hover's Floquet modes against the averaged ones
    provenance : Provenance | None
    scenarios_source : where the scenarios came from (a path, "the shipped default scenarios", …)
    monte_carlo_samples, performance_samples : the campaign sizes asked for (0: off)
    envelope_enabled : whether the envelope was asked for
    sensors : SensorSet | None — the sensor set of the output-feedback runs (None: none run)
    actuators : ActuatorSet | None — the actuator model every closed-loop run used: the actuator file's if
        given, else the vehicle file's (``Vehicle.actuator_dynamics``; None: ideal — commands
        applied at once within the vehicle file's range and rate limits)
    """

    vehicle: Vehicle
    analytical: Analysis
    blade_element: Analysis
    blade_element_neglect: Analysis
    plant: Plant
    controllers: list[ControllerEvidence]
    scenarios: list[Scenario]
    fidelities: tuple[str, ...]
    floquet: FloquetAnalysis | None = None
    provenance: Provenance | None = None
    scenarios_source: str = ""
    monte_carlo_samples: int = 0
    performance_samples: int = 0
    envelope_enabled: bool = False
    sensors: SensorSet | None = None
    actuators: ActuatorSet | None = None

    @property
    def passed(self) -> bool:
        return all(c.passed for c in self.controllers)


class _Timed:
    """A control law whose ``step`` calls are timed (wall clock, ns); everything else delegated."""

    def __init__(self, law: Controller):
        self._law = law
        self.times: list[int] = []

    def __getattr__(self, name: str) -> Any:
        return getattr(self._law, name)

    def step(self, x, reference=None, **preview):
        t0 = time.perf_counter_ns()
        u = self._law.step(x, reference, **preview)     # preview: as the closed loop passes it
        self.times.append(time.perf_counter_ns() - t0)
        return u

    def reset(self) -> None:
        self._law.reset()


def step_time(controller: Controller, scenario: Scenario) -> float:
    """Median wall time of ``controller.step`` over a linear-fidelity run of ``scenario`` [µs]."""
    timed = _Timed(controller)
    simulate(timed, scenario, "linear", plant=controller.plant)
    return float(np.median(timed.times)) / 1e3 if timed.times else float("nan")


def _timing_scenario(scenarios: Sequence[Scenario]) -> Scenario:
    """The run a step time is measured on: the first position step, else the first scenario."""
    return next((s for s in scenarios if isinstance(s, PositionStepScenario)), scenarios[0])


def _envelope_request(scenarios: Sequence[Scenario], directions: tuple[str, ...] | None) -> EnvelopeRequest:
    own = any(type(s) is GustScenario for s in scenarios)
    return EnvelopeRequest(ENVELOPE_FAMILIES, (ENVELOPE_FIDELITY,), tuple(scenarios) if own else None,
                           "gust template: the report's first gust scenario" if own else
                           "gust template: the shipped default gust (the report's scenarios have none)", directions)


@dataclass(frozen=True)
class _Options:
    fidelities: tuple[str, ...]
    monte_carlo_samples: int
    performance_samples: int
    envelope: bool
    perturbation: Any
    seed: int
    time_steps: bool
    sensors: SensorSet | None
    actuators: ActuatorSet | None
    envelope_directions: tuple[str, ...] | None = None


def _main_work(j: ControllerJobs, scenarios: Sequence[Scenario], o: _Options) -> dict[str, Any]:
    """What this process computes for a controller while the workers run its jobs: margins, the
    eigenvalue Monte Carlo (in-process, batched), frequency evidence, the step time."""
    c = j.controller
    mar = loop_margins(c)
    mc = None
    if o.monte_carlo_samples:
        truth = build_plant(c.plant.vehicle, method="blade-element", model=c.plant.model, trim=c.plant.trim)
        mc = monte_carlo(c, truth, samples=o.monte_carlo_samples, workers=1)
    try:
        freq = frequency_evidence(c)
    except (MavctlError, np.linalg.LinAlgError):
        freq = None
    timing = _timing_scenario(scenarios)
    return {"margins": mar, "mc": mc, "frequency": freq, "timing": timing.name if o.time_steps else "",
            "step": step_time(c, timing) if o.time_steps else None}


def _attempt(finish: Any, pending: Any, note: str, what: str) -> tuple[Any, str]:
    """``finish(pending)`` and ``note`` (None and the note when nothing is pending); a failure is a note."""
    if pending is None:
        return None, note
    try:
        return finish(pending), note
    except MavctlError as exc:
        return None, f"{what} failed: {exc}"


def _collect(j: ControllerJobs, main: dict[str, Any]) -> ControllerEvidence:
    """The evidence of one controller: its jobs' results (waiting for them) and the main process's."""
    try:
        ver = finish_verification(j.verification, main["margins"], main["mc"])
    except MavctlError as exc:  # a verification that fails to run is reported, not fatal
        return ControllerEvidence(j.spec, None, None, error=str(exc))
    env, env_note = _attempt(finish_envelope, j.envelope, j.envelope_note, "envelope")
    of, of_note = _attempt(finish_verification, j.output_feedback, j.output_feedback_note, "output feedback")
    return ControllerEvidence(j.spec, j.controller, ver, step_time_us=main["step"], step_time_scenario=main["timing"],
                              frequency=main["frequency"], envelope=env, envelope_note=env_note,
                              output_feedback=of, output_feedback_note=of_note, kalman=j.kalman)


def _performance(jobs: VehicleJobs, evidence: list[ControllerEvidence]) -> list[ControllerEvidence]:
    """The Monte Carlo on performance of every designed controller, over the same perturbed vehicles."""
    if jobs.performance is None:
        return [dataclasses.replace(c, performance_note=jobs.performance_note) for c in evidence]
    try:
        results = finish_performance(jobs.performance)
    except MavctlError as exc:
        note = f"Monte Carlo on performance failed: {exc}"
        return [dataclasses.replace(c, performance_note=note) for c in evidence]
    designed = [j for j in jobs.controllers if j.controller is not None]
    by_spec = {j.spec: r for j, r in zip(designed, results)}
    return [dataclasses.replace(c, performance=by_spec.get(c.spec), performance_note="") for c in evidence]


def _scenario_input(scenarios) -> tuple[list[Scenario], str, tuple[str, str, Any]]:
    """The scenarios, where they came from, and their provenance entry."""
    if scenarios is None:
        source = resources.files("mavctl.data").joinpath(DEFAULT_SCENARIOS)
        return load_scenarios(), "the shipped default scenarios", ("scenarios", f"mavctl/data/{DEFAULT_SCENARIOS}",
                                                                    source)
    if isinstance(scenarios, (str, Path)):
        return load_scenarios(scenarios), str(scenarios), ("scenarios", str(scenarios), Path(scenarios))
    return list(scenarios), "given from Python", ("scenarios", "given as objects from Python", None)


def _seeds(scenarios: Sequence[Scenario], o: _Options) -> dict[str, int]:
    seeds = {"sensor noise": SimulationOptions().seed}
    if o.monte_carlo_samples:
        seeds["Monte Carlo (eigenvalues)"] = 0
    if o.performance_samples:
        seeds["Monte Carlo (performance)"] = o.seed
    if o.sensors is not None:
        seeds["sensors (output feedback)"] = o.seed
    seeds.update({f"turbulence '{s.name}'": s.seed for s in scenarios if isinstance(s, TurbulenceScenario)})
    return seeds


@dataclass(frozen=True)
class _Prepared:
    """One report checked before any compute: the vehicle, specs, scenarios, options, provenance."""

    vehicle: Vehicle
    specs: tuple[str, ...]
    scenarios: list[Scenario]
    source: str
    options: _Options
    provenance: Provenance


def _prepare(vehicle, specs, fidelities, scenarios, monte_carlo_samples, envelope, performance_samples,
             perturbation, seed, command_line, time_steps, sensors, actuators, envelope_directions) -> _Prepared:
    v = load_vehicle(vehicle)
    specs = list(specs) if specs else bundled_specs()
    if not specs:
        raise ArgumentError("no controller specs to report on (none bundled, none given)")
    loaded = [load_spec(s) for s in specs]  # validate every spec before any work is done
    fidelities = check_fidelities(tuple(fidelities))
    scenarios, source, scenario_file = _scenario_input(scenarios)
    if not scenarios:
        raise ArgumentError("no scenarios to report on")
    sensor_set, actuator_set, hardware_files = hardware(sensors, actuators)
    if actuator_set is None:       # no actuator model given: the vehicle's own (None: ideal)
        actuator_set = v.actuator_dynamics
    o = _Options(fidelities, monte_carlo_samples, performance_samples, envelope, perturbation, seed, time_steps,
                 sensor_set, actuator_set, None if envelope_directions is None else tuple(envelope_directions))
    inputs = [("vehicle", v.path or v.name, Path(v.path) if v.path and Path(v.path).is_file() else None)]
    inputs += [("spec", str(s.path), Path(s.path) if s.path else None) for s in loaded]
    inputs.append(scenario_file)
    if perturbation is not None:
        inputs.append(("perturbation", str(perturbation), Path(perturbation)))
    inputs += hardware_files
    return _Prepared(v, tuple(specs), scenarios, source, o, provenance(inputs, _seeds(scenarios, o), command_line))


def _submit(p: _Prepared, graph: JobGraph) -> tuple[Plant, VehicleJobs]:
    """The plant (refused when not stabilizable, naming the modes), the designs, every job submitted."""
    o = p.options
    plant = build_plant(p.vehicle)
    plant.require_stabilizable()
    fids = tuple(f for f in PERFORMANCE_FIDELITIES if f in o.fidelities) or ("linear",)
    perf = PerformanceRequest(o.performance_samples, fids, o.perturbation, o.seed) if o.performance_samples else None
    of = None if o.sensors is None else OutputFeedbackRequest(o.sensors, o.seed, OUTPUT_FEEDBACK_FIDELITIES)
    jobs = submit_vehicle(graph, p.vehicle, p.specs, plant, p.scenarios, o.fidelities,
                          envelope=_envelope_request(p.scenarios, o.envelope_directions) if o.envelope else None, sensors=of,
                          actuators=o.actuators, performance=perf)
    return plant, jobs


def _finish(p: _Prepared, plant: Plant, jobs: VehicleJobs) -> ReportData:
    """This process's work (analyses, Floquet, per controller margins, Monte Carlo, frequency evidence,
    step time) while the workers run, then the jobs' results collected."""
    v, o = p.vehicle, p.options
    an = analyze(v, "analytical")
    be = analyze(v, "blade-element", model=plant.model)
    be0 = analyze(v, "blade-element", neglect_base_translation=True)
    floquet = floquet_analysis(plant)
    main = [None if j.controller is None else _main_work(j, p.scenarios, o) for j in jobs.controllers]
    evidence = [ControllerEvidence(j.spec, None, None, error=j.error) if m is None else _collect(j, m)
                for j, m in zip(jobs.controllers, main)]
    evidence = _performance(jobs, evidence)
    return ReportData(vehicle=v, analytical=an, blade_element=be, blade_element_neglect=be0, plant=plant,
                      controllers=evidence, scenarios=p.scenarios, fidelities=o.fidelities, floquet=floquet,
                      provenance=p.provenance, scenarios_source=p.source, monte_carlo_samples=o.monte_carlo_samples,
                      performance_samples=o.performance_samples, envelope_enabled=o.envelope,
                      sensors=o.sensors, actuators=o.actuators)


def gather_all(vehicles: Sequence[Vehicle | str], specs: Sequence[str] | None = None,
               fidelities: Sequence[str] = FIDELITIES, scenarios: Sequence[Scenario] | str | Path | None = None,
               monte_carlo_samples: int = 200, progress: bool | None = False, workers: int | None = None, *,
               envelope: bool = True, performance_samples: int = 20, scheduler: str | None = None,
               perturbation: str | Path | None = None, seed: int = 0, command_line: str | None = None,
               time_steps: bool = True, sensors: Any = None, actuators: Any = None,
               executor: Executor | None = None, envelope_directions: Sequence[str] | None = None) -> list[ReportData]:
    """:func:`gather` of several vehicles as ONE job graph on one executor (one pool): every report is
    checked, then every vehicle's jobs are submitted, then each report's own work is done here while
    the workers run, then the results are collected.  One progress bar counts every job."""
    prepared = [_prepare(v, specs, fidelities, scenarios, monte_carlo_samples, envelope, performance_samples,
                         perturbation, seed, command_line, time_steps, sensors, actuators, envelope_directions)
                for v in vehicles]
    ex = executor if executor is not None else Executor(workers=workers, scheduler=scheduler, progress=False)
    desc = "report " + (prepared[0].vehicle.name if len(prepared) == 1 else f"--all ({len(prepared)} vehicles)")
    with ex, JobGraph(ex, desc, progress=progress) as graph:
        submitted = [_submit(p, graph) for p in prepared]
        return [_finish(p, plant, jobs) for p, (plant, jobs) in zip(prepared, submitted)]


def gather(vehicle: Vehicle | str, specs: Sequence[str] | None = None, fidelities: Sequence[str] = FIDELITIES,
           scenarios: Sequence[Scenario] | str | Path | None = None, monte_carlo_samples: int = 200,
           progress: bool | None = False, workers: int | None = None, *, envelope: bool = True,
           performance_samples: int = 20, scheduler: str | None = None, perturbation: str | Path | None = None,
           seed: int = 0, command_line: str | None = None, time_steps: bool = True, sensors: Any = None,
           actuators: Any = None, executor: Executor | None = None,
           envelope_directions: Sequence[str] | None = None) -> ReportData:
    """Compute everything a report shows (no plotting), as one job graph (:mod:`mavctl.report_graph`).

    Parameters are those of :func:`mavctl.report.write_report` (but ``sensors`` defaults to None here:
    no output-feedback runs); ``progress`` shows the graph's bar on stderr (jobs done / total);
    ``executor`` an open :class:`~mavctl.jobs.Executor` to run on instead of ``workers``/``scheduler``;
    ``envelope_directions`` the envelope's gust directions (None: ±x, ±y, ±z).
    """
    (data,) = gather_all([vehicle], specs, fidelities, scenarios, monte_carlo_samples, progress, workers,
                         envelope=envelope, performance_samples=performance_samples, scheduler=scheduler,
                         perturbation=perturbation, seed=seed, command_line=command_line, time_steps=time_steps,
                         sensors=sensors, actuators=actuators, executor=executor,
                         envelope_directions=envelope_directions)
    return data
