"""Monte Carlo on performance: closed-loop metrics over perturbed vehicles.

:func:`performance_monte_carlo` draws vehicles from a perturbation table
(:mod:`mavctl.perturbation`: mass, inertia, morphology, kinematics), and for each sample

1. builds the perturbed :class:`~mavctl.vehicle.Vehicle` (``dataclasses.replace``, re-validated);
2. re-trims it and rebuilds its plant (:func:`~mavctl.plant.build_plant`: a new strip model, trim,
   A and B — the trim's stroke amplitude follows the mass, and so on);
3. flies the controller on it: by default the controller designed on the NOMINAL vehicle,
   applied unchanged to the perturbed plant (robustness: the law a vehicle ships with meets a
   vehicle that differs from its model), or with ``redesign=True`` the same spec designed anew
   on the perturbed vehicle (what re-tuning per vehicle would achieve);
4. simulates the chosen scenarios (default: the gusts ``gust_head_on``, ``gust_side``,
   ``gust_vertical`` and the step ``step_x`` of the shipped scenario file) at the chosen
   fidelities (default linear and averaged), with :func:`~mavctl.metrics.compute_metrics` and
   :func:`~mavctl.metrics.verdict` per run.

The nominal controller runs once every ``sample_wingbeats`` beats of the vehicle it flies (its
clock is the wingbeat): when the flap frequency is perturbed, its sample time follows the
perturbed beat.  The linear fidelity simulates the perturbed plant's A and B of the controller's
design method; the averaged and resolved fidelities the perturbed nonlinear model.  A sample
whose vehicle, trim or design fails counts as failing, with the reason; it is never fatal.

The result gives, per scenario, fidelity and metric (every float field of
:class:`~mavctl.metrics.Metrics`), the median, the 5th and 95th percentiles and the worst
(largest) value over the samples that could be built, the fraction of samples that pass every
run, and the worst sample: the one with the most failing runs, among equals the one with the
largest peak attitude relative to its scenario's limit (a sample that could not be built is the
worst of all).  Percentiles are sample values (the inverted distribution function, no
interpolation), so a run that never settled (settling ``None``, counted as ∞) stays ∞.

Samples are independent: with ``workers`` (a local process pool) or ``scheduler`` (a Dask
cluster, which must be trusted: jobs and results travel by pickle) each job carries only the
vehicle, the spec, the scenarios and the drawn values; workers rebuild the nominal controller
once per process.  Each sample's draw comes from its own generator, so the result equals the
serial one bit for bit, whatever the number of workers.
"""

from __future__ import annotations

import dataclasses
import math
import os
from dataclasses import dataclass
from typing import Any, Callable, Sequence

import numpy as np
from tqdm import tqdm

from . import __version__
from .closed_loop import SimulationOptions
from .controllers import ControllerSpec, load_spec
from .errors import ArgumentError
from .metrics import METRIC_UNITS, Metrics
from .jobs import Executor, Job, JobGraph
from .performance_sample import (Campaign, PerformanceSample, SampleRun, map_samples, metric_fields,
                                 nominal_controller, sample_job, sample_performance)
from .perturbation import QUANTITIES, Perturbation, draw, load_perturbation
from .robustness import check_samples
from .scenarios import Scenario, load_scenarios
from .scheduler import check_scheduler
from .signals import FIDELITIES
from .vehicle import Vehicle, load_vehicle

__all__ = ["DEFAULT_FIDELITIES", "DEFAULT_SCENARIOS", "MetricDistribution", "PerformanceMonteCarlo", "performance_campaigns",
           "PerformanceSample", "SampleRun", "format_performance", "metric_fields", "performance_monte_carlo",
           "sample_performance"]

#: the scenarios of the shipped file a campaign runs by default
DEFAULT_SCENARIOS: tuple[str, ...] = ("gust_head_on", "gust_side", "gust_vertical", "step_x")
#: the fidelities a campaign runs by default
DEFAULT_FIDELITIES: tuple[str, ...] = ("linear", "averaged")

#: how a metric is shown: (unit, factor from its SI value); others are shown in SI ("SI")
_SHOWN: dict[str, tuple[str, float]] = {
    "peak_attitude": ("deg", 180.0 / math.pi), "peak_position_deviation": ("mm", 1e3),
    "settling_beats": ("wingbeats", 1.0), "settling_time": ("ms", 1e3), "overshoot": ("%", 100.0),
    "peak_input": ("x limit", 1.0), "rms_input": ("x limit", 1.0), "peak_command": ("x limit", 1.0),
    "saturation_fraction": ("%", 100.0), "final_error": ("-", 1.0), "final_position_error": ("mm", 1e3),
    "fallback_share": ("%", 100.0), "input_rate": ("x rate limit", 1.0)}
#: metrics whose None means "never happened within the run" (counted as ∞), not "not applicable"
_NONE_IS_INFINITE = ("settling_beats", "settling_time")


# -- results -------------------------------------------------------------------------------

@dataclass(frozen=True)
class MetricDistribution:
    """One metric of one scenario at one fidelity over the samples, in ``unit``."""

    scenario: str
    fidelity: str
    metric: str
    unit: str
    median: float
    p5: float
    p95: float
    worst: float

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


_HEADER = ["scenario", "fidelity", "metric", "unit", "median", "p5", "p95", "worst"]


@dataclass(frozen=True)
class PerformanceMonteCarlo:
    """A Monte Carlo campaign on performance (see the module docstring).

    perturbation : (quantity, distribution, relative size) per perturbed quantity
    distributions : per scenario, fidelity and metric
    pass_fraction : share of the samples that passed every run [-]
    worst : the worst sample; sample_results : every sample, by index
    redesign : False — the nominal controller on each perturbed vehicle; True — designed anew
    """

    spec: str
    samples: int
    seed: int
    scenarios: tuple[str, ...]
    fidelities: tuple[str, ...]
    perturbation: tuple[tuple[str, str, float], ...]
    distributions: tuple[MetricDistribution, ...]
    pass_fraction: float
    worst: PerformanceSample
    sample_results: tuple[PerformanceSample, ...]
    vehicle: str = ""
    redesign: bool = False

    def rows(self) -> list[list[str]]:
        """The distributions as a table of text cells, the header first (4 significant figures)."""
        return [list(_HEADER)] + [[d.scenario, d.fidelity, d.metric, d.unit, *(_cell(x) for x in
                                   (d.median, d.p5, d.p95, d.worst))] for d in self.distributions]

    def to_dict(self) -> dict[str, Any]:
        return {"mavctl_version": __version__, "schema": 1, "plant": self.vehicle, "controller": self.spec,
                "samples": self.samples, "seed": self.seed, "redesign": self.redesign,
                "scenarios": list(self.scenarios), "fidelities": list(self.fidelities),
                "perturbation": [{"quantity": q, "distribution": d, "size": s, "unit": QUANTITIES[q].unit}
                                 for q, d, s in self.perturbation],
                "pass_fraction": self.pass_fraction,
                "distributions": [d.to_dict() for d in self.distributions],
                "worst": self.worst.to_dict(), "sample_results": [s.to_dict() for s in self.sample_results],
                "units": {"size": "relative (std, or half-range for uniform)", "parameters": "unit of each quantity",
                          "distributions": "unit of each entry", "trim_value": "SI (rad or Hz)"}}


def _cell(x: float) -> str:
    if not math.isfinite(x):
        return "inf" if x > 0 else ("-inf" if x < 0 else "n/a")
    return f"{x:.4g}"


# -- the campaign --------------------------------------------------------------------------

def _quantile(values: np.ndarray, q: float) -> float:
    return float(np.quantile(values, q, method="inverted_cdf"))


def _distributions(samples: Sequence[PerformanceSample], scenarios: Sequence[str],
                   fidelities: Sequence[str]) -> tuple[MetricDistribution, ...]:
    by_run: dict[tuple[str, str], list[Metrics]] = {}
    for s in samples:
        for r in s.runs:
            if r.metrics is not None:
                by_run.setdefault((r.scenario, r.fidelity), []).append(r.metrics)
    out = []
    for scenario in scenarios:
        for fidelity in fidelities:
            metrics = by_run.get((scenario, fidelity), [])
            for name in metric_fields():
                unit, factor = _SHOWN.get(name, (METRIC_UNITS.get(name, "SI"), 1.0))
                raw = [getattr(m, name) for m in metrics]
                vals = np.array([(math.inf if name in _NONE_IS_INFINITE else math.nan) if x is None else x * factor
                                 for x in raw], dtype=float)
                vals = vals[~np.isnan(vals)]
                if len(vals) == 0:
                    continue
                out.append(MetricDistribution(scenario=scenario, fidelity=fidelity, metric=name, unit=unit,
                                              median=_quantile(vals, 0.5), p5=_quantile(vals, 0.05),
                                              p95=_quantile(vals, 0.95), worst=float(np.max(vals))))
    return tuple(out)


def _scenarios(scenarios: Sequence[Scenario | str] | None) -> tuple[Scenario, ...]:
    """Scenario objects, or names looked up in the shipped file (default :data:`DEFAULT_SCENARIOS`)."""
    given = list(DEFAULT_SCENARIOS if scenarios is None else scenarios)
    if not given:
        raise ArgumentError("performance Monte Carlo: give at least one scenario")
    shipped = {s.name: s for s in load_scenarios()} if any(isinstance(s, str) for s in given) else {}
    out = []
    for s in given:
        if isinstance(s, str) and s not in shipped:
            raise ArgumentError(f"performance Monte Carlo: scenario {s!r} is not in the shipped scenario file "
                                f"(has: {', '.join(shipped)})")
        out.append(shipped[s] if isinstance(s, str) else s)
    names = [s.name for s in out]
    if len(set(names)) != len(names):
        raise ArgumentError(f"performance Monte Carlo: scenarios {names} name one twice")
    return tuple(out)


def _workers(workers: Any) -> int:
    if workers is None:
        return os.cpu_count() or 1
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 0:
        raise ArgumentError(f"performance Monte Carlo: workers must be a whole number >= 0, got {workers!r}")
    return workers


def performance_monte_carlo(vehicle: Vehicle | str, spec: ControllerSpec | str, samples: int = 50,
                            scenarios: Sequence[Scenario | str] | None = None,
                            fidelities: Sequence[str] = DEFAULT_FIDELITIES,
                            perturbation: Perturbation | str | None = None, seed: int = 0, workers: int | None = None,
                            scheduler: str | None = None, progress: bool | Callable[[int, int], None] | None = None,
                            *, redesign: bool = False, options: SimulationOptions = SimulationOptions(),
                            executor: Executor | None = None) -> PerformanceMonteCarlo:
    """Closed-loop metrics of a controller over vehicles drawn from a perturbation table.

    Parameters
    ----------
    vehicle : Vehicle, bundled name or path — the nominal vehicle
    spec : ControllerSpec, bundled name or path — the controller
    samples : 1 … :data:`~mavctl.scheduler.MAX_SAMPLES`
    scenarios : Scenario objects or names in the shipped file (default :data:`DEFAULT_SCENARIOS`)
    fidelities : subset of :data:`~mavctl.signals.FIDELITIES` (default linear and averaged)
    perturbation : a :class:`~mavctl.perturbation.Perturbation`, a table's path, or None (the shipped table)
    seed : sample ``i`` is drawn from ``numpy.random.default_rng([seed, i])``
    workers : local processes (None: every core; 0 or 1: here)
    scheduler : a Dask scheduler address (``tcp://`` or ``tls://``; checked first; must be trusted)
    progress : True for a tqdm bar, or a function called as ``progress(done, total)``
    redesign : False (default) — the controller designed on the nominal vehicle flies every
        sample (robustness); True — the spec is designed anew on each sample
    options : the runs' :class:`~mavctl.closed_loop.SimulationOptions` (input delay, sensor noise)
    executor : an open :class:`~mavctl.jobs.Executor` to run the samples on instead of ``workers``/``scheduler``
    """
    (result,) = performance_campaigns(vehicle, [spec], samples, scenarios, fidelities, perturbation, seed, workers,
                                      scheduler, progress, redesign=redesign, options=options, executor=executor)
    return result


def performance_campaigns(vehicle: Vehicle | str, specs: Sequence[ControllerSpec | str], samples: int = 50,
                          scenarios: Sequence[Scenario | str] | None = None,
                          fidelities: Sequence[str] = DEFAULT_FIDELITIES,
                          perturbation: Perturbation | str | None = None, seed: int = 0, workers: int | None = None,
                          scheduler: str | None = None, progress: bool | Callable[[int, int], None] | None = None,
                          *, redesign: bool = False, options: SimulationOptions = SimulationOptions(),
                          executor: Executor | None = None) -> tuple[PerformanceMonteCarlo, ...]:
    """:func:`performance_monte_carlo` of several controllers over the same perturbed vehicles (the
    same seed draws the same vehicles for each), one job per vehicle: its trim and plant are built
    once and flown by every controller.  Each result equals that controller's own campaign."""
    workers = _workers(workers)
    if scheduler is not None:
        check_scheduler(scheduler)
    plan = _plan(vehicle, specs, samples, scenarios, fidelities, perturbation, seed, redesign, options)
    names = ", ".join(s.name for s in plan.specs)
    bar = tqdm(total=plan.samples, desc=f"performance Monte Carlo {plan.vehicle.name}/{names}",
               unit="sample") if progress is True else None
    done = [0]

    def advance() -> None:
        done[0] += 1
        if bar is not None:
            bar.update(1)
        elif callable(progress):
            progress(done[0], plan.samples)

    try:
        per_vehicle = map_samples(plan.jobs, workers, scheduler, advance, executor)
    finally:
        if bar is not None:
            bar.close()
    return _results(plan, per_vehicle)


@dataclass(frozen=True)
class _Plan:
    """A campaign checked and drawn: the per-vehicle jobs and what the results need."""

    vehicle: Vehicle
    specs: tuple[ControllerSpec, ...]
    samples: int
    seed: int
    scenarios: tuple[Scenario, ...]
    fidelities: tuple[str, ...]
    table: Perturbation
    redesign: bool
    jobs: tuple


def _plan(vehicle, specs, samples, scenarios, fidelities, perturbation, seed, redesign, options) -> _Plan:
    """Check everything before any compute (a spec that cannot be designed on the nominal vehicle: one
    error, before any sample) and draw every sample."""
    samples = check_samples(samples)
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= seed <= 2**32 - 1:
        raise ArgumentError(f"performance Monte Carlo: seed must be a whole number in [0, 2**32 - 1], got {seed!r}")
    fidelities = tuple(fidelities)
    bad = [f for f in fidelities if f not in FIDELITIES]
    if bad or not fidelities:
        raise ArgumentError(f"performance Monte Carlo: fidelity {bad[0] if bad else '(none)'!r} is not known "
                            f"(allowed: {', '.join(FIDELITIES)})")
    nominal_vehicle, specs = load_vehicle(vehicle), [load_spec(s) for s in specs]
    if not specs:
        raise ArgumentError("performance Monte Carlo: no controller spec given")
    table = load_perturbation(perturbation)
    table.check(nominal_vehicle)
    chosen = _scenarios(scenarios)
    campaigns = tuple(Campaign(vehicle=nominal_vehicle, spec=spec, scenarios=chosen, fidelities=fidelities,
                               redesign=bool(redesign), options=options) for spec in specs)
    if not redesign:
        for campaign in campaigns:
            nominal_controller(campaign)
    jobs = tuple((campaigns, i, draw(table, nominal_vehicle, int(seed), i)) for i in range(samples))
    return _Plan(nominal_vehicle, tuple(specs), samples, int(seed), chosen, fidelities, table, bool(redesign), jobs)


def _results(plan: _Plan, per_vehicle: Sequence[tuple[PerformanceSample, ...]]) -> tuple[PerformanceMonteCarlo, ...]:
    return tuple(_campaign_result(spec, [r[k] for r in per_vehicle], plan.samples, plan.seed, plan.scenarios,
                                  plan.fidelities, plan.table, plan.vehicle, plan.redesign)
                 for k, spec in enumerate(plan.specs))


@dataclass
class PendingPerformance:
    """Campaigns whose samples are submitted (:func:`submit_performance`), not yet collected."""

    plan: _Plan
    jobs: list[Job]


def submit_performance(vehicle: Vehicle | str, specs: Sequence[ControllerSpec | str], samples: int, graph: JobGraph,
                       scenarios: Sequence[Scenario | str] | None = None,
                       fidelities: Sequence[str] = DEFAULT_FIDELITIES, perturbation: Perturbation | str | None = None,
                       seed: int = 0, *, redesign: bool = False,
                       options: SimulationOptions = SimulationOptions()) -> PendingPerformance:
    """:func:`performance_campaigns`' samples submitted to ``graph`` (one job per perturbed vehicle);
    :func:`finish_performance` collects them into the same results."""
    plan = _plan(vehicle, specs, samples, scenarios, fidelities, perturbation, seed, redesign, options)
    return PendingPerformance(plan, [graph.submit(sample_job, job) for job in plan.jobs])


def finish_performance(pending: PendingPerformance) -> tuple[PerformanceMonteCarlo, ...]:
    """The campaigns of :func:`submit_performance`, one per spec (waiting for the samples)."""
    return _results(pending.plan, [j.result() for j in pending.jobs])


def _campaign_result(spec: ControllerSpec, results: list[PerformanceSample], samples: int, seed: int,
                     chosen: Sequence[Scenario], fidelities: tuple[str, ...], table: Perturbation,
                     vehicle: Vehicle, redesign: bool) -> PerformanceMonteCarlo:
    worst = max(results, key=lambda s: (s.failing_runs, s.peak_attitude_ratio, -s.index))
    names = tuple(s.name for s in chosen)
    return PerformanceMonteCarlo(spec=spec.name, samples=samples, seed=seed, scenarios=names,
                                 fidelities=fidelities, perturbation=table.summary(),
                                 distributions=_distributions(results, names, fidelities),
                                 pass_fraction=sum(s.passed for s in results) / samples, worst=worst,
                                 sample_results=tuple(results), vehicle=vehicle.name, redesign=redesign)


# -- text ----------------------------------------------------------------------------------

def format_performance(result: PerformanceMonteCarlo) -> str:
    """The campaign as aligned text: what was perturbed, the pass fraction, the worst sample
    and the table of :meth:`PerformanceMonteCarlo.rows`."""
    controller = "redesigned per sample" if result.redesign else "designed on the nominal vehicle"
    perturbed = ", ".join(f"{q} {d} {s:.3g}" for q, d, s in result.perturbation)
    w = result.worst
    lines = [f"Monte Carlo on performance: {result.spec} on {result.vehicle} ({controller}), {result.samples} samples, "
             f"seed {result.seed}",
             f"  perturbed (relative size): {perturbed}",
             f"  passed every run: {result.pass_fraction:.1%}",
             f"  worst sample #{w.index}: " + ", ".join(f"{q} = {v:.4g} {QUANTITIES[q].unit}".rstrip(" -")
                                                       for q, v in w.parameters)]
    lines += [f"    {f}" for f in w.failures[:5]] + ([f"    … {len(w.failures) - 5} more"] if len(w.failures) > 5 else [])
    rows = result.rows()
    widths = [max(len(r[k]) for r in rows) for k in range(len(rows[0]))]
    for r in rows:
        lines.append("  " + "  ".join(c.ljust(wd) if k < 4 else c.rjust(wd) for k, (c, wd) in
                                      enumerate(zip(r, widths))).rstrip())
    return "\n".join(lines)
