"""The evidence a design report shows, gathered with the library's own functions (no plotting).

:func:`gather` runs the analysis (closed forms and blade element), the trim and plant, and for
each controller its design, its verification at the requested fidelities (margins, eigenvalue
Monte Carlo), the time its ``step`` takes, its frequency-domain evidence
(:func:`mavctl.frequency.frequency_evidence`), its gust-tolerance envelope at the linear fidelity
(:func:`mavctl.envelope.envelope`, families ``gust_curve`` — whose 20-beat points are the
``gust`` family) and the Monte Carlo on performance; plus the provenance of it all
(:mod:`mavctl.provenance`).  :mod:`mavctl.report` lays the result out on pages.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any, Sequence

import numpy as np
from tqdm import tqdm

from .actuators import ActuatorSet
from .analysis import Analysis, analyze
from .closed_loop import SimulationOptions, simulate
from .controllers import Controller, bundled_specs, design_for, load_spec
from .envelope import Envelope, EnvelopePoint
from .envelope import envelope as gust_envelope
from .errors import ArgumentError, MavctlError
from .estimator import KalmanDesign
from .floquet import FloquetAnalysis, floquet_analysis
from .frequency import FrequencyEvidence, frequency_evidence
from .performance import performance_campaigns
from .plant import Plant, build_plant
from .provenance import Provenance, provenance
from .scenarios import (DEFAULT_SCENARIOS, GustScenario, PositionStepScenario, Scenario, TurbulenceScenario,
                        load_scenarios)
from .sensors import SensorSet
from .signals import FIDELITIES
from .verify import Verification, verify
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
    actuators : ActuatorSet | None — the actuator model every closed-loop run used (None: ideal — commands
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


def _envelope(c: Controller, scenarios: Sequence[Scenario], workers: int | None,
              scheduler: str | None) -> tuple[Envelope | None, str]:
    own = any(type(s) is GustScenario for s in scenarios)
    try:
        env = gust_envelope(c, ENVELOPE_FAMILIES, (ENVELOPE_FIDELITY,), workers=workers or 1, scheduler=scheduler,
                       scenarios=scenarios if own else None)
    except MavctlError as exc:
        return None, f"envelope failed: {exc}"
    return env, ("gust template: the report's first gust scenario" if own else
                 "gust template: the shipped default gust (the report's scenarios have none)")


def _performance(v: Vehicle, evidence: list[ControllerEvidence], o: "_Options") -> list[ControllerEvidence]:
    """The Monte Carlo on performance of every designed controller, over the same perturbed vehicles
    (:func:`mavctl.performance.performance_campaigns`: each vehicle trimmed once for all of them)."""
    if o.performance_samples == 0:
        return [dataclasses.replace(c, performance_note="Monte Carlo on performance: off (0 samples).")
                for c in evidence]
    designed = [c for c in evidence if c.controller is not None]
    fids = tuple(f for f in PERFORMANCE_FIDELITIES if f in o.fidelities) or ("linear",)
    try:
        results = performance_campaigns(v, [c.controller.spec for c in designed], o.performance_samples,
                                        fidelities=fids, perturbation=o.perturbation, seed=o.seed,
                                        workers=o.workers, scheduler=o.scheduler) if designed else ()
    except MavctlError as exc:
        note = f"Monte Carlo on performance failed: {exc}"
        return [dataclasses.replace(c, performance_note=note) for c in evidence]
    by_spec = {c.spec: r for c, r in zip(designed, results)}
    return [dataclasses.replace(c, performance=by_spec.get(c.spec), performance_note="") for c in evidence]


@dataclass(frozen=True)
class _Options:
    fidelities: tuple[str, ...]
    monte_carlo_samples: int
    performance_samples: int
    envelope: bool
    workers: int | None
    scheduler: str | None
    perturbation: Any
    seed: int
    time_steps: bool


def _controller_evidence(v: Vehicle, spec: str, plant: Plant, scenarios: Sequence[Scenario],
                         o: _Options) -> ControllerEvidence:
    try:
        c = design_for(v, spec, plant=plant)
        ver = verify(c, scenarios, o.fidelities, SimulationOptions(), margins=True,
                     monte_carlo_samples=o.monte_carlo_samples, workers=o.workers, scheduler=o.scheduler)
    except MavctlError as exc:  # a design that fails is reported, not fatal
        return ControllerEvidence(str(spec), None, None, error=str(exc))
    timing = _timing_scenario(scenarios)
    try:
        freq = frequency_evidence(c)
    except (MavctlError, np.linalg.LinAlgError):
        freq = None
    env, note = _envelope(c, scenarios, o.workers, o.scheduler) if o.envelope else (None, "envelope: off")
    return ControllerEvidence(str(spec), c, ver, step_time_us=step_time(c, timing) if o.time_steps else None,
                              step_time_scenario=timing.name if o.time_steps else "",
                              frequency=freq, envelope=env, envelope_note=note)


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
    seeds.update({f"turbulence '{s.name}'": s.seed for s in scenarios if isinstance(s, TurbulenceScenario)})
    return seeds


def gather(vehicle: Vehicle | str, specs: Sequence[str] | None = None, fidelities: Sequence[str] = FIDELITIES,
           scenarios: Sequence[Scenario] | str | Path | None = None, monte_carlo_samples: int = 200,
           progress: bool = False, workers: int | None = None, *, envelope: bool = True,
           performance_samples: int = 20, scheduler: str | None = None, perturbation: str | Path | None = None,
           seed: int = 0, command_line: str | None = None, time_steps: bool = True) -> ReportData:
    """Compute everything a report shows (no plotting).

    Parameters are those of :func:`mavctl.report.write_report`; ``progress`` shows a bar on stderr.
    """
    v = load_vehicle(vehicle)
    specs = list(specs) if specs else bundled_specs()
    if not specs:
        raise ArgumentError("no controller specs to report on (none bundled, none given)")
    loaded = [load_spec(s) for s in specs]  # validate every spec before any work is done
    scenarios, source, scenario_file = _scenario_input(scenarios)
    if not scenarios:
        raise ArgumentError("no scenarios to report on")
    o = _Options(tuple(fidelities), monte_carlo_samples, performance_samples, envelope, workers, scheduler,
                 perturbation, seed, time_steps)
    inputs = [("vehicle", v.path or v.name, Path(v.path) if v.path and Path(v.path).is_file() else None)]
    inputs += [("spec", str(s.path), Path(s.path) if s.path else None) for s in loaded]
    inputs.append(scenario_file)
    if perturbation is not None:
        inputs.append(("perturbation", str(perturbation), Path(perturbation)))
    prov = provenance(inputs, _seeds(scenarios, o), command_line)
    bar = tqdm(total=1 + len(specs), desc=f"report {v.name}", unit="step") if progress else None
    plant = build_plant(v)
    plant.require_stabilizable()  # refuse before the analyses and designs, naming the modes
    an = analyze(v, "analytical")
    be = analyze(v, "blade-element", model=plant.model)
    be0 = analyze(v, "blade-element", neglect_base_translation=True)
    floquet = floquet_analysis(plant)
    if bar:
        bar.update(1)
    evidence = []
    for s in specs:
        if bar:
            bar.set_postfix_str(str(s))
        evidence.append(_controller_evidence(v, s, plant, scenarios, o))
        if bar:
            bar.update(1)
    evidence = _performance(v, evidence, o)
    if bar:
        bar.close()
    return ReportData(vehicle=v, analytical=an, blade_element=be, blade_element_neglect=be0, plant=plant,
                      controllers=evidence, scenarios=scenarios, fidelities=tuple(fidelities), floquet=floquet,
                      provenance=prov, scenarios_source=source, monte_carlo_samples=monte_carlo_samples,
                      performance_samples=performance_samples, envelope_enabled=envelope)
