#!/usr/bin/env python
"""The envelope search: bisection against the guided search, runs per point and wall time, same run.

For each vehicle and controller spec given, :func:`mavctl.envelope.envelope` of the default report
(family ``gust_curve``: 6 directions × 5 durations, whose 20-beat points are the ``gust`` family; the
linear fidelity; tolerance 2%) searched with ``search="bisect"`` (double or halve from the template's
size, then bisect) and ``search="guided"`` (probe where the runs' ratios of value ÷ limit predict the
boundary; :mod:`mavctl.envelope_search`), one after the other, serially (``--workers`` to use a pool).
Prints per controller: the closed-loop runs (total, and per point: median and largest), the wall
time, and how far apart the two envelopes are (largest relative difference of a point's speed_U,
which must be within the tolerance: both are verified brackets of the same boundary) and whether
every failing criterion agrees.  ``--family`` adds families (``gust``, ``wind_step``,
``turbulence``: the 40 points of the whole envelope).

Run ``PYTHONPATH=. python benchmarks/envelope.py`` (``--help`` for the options); the default is the
fruit fly with lqr, pole_placement and nmpc.  Measured on the 2-core machine, shared with other
jobs (load ~4.5: the times are loose; the run counts are exact), the default report's 30 points,
serially, bisection and guided in the same run:

==============  ================================  ================================  =====================
controller      bisect                            guided                            envelopes
==============  ================================  ================================  =====================
lqr             270 runs (median 9, max 11), 7.1 s  122 runs (median 3, max 6), 2.9 s  within 1.40%, 30/30
pole_placement  286 runs (median 10, max 11), 10.0 s 152 runs (median 5, max 9), 9.0 s within 1.73%, 30/30
nmpc            255 runs (median 8, max 10), 153 s  126 runs (median 3, max 6), 45 s   within 1.84%, 30/30
==============  ================================  ================================  =====================

("30/30": the same failing criterion at every point.)  The NMPC's time falls more than its runs:
bisection's doubling probes large gusts, where the NMPC's bounds are active and its steps slowest.
"""

from __future__ import annotations

import argparse
import statistics
import time

from mavctl.controllers import design_for
from mavctl.envelope import FAMILIES, envelope


def _compare(vehicle: str, spec: str, families: tuple[str, ...], workers: int, tolerance: float) -> list[str]:
    controller = design_for(vehicle, spec)
    envs, rows = {}, []
    for method in ("bisect", "guided"):
        start = time.perf_counter()
        envs[method] = envelope(controller, families, ("linear",), tolerance=tolerance, workers=workers,
                                search=method)
        seconds = time.perf_counter() - start
        runs = [p.runs for p in envs[method].points]
        rows.append(f"{vehicle:<10} {spec:<15} {method:<7} {len(runs):4d} points {sum(runs):5d} runs "
                    f"(median {statistics.median(runs):g}, max {max(runs)} a point) {seconds:7.1f} s")
    pairs = list(zip(envs["bisect"].points, envs["guided"].points))
    diff = max(abs(a.speed_U - b.speed_U) / max(a.speed_U, b.speed_U, 1e-300) for a, b in pairs)
    same = sum(a.criterion == b.criterion for a, b in pairs)
    rows.append(f"{'':<26} envelopes within {diff:.2%} (tolerance {tolerance:.0%}); the same failing criterion "
                f"at {same}/{len(pairs)} points")
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plant", action="append", default=None, help="vehicle (repeatable; default fruit_fly)")
    ap.add_argument("--spec", action="append", default=None,
                    help="controller spec (repeatable; default lqr, pole_placement, nmpc)")
    ap.add_argument("--family", action="append", default=None, choices=FAMILIES,
                    help="families (repeatable; default gust_curve, the report's)")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--tolerance", type=float, default=0.02)
    args = ap.parse_args()
    families = tuple(args.family or ("gust_curve",))
    for vehicle in args.plant or ["fruit_fly"]:
        for spec in args.spec or ["lqr", "pole_placement", "nmpc"]:
            for row in _compare(vehicle, spec, families, args.workers, args.tolerance):
                print(row, flush=True)


if __name__ == "__main__":
    main()
