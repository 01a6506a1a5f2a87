"""Closed-loop verification: scenarios × fidelities, metrics and verdicts, margins, Monte Carlo.

:func:`verify` is what ``mavctl verify`` runs: every scenario at every requested
fidelity, each run's metrics and pass/fail verdict, the difference between the averaged
and the wingbeat-resolved responses wherever both were run, the loop margins at the
plant input and (optionally) a Monte Carlo campaign over parameter uncertainty.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Sequence

from tqdm import tqdm

from .closed_loop import FIDELITIES, Run, SimulationOptions, simulate
from .controllers.base import Controller
from .errors import ArgumentError
from .metrics import Metrics, compute_metrics, fidelity_difference, verdict
from .plant import Plant, build_plant
from .robustness import Margins, MonteCarloResult, check_samples, loop_margins, monte_carlo
from .scheduler import check_scheduler
from .scenarios import Scenario, load_scenarios


@dataclass(frozen=True)
class RunResult:
    scenario: str
    fidelity: str
    passed: bool
    failures: tuple[str, ...]
    metrics: Metrics
    run: Run = field(repr=False, compare=False)

    def to_dict(self) -> dict[str, Any]:
        return {"scenario": self.scenario, "fidelity": self.fidelity, "passed": self.passed,
                "failures": list(self.failures), "samples": self.run.samples, "metrics": self.metrics.to_dict()}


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
                "agree": self.agree}


@dataclass(frozen=True)
class Verification:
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
        return {"plant": self.plant, "controller": self.controller, "passed": self.passed,
                "runs": [r.to_dict() for r in self.runs], "fidelity_comparison": [c.to_dict() for c in self.fidelity_comparison],
                "margins": None if self.margins is None else self.margins.to_dict(),
                "monte_carlo": None if self.monte_carlo is None else self.monte_carlo.to_dict(),
                "options": {"input_delay": self.options.input_delay, "sensor_noise": self.options.sensor_noise,
                            "seed": self.options.seed}}


def _run_all(controller: Controller, scenarios: Sequence[Scenario], fidelities: Sequence[str],
             options: SimulationOptions, progress: bool) -> list[RunResult]:
    """Every scenario at every fidelity, with its metrics and verdict."""
    plant = controller.plant
    jobs = [(s, f) for s in scenarios for f in fidelities]
    bar = tqdm(total=len(jobs), desc=f"verify {plant.vehicle.name}/{controller.name}", unit="run") if progress else None
    runs: list[RunResult] = []
    for scenario, fidelity in jobs:
        run = simulate(controller, scenario, fidelity, options=options)
        m = compute_metrics(run, plant)
        v = verdict(m, run)
        runs.append(RunResult(scenario.name, fidelity, v.passed, v.failures, m, run))
        if bar:
            bar.update(1)
    if bar:
        bar.close()
    return runs


def _compare_fidelities(controller: Controller, scenarios: Sequence[Scenario], runs: list[RunResult],
                        options: SimulationOptions) -> list[FidelityComparison]:
    """For each scenario run at both nonlinear fidelities, the difference of the responses
    (against the resolved model's undisturbed closed-loop hover of the same length)."""
    by_key = {(r.scenario, r.fidelity): r for r in runs}
    baselines: dict[int, Run] = {}
    out = []
    for scenario in scenarios:
        a, r = by_key.get((scenario.name, "averaged")), by_key.get((scenario.name, "resolved"))
        if a is None or r is None:
            continue
        if scenario.beats not in baselines:
            hover = Scenario(name="hover", beats=scenario.beats)   # the undisturbed hover
            baselines[scenario.beats] = simulate(controller, hover, "resolved", options=options)
        plant = controller.plant
        out.append(FidelityComparison(
            scenario=scenario.name,
            difference=fidelity_difference(a.run, r.run, plant, resolved_baseline=baselines[scenario.beats]),
            difference_raw=fidelity_difference(a.run, r.run, plant), averaged_passed=a.passed,
            resolved_passed=r.passed))
    return out


def verify(controller: Controller, scenarios: Sequence[Scenario] | None = None,
           fidelities: Sequence[str] = FIDELITIES, options: SimulationOptions = SimulationOptions(),
           margins: bool = True, monte_carlo_samples: int = 0, spread: float = 0.2, workers: int | None = None,
           scheduler: str | None = None, progress: bool = False, truth: Plant | None = None) -> Verification:
    """Verify a controller in closed loop.

    Parameters
    ----------
    controller : Controller — designed on its plant (the linear fidelity simulates that plant)
    scenarios : list of Scenario — default :func:`mavctl.scenarios.load_scenarios` ()
    fidelities : subset of ("linear", "averaged", "resolved")
    options : SimulationOptions — input delay, sensor noise, seed
    margins : compute loop margins at the plant input
    monte_carlo_samples : 0 for none; else the campaign size (± ``spread`` on mass, inertia,
        stability and control derivatives of the blade-element linear plant)
    workers, scheduler : local processes, or a Dask scheduler address (``tcp://`` or ``tls://``; checked
        with :func:`mavctl.scheduler.check_scheduler` before any compute), for the Monte Carlo
    truth : Plant, optional — the blade-element plant for the Monte Carlo (built if needed)
    """
    scenarios = load_scenarios() if scenarios is None else list(scenarios)
    bad = [f for f in fidelities if f not in FIDELITIES]
    if bad or not fidelities:
        raise ArgumentError(f"fidelity {bad[0] if bad else '(none)'!r} is not known (allowed: {', '.join(FIDELITIES)})")
    if monte_carlo_samples:                  # before any compute: the campaign size and the scheduler
        check_samples(monte_carlo_samples)
        if scheduler is not None:
            check_scheduler(scheduler)
    plant = controller.plant
    runs = _run_all(controller, scenarios, fidelities, options, progress)
    comparison = _compare_fidelities(controller, scenarios, runs, options)
    mar = loop_margins(controller) if margins else None
    mc = None
    if monte_carlo_samples:
        if truth is None:
            truth = build_plant(plant.vehicle, method="blade-element", model=plant.model, trim=plant.trim)
        mc = monte_carlo(controller, truth, samples=monte_carlo_samples, spread=spread, workers=workers,
                         scheduler=scheduler, progress=progress)
    return Verification(plant=plant.vehicle.name, controller=controller.name, runs=runs,
                        fidelity_comparison=comparison, margins=mar, monte_carlo=mc, options=options)

