#!/usr/bin/env python
"""The default scenarios one by one against together, for a linear law.

For one vehicle and one controller (default: LQR on the fruit fly), at each fidelity, the
default scenarios (``mavctl.scenarios.load_scenarios()``) are simulated one by one
(``mavctl.closed_loop.simulate``, as a report did) and together
(``mavctl.closed_loop_batch.simulate_many``: the law per scenario, one mapped CasADi call
or one matrix product per beat for all of them), interleaved round by round in this
process so both see the same machine load.  It prints the median wall and CPU time of each
over the rounds, the speed-up, and the largest state difference between the two (per
state scale; they must agree to round-off).  The one-beat maps are built before timing.

Run ``python benchmarks/batch_sim.py`` (``--help`` for the options).

Recorded run
------------
``--rounds 3``, fruit fly, LQR, the 12 default scenarios (3 400 beats in all), the 2-core
development machine shared with other jobs (load average 7.5); median s::

    fidelity     one by one (CPU, wall)   together (CPU, wall)   speed-up (CPU)   largest difference
    linear            0.22   0.69              0.10   0.30             2.27           7.3e-16
    averaged          0.48   1.66              0.32   1.02             1.49           2.5e-15
    resolved          0.75   2.29              0.60   1.80             1.25           2.0e-15

What is saved is the per-beat Python of the loop and the law (≈ 65 µs a scenario-beat one
by one); the beat's own arithmetic (one mapped call runs each column's instructions as a
single call does) stays, which is most of a resolved beat.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

FIDELITIES = ("linear", "averaged", "resolved")


def _timed(fn):
    c, w = time.process_time(), time.perf_counter()
    out = fn()
    return out, time.process_time() - c, time.perf_counter() - w


def main(argv=None) -> int:
    import numpy as np

    from mavctl.closed_loop import simulate
    from mavctl.closed_loop_batch import simulate_many
    from mavctl.controllers import design_for
    from mavctl.scales import state_scales
    from mavctl.scenarios import load_scenarios
    from mavctl.simulators import stepper

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--vehicle", default="fruit_fly", help="a bundled vehicle")
    ap.add_argument("--controller", default="lqr", help="a bundled linear spec (lqr, pole_placement)")
    ap.add_argument("--rounds", type=int, default=3, help="interleaved rounds")
    args = ap.parse_args(argv)
    c = design_for(args.vehicle, args.controller)
    scenarios = load_scenarios()
    scales = state_scales(c.plant.vehicle, c.plant.flap_frequency)
    print(f"{args.vehicle}, {args.controller}, {len(scenarios)} scenarios ({sum(s.beats for s in scenarios)} beats); "
          f"median over {args.rounds} rounds; load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    print(f"{'fidelity':10s} {'one by one':>17s} {'together':>17s} {'speed-up':>9s} {'difference':>11s}")
    print(f"{'':10s} {'CPU s':>8s} {'wall s':>8s} {'CPU s':>8s} {'wall s':>8s} {'(CPU)':>9s} {'(per scale)':>11s}")
    for fidelity in FIDELITIES:
        stepper(c.plant, fidelity)
        simulate_many(c, scenarios[:2], fidelity)          # build the maps outside the timing
        one_cpu, one_wall, many_cpu, many_wall, diff = [], [], [], [], 0.0
        for _ in range(args.rounds):
            one, cpu, wall = _timed(lambda: [simulate(c, s, fidelity) for s in scenarios])
            one_cpu.append(cpu)
            one_wall.append(wall)
            many, cpu, wall = _timed(lambda: simulate_many(c, scenarios, fidelity))
            many_cpu.append(cpu)
            many_wall.append(wall)
            for a, b in zip(one, many):
                d = np.abs(np.nan_to_num(a.x) - np.nan_to_num(b.x)) / scales
                diff = max(diff, float(d.max()))
        med = lambda xs: sorted(xs)[len(xs) // 2]  # noqa: E731
        print(f"{fidelity:10s} {med(one_cpu):8.2f} {med(one_wall):8.2f} {med(many_cpu):8.2f} {med(many_wall):8.2f} "
              f"{med(one_cpu) / med(many_cpu):9.2f} {diff:11.1e}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
