#!/usr/bin/env python
"""The README's headline table: vehicle × controller — the gust-tolerance envelope (worst direction
of a 1-cosine gust of 20 beats, linear fidelity, in U and m/s, with the criterion that fails just
beyond it) and the x step's overshoot and settling time under the default criteria.

Run ``PYTHONPATH=. python benchmarks/evidence_table.py [--vehicle V]… [--controller C]… [--workers N]``.
"""

from __future__ import annotations

import argparse
import time

from mavctl.controllers import bundled_specs, design_for
from mavctl.envelope import envelope
from mavctl.scenarios import load_scenarios
from mavctl.verify import verify

VEHICLES = ("fruit_fly", "hawkmoth", "bumblebee", "stalk_eyed_fly")


def row(vehicle: str, spec: str, workers: int, tolerance: float) -> str:
    c = design_for(vehicle, spec)
    start = time.perf_counter()
    env = envelope(c, families=("gust",), fidelities=("linear",), tolerance=tolerance, workers=workers)
    seconds = time.perf_counter() - start
    worst = env.worst("gust", "linear")
    step = next(s for s in load_scenarios() if s.name == "step_x")
    (run,) = verify(c, [step], ["linear"], margins=False).runs
    m = run.metrics
    return (f"| {vehicle.replace('_', ' ')} | {spec} | {worst.speed_U:.3f} U = {worst.speed_m_per_s:.3f} m/s "
            f"({worst.direction}, {worst.criterion}) | {m.overshoot:.1%} | {m.settling_beats:.0f} | {seconds:.0f} s |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vehicle", action="append", default=None)
    ap.add_argument("--controller", action="append", default=None)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--tolerance", type=float, default=0.02)
    a = ap.parse_args()
    print("| vehicle | controller | worst gust survived (20 beats, linear) | x step overshoot | x step settling [beats] | envelope time |")
    print("|---|---|---|---|---|---|")
    for v in a.vehicle or VEHICLES:
        for s in a.controller or bundled_specs():
            print(row(v, s, a.workers, a.tolerance), flush=True)


if __name__ == "__main__":
    main()
