#!/usr/bin/env python
"""Cost of one closed-loop wingbeat: the averaged against the wingbeat-resolved model.

For each vehicle, the one-beat map of each nonlinear fidelity
(``mavctl.simulators.stepper(plant, fidelity)``, what ``simulate`` calls once per beat:
the kinematic parameters from the input, the CasADi call, the conversions) is timed from a
perturbed state (0.05 U / 0.05 rad, a small input), and its build time is taken for the
first plant of a vehicle and for a second plant of the same vehicle (one plant per
controller, as a report builds them).

The same measurement runs, in the same run and interleaved round by round, on the tree
given by ``--baseline`` (default /work/main: the code before the speed work) in a child
process with ``PYTHONPATH`` set to it, so both see the same machine load.  Per beat the
script prints the median over the rounds of the median CPU time (``time.process_time``:
CasADi runs in one thread, so this is what a busy core pays; the wall time is printed
beside it) in µs, and the averaged ÷ resolved ratio.

Run ``python benchmarks/averaged.py`` (``--help`` for the options).

Recorded run
------------
``--rounds 5`` (5 timed loops of 100 beats a round), the 2-core development machine shared
with other jobs (load average 5.2); CPU µs per beat (median of the rounds' medians),
averaged / resolved, ``/work/main`` (12 averaging nodes) against this tree (7, defect-
corrected), and the steppers' own Python per call (µs, averaged / resolved)::

    vehicle          before: avg   res  ratio  python     after: avg   res  ratio  python
    fruit_fly                 89   129   0.69  3.60/3.81          54   129   0.42  3.08/3.29
    hawkmoth                 165   131   1.26  3.63/3.75         100   134   0.74  3.10/3.32
    stalk_eyed_fly            91   131   0.69  3.67/3.74          55   130   0.42  3.08/3.26
    bumblebee                 89   131   0.68  3.65/3.86          54   127   0.43  3.10/3.27

After ÷ before: the averaged beat 0.61 on every vehicle, the resolved one 0.96–1.03 (its
0.5 µs less Python is within the noise of its 130 µs).  Build of the first plant's averaged
beat: 1.2–2.1 s → 0.7–1.1 s (a second plant of the vehicle shares it: 0.00 s).

What changed: 7 averaging nodes per half-stroke instead of 12
(``mavctl.simulators.AVERAGED_POINTS_PER_HALFSTROKE`` has the study: within the 1%
convergence tolerance of 48 nodes on every bundled vehicle, worst 4.0e-3, the hawkmoth; the
stalk-eyed fly from 0.05 U / 0.05 rad, as from 0.1 it tumbles), with
a defect correction that keeps the trim the fidelity's equilibrium (ẋ less the coarse
average's error at the trim, ``mavctl.dynamics.hover_defect``: the hover drifts ≤ 3e-16 of the
state scales a beat, against 8e-6 uncorrected): 30 600 → 18 100 instructions for the fruit
fly's beat.  The steppers' Python per call (the "python" column: the CasADi call replaced by
a no-op) lost a temporary or two and ``mixer @ u`` (``ndarray.dot`` costs half on these small
arrays, with the same values); what is left is the copies in and out of the buffers, the
parameter vector and the beat mean, ≈ 3 µs of the averaged beat's 54.
Earlier: ``casadi.cse`` of the beat graph (the state-independent kinematics of the nodes once
a beat, not once per RK4 stage), and both steppers calling CasADi through numpy buffers
(``Function.buffer``; a DM per call cost ≈ 50 µs).

Why not ≤ ¼: a beat evaluates (RK4 stages) × (2 half-strokes × nodes) × 2 wings × 4 strips
strip terms — 4 × 14 × 8 = 448 for the fruit fly, 896 for the hawkmoth (2 steps) — against
the resolved model's 72 × 8 = 576, at about the same cost per strip term (≈ 33
instructions: atan2, sin, cos, sqrt and the arithmetic, all depending on the airspeed).
Only 15% of the averaged wrench is state-independent (what ``cse`` can share), 6 nodes
fail the tolerance, and the cheaper integrations tried fail it too: RK2 and RK3 with one
step, the wrench at a predicted mid-beat airspeed, linear about it with the hover Jacobian
(3.6e-3 against 3.1e-4 of the fine reference for the fruit fly, 4e-2 for the hawkmoth), an
exponential integrator (ETD2RK on the hover A: 0.10 fruit fly, 0.60 hawkmoth; ETD1 0.56 and
2.2), fewer strips on the chord's own Gauss rule (exact hover moments): two give the hawkmoth
1.1e-2 at 8 nodes, three 8.8e-3 (fruit fly 2.3e-3: a 25% saving, too close to the tolerance
to take).  CasADi's JIT (C through gcc -O1) runs the fruit fly's averaged beat 2.4× faster
with the same bits but takes 16 s to compile per process, so it is not used.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parents[1]
VEHICLES = ("fruit_fly", "hawkmoth", "stalk_eyed_fly", "bumblebee")


def python_overhead(step, x, u, wind, repeats: int, calls: int) -> float:
    """Median CPU per call [s] of ``step`` with its CasADi evaluation replaced by a no-op (the
    trigger of its ``simulators.NumericCall`` buffers): the stepper's own Python; NaN where the
    tree has no such buffers."""
    import numpy as np

    local = getattr(getattr(step, "_call", None), "_local", None)
    saved = getattr(local, "b", None)
    if saved is None:
        return float("nan")
    local.b = (saved[0], saved[1], lambda: None, *saved[3:])
    try:
        cpu = []
        for _ in range(repeats):
            c = time.process_time()
            for _ in range(10 * calls):
                step(x, u, wind)
            cpu.append((time.process_time() - c) / (10 * calls))
        return float(np.median(cpu))
    finally:
        local.b = saved


def measure(vehicles: list[str], repeats: int, calls: int) -> dict:
    """In this process: per vehicle and fidelity, build times and per-beat CPU/wall medians [s]."""
    import numpy as np

    from mavctl import simulators as sim
    from mavctl.controllers import design_for
    from mavctl.scales import state_scales

    out = {}
    for name in vehicles:
        first, second = design_for(name, "lqr").plant, design_for(name, "pole_placement").plant
        x = 0.05 * state_scales(first.vehicle, first.flap_frequency)
        x[8:] = 0.0
        u = 0.01 * (first.limits.upper - first.limits.lower)
        wind = np.zeros(3)
        for fidelity in ("averaged", "resolved"):
            t = time.perf_counter()
            step = sim.stepper(first, fidelity)
            build_first = time.perf_counter() - t
            t = time.perf_counter()
            sim.stepper(second, fidelity)
            build_second = time.perf_counter() - t
            step(x, u, wind)
            cpu, wall = [], []
            for _ in range(repeats):
                c, w = time.process_time(), time.perf_counter()
                for _ in range(calls):
                    step(x, u, wind)
                cpu.append((time.process_time() - c) / calls)
                wall.append((time.perf_counter() - w) / calls)
            out[f"{name}/{fidelity}"] = {"cpu": float(np.median(cpu)), "wall": float(np.median(wall)),
                                         "build_first": build_first, "build_second": build_second,
                                         "python": python_overhead(step, x, u, wind, repeats, calls)}
    return out


def run_tree(tree: Path, vehicles: list[str], repeats: int, calls: int) -> dict:
    env = {**os.environ, "PYTHONPATH": str(tree)}
    code = (f"import json, sys; sys.path.insert(0, {str(HERE / 'benchmarks')!r}); import averaged; "
            f"print(json.dumps(averaged.measure({vehicles!r}, {repeats}, {calls})))")
    res = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, cwd=tree)
    if res.returncode != 0:
        raise SystemExit(f"{tree}: {res.stderr.strip().splitlines()[-1] if res.stderr.strip() else res.returncode}")
    return json.loads(res.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--baseline", default="/work/main", help="tree to compare against (PYTHONPATH)")
    ap.add_argument("--vehicles", default=",".join(VEHICLES), help="comma-separated bundled vehicles")
    ap.add_argument("--rounds", type=int, default=3, help="interleaved rounds per tree")
    ap.add_argument("--repeats", type=int, default=5, help="timed loops per round")
    ap.add_argument("--calls", type=int, default=100, help="beats per timed loop")
    args = ap.parse_args(argv)
    vehicles = args.vehicles.split(",")
    trees = {"before": Path(args.baseline), "after": HERE}
    results: dict[str, list[dict]] = {k: [] for k in trees}
    for _ in range(args.rounds):
        for label, tree in trees.items():
            results[label].append(run_tree(tree, vehicles, args.repeats, args.calls))
    median = lambda xs: sorted(xs)[len(xs) // 2]  # noqa: E731
    print(f"one-beat map per beat, median over {args.rounds} rounds (load average {os.getloadavg()[0]:.1f} "
          f"on {os.cpu_count()} cores; a shared machine)")
    print(f"{'vehicle':16s} {'tree':7s} {'averaged µs':>12s} {'resolved µs':>12s} {'ratio':>6s} "
          f"{'(wall a/r µs)':>15s}  {'python a/r µs':>14s}  {'build 1st a/r s':>16s}  {'build 2nd a/r s':>16s}")
    cpu = {}
    for name in vehicles:
        for label in trees:
            get = lambda fid, key: median([r[f"{name}/{fid}"].get(key, float("nan"))  # noqa: E731
                                           for r in results[label]])
            a, r = cpu[name, label] = get("averaged", "cpu"), get("resolved", "cpu")
            print(f"{name:16s} {label:7s} {a * 1e6:12.0f} {r * 1e6:12.0f} {a / r:6.2f} "
                  f"{get('averaged', 'wall') * 1e6:7.0f}/{get('resolved', 'wall') * 1e6:<7.0f}  "
                  f"{get('averaged', 'python') * 1e6:6.2f}/{get('resolved', 'python') * 1e6:<7.2f}  "
                  f"{get('averaged', 'build_first'):7.2f}/{get('resolved', 'build_first'):<8.2f}  "
                  f"{get('averaged', 'build_second'):7.2f}/{get('resolved', 'build_second'):<8.2f}")
    print("after ÷ before, CPU per beat:")
    for name in vehicles:
        (a0, r0), (a1, r1) = cpu[name, "before"], cpu[name, "after"]
        print(f"{name:16s} averaged {a1 / a0:5.2f}   resolved {r1 / r0:5.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
