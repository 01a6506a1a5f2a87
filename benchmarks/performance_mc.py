#!/usr/bin/env python
"""Monte Carlo on performance: what a sample costs, and the campaign's table.

First the cost of one sample, serially, at the linear fidelity and at linear + averaged
(median over ``--timing-samples`` samples of the default perturbation), against the baseline
measured in the same run: the same runs of the nominal controller on its own, already built
plant — the difference is the per-sample rebuild (strip model, trim, plant, simulators).
Then the campaign :func:`mavctl.performance.performance_monte_carlo` on ``--samples`` samples
with ``--workers`` processes, its wall-clock time and its table.

Run ``PYTHONPATH=. python benchmarks/performance_mc.py`` (``--help`` for the options); the
default is the fruit fly with LQR, 50 samples, the default scenarios and fidelities.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

from mavctl.closed_loop import simulate
from mavctl.controllers import design_for
from mavctl.metrics import compute_metrics, verdict
from mavctl.performance import DEFAULT_FIDELITIES, DEFAULT_SCENARIOS, format_performance, performance_monte_carlo
from mavctl.scenarios import load_scenarios


def _per_sample(plant: str, spec: str, fidelities: tuple[str, ...], samples: int) -> list[float]:
    """Seconds per sample of a serial campaign (between progress calls: the nominal design and
    the first sample are left out)."""
    stamps: list[float] = []

    def tick(done: int, total: int) -> None:
        stamps.append(time.perf_counter())

    performance_monte_carlo(plant, spec, samples=samples, fidelities=fidelities, workers=1, progress=tick)
    return [b - a for a, b in zip(stamps, stamps[1:])]


def _baseline(plant: str, spec: str, fidelities: tuple[str, ...], repeats: int = 3) -> float:
    """Seconds for the same runs on the nominal controller's own plant (simulators built once)."""
    controller = design_for(plant, spec)
    scenarios = [s for s in load_scenarios() if s.name in DEFAULT_SCENARIOS]
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        for s in scenarios:
            for f in fidelities:
                run = simulate(controller, s, f)
                verdict(compute_metrics(run, controller.plant), run)
        times.append(time.perf_counter() - start)
    return statistics.median(times[1:] if len(times) > 1 else times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plant", default="fruit_fly")
    ap.add_argument("--spec", default="lqr")
    ap.add_argument("--samples", type=int, default=50)
    ap.add_argument("--timing-samples", type=int, default=5)
    ap.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1))
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    for fidelities in (("linear",), DEFAULT_FIDELITIES):
        per = _per_sample(args.plant, args.spec, fidelities, args.timing_samples + 1)
        base = _baseline(args.plant, args.spec, fidelities)
        print(f"{'+'.join(fidelities):<16} per sample: median {statistics.median(per):.2f} s "
              f"(min {min(per):.2f}, max {max(per):.2f}; {len(per)} samples) — baseline, the same "
              f"{len(DEFAULT_SCENARIOS) * len(fidelities)} runs on the built nominal plant: {base:.2f} s")
    start = time.perf_counter()
    mc = performance_monte_carlo(args.plant, args.spec, samples=args.samples, seed=args.seed, workers=args.workers)
    print(f"\ncampaign: {args.samples} samples, {args.workers} workers, {time.perf_counter() - start:.1f} s wall-clock\n")
    print(format_performance(mc))


if __name__ == "__main__":
    main()
