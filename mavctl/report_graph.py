"""A report's job graph: every independent job of a report, submitted to one executor up front.

A report (:func:`mavctl.evidence.gather`) is, per controller spec, its design (here, in the main
process: the pages need the designed controller) and then independent jobs: every scenario ×
fidelity run of its verification plus the resolved hover baseline of the fidelity comparison
(:func:`mavctl.verify.submit_verification`), one job per gust-tolerance envelope point (its
guided search, :func:`mavctl.envelope.submit_envelope`), the same scenarios on the
Kalman estimate from the report's sensors (output feedback), and, per vehicle, one job per
sample of the Monte Carlo on performance (:func:`mavctl.performance.submit_performance`).

:func:`submit_vehicle` designs a vehicle's controllers and submits all of their jobs to a
:class:`~mavctl.jobs.JobGraph` at once; while the workers run them, the caller does its own work
(analyses, Floquet, margins, frequency evidence, the eigenvalue Monte Carlo, step timing) and then
collects the results (``Job.result``).  Workers rebuild plants and laws from their sources
(:class:`~mavctl.sources.LawSource`), never receive CasADi objects, and give the results of a
serial run bit for bit.  ``report --all`` submits every vehicle to the same graph (one pool).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

from .actuators import ActuatorSet, WithActuators, load_actuators
from .closed_loop import SimulationOptions
from .controllers import design_for
from .envelope import PendingEnvelope, submit_envelope
from .errors import MavctlError
from .estimator import KalmanDesign
from .jobs import JobGraph
from .output_feedback import OutputFeedback, output_feedback
from .performance import PendingPerformance, submit_performance
from .plant import Plant
from .scenarios import Scenario
from .sensors import SensorSet, load_sensors
from .verify import PendingVerification, submit_verification
from .vehicle import Vehicle

__all__ = ["ControllerJobs", "EnvelopeRequest", "OutputFeedbackRequest", "PerformanceRequest", "VehicleJobs",
           "hardware", "on_estimate", "submit_controller", "submit_vehicle"]


@dataclass(frozen=True)
class EnvelopeRequest:
    """The envelope a report computes: families, fidelities, and the template scenarios (None: the
    shipped file's); ``note`` says where the templates came from; ``directions`` (None: all)."""

    families: tuple[str, ...]
    fidelities: tuple[str, ...]
    scenarios: tuple[Scenario, ...] | None
    note: str
    directions: tuple[str, ...] | None = None


@dataclass(frozen=True)
class OutputFeedbackRequest:
    """The output-feedback runs: the sensors, the seed of their noise, the fidelities."""

    sensors: SensorSet
    seed: int
    fidelities: tuple[str, ...]


@dataclass(frozen=True)
class PerformanceRequest:
    """The Monte Carlo on performance of a report: samples, fidelities, table, seed."""

    samples: int
    fidelities: tuple[str, ...]
    perturbation: Any
    seed: int


@dataclass
class ControllerJobs:
    """One controller of a report: designed (or why not), its jobs submitted.

    law : the controller as the full-state runs fly it (behind the actuators when given)
    verification, envelope, output_feedback : the pending jobs (None: not asked for or failed)
    kalman : the output-feedback law's Kalman design
    """

    spec: str
    controller: Any = None
    law: Any = None
    error: str | None = None
    verification: PendingVerification | None = None
    envelope: PendingEnvelope | None = None
    envelope_note: str = ""
    output_feedback: PendingVerification | None = None
    output_feedback_note: str = ""
    kalman: KalmanDesign | None = None


@dataclass
class VehicleJobs:
    """A vehicle's controllers and its Monte Carlo on performance, submitted."""

    controllers: list[ControllerJobs]
    performance: PendingPerformance | None
    performance_note: str


def on_estimate(law: Any) -> bool:
    """``law`` already runs on a state estimate (e.g. an LQG design)."""
    while law is not None:
        if isinstance(law, OutputFeedback):
            return True
        law = getattr(law, "__dict__", {}).get("law")
    return False


def submit_controller(graph: JobGraph, v: Vehicle, spec: str, plant: Plant, scenarios: Sequence[Scenario],
                      fidelities: Sequence[str], *, envelope: EnvelopeRequest | None,
                      sensors: OutputFeedbackRequest | None, actuators: ActuatorSet | None) -> ControllerJobs:
    """Design ``spec`` for ``v`` (on ``plant``) here and submit its verification runs, envelope points
    and output-feedback runs to ``graph``.  A design (or a wrapper) that fails is reported, not fatal."""
    jobs = ControllerJobs(str(spec))
    try:
        c = design_for(v, spec, plant=plant)
        law = c if actuators is None else WithActuators(c, actuators)
        jobs.controller, jobs.law = c, law
        jobs.verification = submit_verification(law, scenarios, fidelities, SimulationOptions(), graph)
    except MavctlError as exc:
        jobs.error = str(exc)
        return jobs
    if envelope is None:
        jobs.envelope_note = "envelope: off"
    else:
        try:
            jobs.envelope = submit_envelope(c, graph, envelope.families, envelope.fidelities,
                                            scenarios=envelope.scenarios, directions=envelope.directions)
            jobs.envelope_note = envelope.note
        except MavctlError as exc:
            jobs.envelope_note = f"envelope failed: {exc}"
    jobs.output_feedback_note = _submit_output_feedback(jobs, graph, scenarios, fidelities, sensors)
    return jobs


def _submit_output_feedback(jobs: ControllerJobs, graph: JobGraph, scenarios: Sequence[Scenario],
                            fidelities: Sequence[str], request: OutputFeedbackRequest | None) -> str:
    """Submit the output-feedback runs of ``jobs``' law; returns the note (why there are none)."""
    if request is None:
        return ""   # the pages say "no sensor set given"
    if on_estimate(jobs.controller):
        return "the controller runs on its own estimate (its verification is output feedback)"
    fids = tuple(f for f in request.fidelities if f in fidelities) or request.fidelities
    try:
        law = output_feedback(jobs.law, request.sensors, request.seed)
        jobs.kalman = law.kalman
        jobs.output_feedback = submit_verification(law, scenarios, fids, SimulationOptions(), graph)
    except MavctlError as exc:
        return f"output feedback failed: {exc}"
    return ""


def submit_vehicle(graph: JobGraph, v: Vehicle, specs: Sequence[str], plant: Plant, scenarios: Sequence[Scenario],
                   fidelities: Sequence[str], *, envelope: EnvelopeRequest | None,
                   sensors: OutputFeedbackRequest | None, actuators: ActuatorSet | None,
                   performance: PerformanceRequest | None) -> VehicleJobs:
    """:func:`submit_controller` for every spec, then the vehicle's Monte Carlo on performance over
    the designed ones (one job per perturbed vehicle, flown by every controller)."""
    controllers = [submit_controller(graph, v, s, plant, scenarios, fidelities, envelope=envelope,
                                     sensors=sensors, actuators=actuators) for s in specs]
    if performance is None:
        return VehicleJobs(controllers, None, "Monte Carlo on performance: off (0 samples).")
    designed = [c.controller.spec for c in controllers if c.controller is not None]
    if not designed:
        return VehicleJobs(controllers, None, "")
    try:
        pending = submit_performance(v, designed, performance.samples, graph, fidelities=performance.fidelities,
                                     perturbation=performance.perturbation, seed=performance.seed)
    except MavctlError as exc:
        return VehicleJobs(controllers, None, f"Monte Carlo on performance failed: {exc}")
    return VehicleJobs(controllers, pending, "")


def hardware(sensors: Any, actuators: Any) -> tuple[SensorSet | None, ActuatorSet | None, list]:
    """The sensor set ("default": the shipped one; "none" or None: off; a path; a SensorSet), the
    actuator set (None, a path or an ActuatorSet), and the provenance entries of the files given."""
    inputs = []
    if isinstance(sensors, (str, Path)) and str(sensors) in ("default", "none"):
        sensors = load_sensors(None) if str(sensors) == "default" else None
    elif isinstance(sensors, (str, Path)):
        inputs.append(("sensors", str(sensors), Path(sensors)))
        sensors = load_sensors(sensors)
    if isinstance(actuators, (str, Path)):
        inputs.append(("actuators", str(actuators), Path(actuators)))
        actuators = load_actuators(actuators)
    return sensors, actuators, inputs
