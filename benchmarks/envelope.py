#!/usr/bin/env python
"""Gust-tolerance envelopes of the bundled controllers, and what they cost.

For each vehicle and controller spec given, :func:`mavctl.envelope.envelope` at the
linear fidelity (``--fidelity`` to change), serially and then with ``--workers``
processes (which must give the same points — checked here), and prints the headline
comparison: the worst-direction 1-cosine gust at 20 beats, the worst wind step and the
turbulence intensity survived, in U and m/s, with the criterion that fails just beyond,
and the wall-clock time and number of closed-loop runs of each search.

Run ``PYTHONPATH=. python benchmarks/envelope.py`` (``--help`` for the options); the
default is the fruit fly with the LQR and pole-placement specs, families gust,
wind_step and turbulence (add ``--family gust_curve`` for the envelope curve).
"""

from __future__ import annotations

import argparse
import os
import time

from mavctl.controllers import design_for
from mavctl.envelope import FAMILIES, envelope


def _row(vehicle: str, spec: str, env, seconds: float, runs: int) -> str:
    cells = []
    for family in ("gust", "wind_step", "turbulence"):
        pts = env.select(family)
        if pts:
            p = env.worst(family)
            cells.append(f"{p.speed_U:8.4g} U {p.speed_m_per_s:7.4g} m/s {p.direction:>5} ({p.criterion or '-'})")
    return f"{vehicle:<15} {spec:<15} {seconds:7.1f} s {runs:5d}  " + " | ".join(cells)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plant", action="append", default=None, help="vehicle (repeatable; default fruit_fly)")
    ap.add_argument("--spec", action="append", default=None, help="controller spec (repeatable; default lqr, "
                                                                   "pole_placement)")
    ap.add_argument("--family", action="append", default=None, choices=FAMILIES,
                    help="families (repeatable; default gust, wind_step, turbulence)")
    ap.add_argument("--fidelity", default="linear")
    ap.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1))
    ap.add_argument("--tolerance", type=float, default=0.02)
    args = ap.parse_args()
    families = args.family or ("gust", "wind_step", "turbulence")
    print(f"{'vehicle':<15} {'controller':<15} {'time':>9} {'runs':>5}  worst gust (20 beats) | worst wind step | "
          "turbulence")
    for vehicle in args.plant or ["fruit_fly"]:
        for spec in args.spec or ["lqr", "pole_placement"]:
            controller = design_for(vehicle, spec)
            start = time.perf_counter()
            env = envelope(controller, families, (args.fidelity,), tolerance=args.tolerance)
            serial = time.perf_counter() - start
            print(_row(vehicle, spec, env, serial, sum(p.runs for p in env.points)))
            if args.workers > 1:
                start = time.perf_counter()
                par = envelope(controller, families, (args.fidelity,), tolerance=args.tolerance, workers=args.workers)
                same = "same points" if par.to_dict() == env.to_dict() else "DIFFERENT POINTS"
                print(f"{'':<31} {time.perf_counter() - start:7.1f} s with {args.workers} workers ({same})")


if __name__ == "__main__":
    main()
