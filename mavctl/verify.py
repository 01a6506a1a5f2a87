"""Closed-loop verification: scenarios × fidelities, metrics and verdicts, margins, Monte Carlo.

:func:`verify` is what ``mavctl verify`` runs: every scenario at every requested
fidelity, each run's metrics and pass/fail verdict, the difference between the averaged
and the wingbeat-resolved responses wherever both were run, the loop margins at the
plant input and (optionally) a Monte Carlo campaign over parameter uncertainty.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np
from .closed_loop import FIDELITIES, Run, SimulationOptions, simulate
from .controllers.base import Controller
from .errors import ArgumentError
from ._json import stamped
from ._output import write_atomically
from ._schema import shown_text
from .metrics import Failure, Metrics, compute_metrics, fidelity_difference, verdict
from .plant import Plant, build_plant
from .margins import Margins, loop_margins
from .jobs import Executor, Job, JobGraph
from .robustness import MonteCarloResult, check_samples, monte_carlo
from .sources import LawSource
from .scheduler import check_scheduler
from .scenarios import Scenario, load_scenarios
from .signals import INPUT_UNITS, STATE_UNITS, STATES


#: the version of the layout of :meth:`Verification.to_dict` (``schema`` "mavctl.verify/1")
VERIFY_SCHEMA = 1


@dataclass(frozen=True)
class RunResult:
    """One scenario at one fidelity: its verdict (``passed``, ``failures``: one
    :class:`~mavctl.metrics.Failure` per violated criterion), metrics and the run itself."""

    scenario: str
    fidelity: str
    passed: bool
    failures: tuple[Failure, ...]
    metrics: Metrics
    run: Run = field(repr=False, compare=False)

    def to_dict(self) -> dict[str, Any]:
        return {"scenario": self.scenario, "fidelity": self.fidelity, "passed": self.passed,
                "failures": [f.to_dict() for f in self.failures], "samples": self.run.samples,
                "metrics": self.metrics.to_dict()}


@dataclass(frozen=True)
class FidelityComparison:
    """The averaged against the wingbeat-resolved run of one scenario.

    scenario : its name
    difference : max scaled difference of the wingbeat-averaged responses ÷ the largest
        scaled averaged response, the resolved model's undisturbed hover subtracted [-]
    difference_raw : the same without subtracting that baseline [-]
    averaged_passed, resolved_passed : the two verdicts
    """

    scenario: str
    difference: float
    difference_raw: float
    averaged_passed: bool
    resolved_passed: bool

    @property
    def agree(self) -> bool:
        return self.averaged_passed == self.resolved_passed

    def to_dict(self) -> dict[str, Any]:
        return {"scenario": self.scenario, "difference": self.difference, "difference_raw": self.difference_raw,
                "verdicts": {"averaged": self.averaged_passed, "resolved": self.resolved_passed},
                "agree": self.agree, "units": {"difference": "-", "difference_raw": "-"}}


@dataclass(frozen=True)
class Verification:
    """What :func:`verify` found: every run's :class:`RunResult`, the averaged-vs-resolved
    comparisons, the margins and the Monte Carlo campaign (None where not asked for)."""

    plant: str
    controller: str
    runs: list[RunResult]
    fidelity_comparison: list[FidelityComparison]
    margins: Margins | None
    monte_carlo: MonteCarloResult | None
    options: SimulationOptions

    @property
    def passed(self) -> bool:
        return all(r.passed for r in self.runs)

    def to_dict(self) -> dict[str, Any]:
        """The JSON of ``mavctl verify`` (schema ``mavctl.verify/1``, see :mod:`mavctl._json`)."""
        options = {"input_delay": self.options.input_delay, "sensor_noise": self.options.sensor_noise,
                   "seed": self.options.seed, "units": {"sensor_noise": "-"}}
        return stamped("verify", {
            "plant": self.plant, "controller": self.controller, "passed": self.passed,
            "runs": [r.to_dict() for r in self.runs],
            "fidelity_comparison": [c.to_dict() for c in self.fidelity_comparison],
            "margins": None if self.margins is None else self.margins.to_dict(),
            "monte_carlo": None if self.monte_carlo is None else self.monte_carlo.to_dict(),
            "options": options}, VERIFY_SCHEMA)


@dataclass(frozen=True)
class RunJob:
    """One closed-loop run of a verification, for a worker: the law's source, the scenario, the
    fidelity and the options (small and picklable)."""

    source: LawSource
    scenario: Scenario
    fidelity: str
    options: SimulationOptions


def _result(law: Any, plant: Plant, scenario: Scenario, fidelity: str, options: SimulationOptions) -> RunResult:
    run = simulate(law, scenario, fidelity, plant=plant, options=options)
    m = compute_metrics(run, plant)
    v = verdict(m, run)
    return RunResult(scenario.name, fidelity, v.passed, v.failures, m, run)


def run_job(job: RunJob) -> RunResult:
    """The job of one run: the law rebuilt (once per worker) and the scenario flown at the fidelity."""
    law, plant = job.source.build()
    return _result(law, plant, job.scenario, job.fidelity, job.options)


def baseline_job(job: RunJob) -> Run:
    """The undisturbed closed-loop hover of a fidelity comparison (``job.scenario``: the hover)."""
    law, plant = job.source.build()
    return simulate(law, job.scenario, job.fidelity, plant=plant, options=job.options)


def _hover(scenarios: Sequence[Scenario], fidelities: Sequence[str]) -> Scenario | None:
    """The resolved baseline of the averaged-vs-resolved comparison: one undisturbed hover as long as
    the longest scenario run at both (its first beats are a shorter hover's, bit for bit); None if none is."""
    if "averaged" not in fidelities or "resolved" not in fidelities or not scenarios:
        return None
    return Scenario(name="hover", beats=max(s.beats for s in scenarios))


@dataclass
class PendingVerification:
    """A verification whose runs are submitted (:func:`submit_verification`), not yet collected."""

    law: Any
    scenarios: list[Scenario]
    fidelities: tuple[str, ...]
    options: SimulationOptions
    runs: list[Job]
    baseline: Job | None


def submit_verification(law: Any, scenarios: Sequence[Scenario], fidelities: Sequence[str],
                        options: SimulationOptions, graph: JobGraph) -> PendingVerification:
    """Submit every scenario × fidelity run of ``law`` (and the hover baseline of the fidelity comparison)
    to ``graph``: on its workers when the law has a source to rebuild it from (:class:`LawSource`) and the
    executor is not this process, else here (when collected)."""
    plant = law.plant
    source = None if graph.executor.serial else LawSource.of(law, plant)
    scenarios, fidelities = list(scenarios), tuple(fidelities)

    def submit(fn, job: RunJob) -> Job:
        if source is None:
            here = _result if fn is run_job else (lambda law_, plant_, s, f, o: simulate(law_, s, f, plant_, o))
            return graph.here(lambda: here(law, plant, job.scenario, job.fidelity, job.options))
        return graph.submit(fn, job)

    runs = [submit(run_job, RunJob(source, s, f, options)) for s in scenarios for f in fidelities]
    hover = _hover(scenarios, fidelities)
    baseline = None if hover is None else submit(baseline_job, RunJob(source, hover, "resolved", options))
    return PendingVerification(law, scenarios, fidelities, options, runs, baseline)


def _compare_fidelities(plant: Plant, scenarios: Sequence[Scenario], runs: list[RunResult],
                        baseline: Run | None) -> list[FidelityComparison]:
    """For each scenario run at both nonlinear fidelities, the difference of the responses
    (against the resolved model's undisturbed closed-loop hover ``baseline``)."""
    by_key = {(r.scenario, r.fidelity): r for r in runs}
    pairs = [(s, by_key[(s.name, "averaged")], by_key[(s.name, "resolved")]) for s in scenarios
             if (s.name, "averaged") in by_key and (s.name, "resolved") in by_key]
    if not pairs or baseline is None:
        return []
    return [FidelityComparison(scenario=s.name,
                               difference=fidelity_difference(a.run, r.run, plant, resolved_baseline=baseline),
                               difference_raw=fidelity_difference(a.run, r.run, plant), averaged_passed=a.passed,
                               resolved_passed=r.passed) for s, a, r in pairs]


def finish_verification(pending: PendingVerification, margins: Margins | None = None,
                        monte_carlo: MonteCarloResult | None = None) -> Verification:
    """Collect the runs of :func:`submit_verification` (waiting for them) into a :class:`Verification`."""
    runs = [j.result() for j in pending.runs]
    baseline = None if pending.baseline is None else pending.baseline.result()
    plant = pending.law.plant
    return Verification(plant=plant.vehicle.name, controller=pending.law.name, runs=runs,
                        fidelity_comparison=_compare_fidelities(plant, pending.scenarios, runs, baseline),
                        margins=margins, monte_carlo=monte_carlo, options=pending.options)


def check_fidelities(fidelities: Sequence[str]) -> tuple[str, ...]:
    """``fidelities`` if each is known and there is one, else a one-line error."""
    bad = [f for f in fidelities if f not in FIDELITIES]
    if bad or not fidelities:
        raise ArgumentError(f"fidelity {bad[0] if bad else '(none)'!r} is not known (allowed: {', '.join(FIDELITIES)})")
    return tuple(fidelities)


def verify(controller: Controller, scenarios: Sequence[Scenario] | None = None,
           fidelities: Sequence[str] = FIDELITIES, options: SimulationOptions = SimulationOptions(),
           margins: bool = True, monte_carlo_samples: int = 0, spread: float = 0.2, workers: int | None = None,
           scheduler: str | None = None, progress: bool = False, truth: Plant | None = None,
           executor: Executor | None = None) -> Verification:
    """Verify a controller in closed loop.

    Parameters
    ----------
    controller : Controller — designed on its plant (the linear fidelity simulates that plant); or any
        control law (one without a :class:`~mavctl.sources.LawSource` runs here)
    scenarios : list of Scenario — default :func:`mavctl.scenarios.load_scenarios` ()
    fidelities : subset of ("linear", "averaged", "resolved")
    options : SimulationOptions — input delay, sensor noise, seed
    margins : compute loop margins at the plant input
    monte_carlo_samples : 0 for none; else the campaign size (± ``spread`` on mass, inertia,
        stability and control derivatives of the blade-element linear plant)
    workers, scheduler : local processes, or a Dask scheduler address (``tcp://`` or ``tls://``; checked
        with :func:`mavctl.scheduler.check_scheduler` before any compute): the runs (workers None: here)
        and the Monte Carlo (workers None: every core beyond :data:`~mavctl.robustness.IN_PROCESS_SAMPLES`)
    executor : an open :class:`~mavctl.jobs.Executor` to run on instead (e.g. shared with other calls)
    truth : Plant, optional — the blade-element plant for the Monte Carlo (built if needed)

    The runs are the same, bit for bit, wherever they run (workers rebuild the law from its spec).
    """
    scenarios = load_scenarios() if scenarios is None else list(scenarios)
    fidelities = check_fidelities(fidelities)
    if monte_carlo_samples:                  # before any compute: the campaign size
        check_samples(monte_carlo_samples)
    if scheduler is not None:
        check_scheduler(scheduler)
    ex = executor if executor is not None else Executor(workers=max(1, workers or 1), scheduler=scheduler,
                                                         progress=False)
    plant = controller.plant
    with ex, JobGraph(ex, f"verify {plant.vehicle.name}/{getattr(controller, 'name', '')}",
                      progress=progress or False) as graph:
        pending = submit_verification(controller, scenarios, fidelities, options, graph)
        mar = loop_margins(controller) if margins else None
        mc = None
        if monte_carlo_samples:
            if truth is None:
                truth = build_plant(plant.vehicle, method="blade-element", model=plant.model, trim=plant.trim)
            mc = monte_carlo(controller, truth, samples=monte_carlo_samples, spread=spread, workers=workers,
                             scheduler=scheduler, progress=progress, executor=executor)
        return finish_verification(pending, mar, mc)


# -- time series out ----------------------------------------------------------------------

#: the fields of a time-series file (:func:`write_timeseries`), with their units; "states" and
#: "inputs" mean one unit per state (:data:`~mavctl.signals.STATE_UNITS`) or input
#: (:data:`~mavctl.signals.INPUT_UNITS`) along the last axis
TIMESERIES_FIELDS: dict[str, str] = {
    "t": "s", "beats": "wingbeats", "x": "states", "x_mean": "states", "u": "inputs", "u_command": "inputs",
    "wind": "m/s", "reference": "states", "saturated": "-"}


def check_timeseries_directory(directory: str | Path) -> Path:
    """Refuse a time-series directory before any compute: it must be a writable directory, or
    not yet exist below a writable one (it is created then).  Nothing is created here."""
    d = Path(directory)
    if not str(directory).strip():
        raise ArgumentError("--timeseries: the directory name is empty")
    if d.exists() and not d.is_dir():
        raise ArgumentError(f"{shown_text(str(d))}: exists and is not a directory (--timeseries names a directory)")
    existing = d
    while not existing.exists():
        existing = existing.parent
    if not existing.is_dir() or not os.access(existing, os.W_OK | os.X_OK):
        raise ArgumentError(f"{shown_text(str(d))}: cannot write in {shown_text(str(existing))} "
                            "(--timeseries needs a writable directory)")
    return d


def timeseries_arrays(result: RunResult, vehicle: str) -> dict[str, np.ndarray]:
    """The arrays of one run's time-series file (fields: :data:`TIMESERIES_FIELDS`; names and units) of
    ``vehicle`` (its name)."""
    from . import __version__

    run = result.run
    units = {k: (v if v not in ("states", "inputs") else
                 [STATE_UNITS[s] for s in STATES] if v == "states" else [INPUT_UNITS.get(n, "") for n in run.inputs])
             for k, v in TIMESERIES_FIELDS.items()}
    return {"t": run.t, "beats": np.arange(len(run.t)), "x": run.x, "x_mean": run.x_mean, "u": run.u,
            "u_command": run.u_command, "wind": run.wind, "reference": run.reference, "saturated": run.saturated,
            "states": np.array(STATES), "inputs": np.array(run.inputs), "units": np.array(json.dumps(units)),
            "mavctl_version": np.array(__version__), "scenario": np.array(result.scenario),
            "fidelity": np.array(result.fidelity), "vehicle": np.array(vehicle)}


def write_timeseries(verification: Verification, directory: str | Path) -> list[Path]:
    """Write each run's time series to ``directory`` (created if missing): one
    ``<scenario>__<fidelity>.npz`` per run, each written atomically; returns the paths.
    The fields are listed in the README ("Time series")."""
    d = check_timeseries_directory(directory)
    d.mkdir(parents=True, exist_ok=True)
    paths = []
    for r in verification.runs:
        arrays = timeseries_arrays(r, verification.plant)

        def write(tmp: Path, arrays=arrays) -> None:
            with open(tmp, "wb") as f:
                np.savez(f, **arrays)

        target = d / f"{r.scenario}__{r.fidelity}.npz"
        write_atomically(target, write)
        paths.append(target)
    return paths
