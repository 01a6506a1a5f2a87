#!/usr/bin/env python
"""Can the LQR family (lqr, mpc, nmpc) use a smaller Bryson position weight?

For each position weight (× R), vehicle and controller: ``mavctl.verify.verify`` of the default
scenarios with full-state feedback at the requested fidelities, and (lqr, mpc) on the Kalman
estimate of the default sensor set (``mavctl.output_feedback.output_feedback(law, sensors,
seed)``) at the linear and averaged fidelities; the loop margins (``mavctl.margins.loop_margins``)
of the state-feedback law. The spec's weights are replaced in memory (``dataclasses.replace``),
no file is written. Prints one line per (position, vehicle, controller, feedback): the runs
passed, every failure (scenario, fidelity, criterion, value, limit), the worst overshoot and
the worst settling (the steady-wind step, with its own 250-beat limit, apart).

Run sequentially (the machine is shared), NMPC at the resolved fidelity last and only for the
candidate value::

    PYTHONPATH=. python benchmarks/retune_position.py --position 0.7 --position 0.5
    PYTHONPATH=. python benchmarks/retune_position.py --position 0.5 --controller nmpc --fidelity resolved --no-estimate
    PYTHONPATH=. python benchmarks/retune_position.py --readme-tables --position 0.6   # the README's weight-dependent tables
    PYTHONPATH=. python benchmarks/retune_position.py --position 0.6 --no-full-state --no-margins --seed 3  # another seed
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import time

from mavctl.controllers import design_for
from mavctl.controllers.spec import load_spec
from mavctl.margins import loop_margins
from mavctl.output_feedback import output_feedback
from mavctl.scenarios import load_scenarios
from mavctl.sensors import load_sensors
from mavctl.verify import verify

VEHICLES = ("fruit_fly", "hawkmoth", "stalk_eyed_fly", "bumblebee")
CONTROLLERS = ("lqr", "mpc", "nmpc")
ESTIMATE_CONTROLLERS = ("lqr", "mpc")
ESTIMATE_FIDELITIES = ("linear", "averaged")
WIND_STEP = "wind_step_head_on"


def spec_with_position(name: str, position: float):
    spec = load_spec(name)
    return dataclasses.replace(spec, weights=dataclasses.replace(spec.weights, position=position))


def summary(result, position: float, vehicle: str, controller: str, feedback: str, seconds: float) -> dict:
    runs = result.runs
    failures = [{"scenario": r.scenario, "fidelity": r.fidelity, "criterion": f.criterion, "value": f.value,
                 "limit": f.limit} for r in runs for f in r.failures]
    steps = [r for r in runs if r.metrics.overshoot is not None]
    worst_os = max(steps, key=lambda r: r.metrics.overshoot, default=None)
    settled = [r for r in runs if r.scenario != WIND_STEP and r.metrics.settling_beats is not None]
    worst_st = max(settled, key=lambda r: r.metrics.settling_beats, default=None)   # turbulence: never settles
    wind = [r.metrics.settling_beats for r in runs if r.scenario == WIND_STEP]
    return {"position": position, "vehicle": vehicle, "controller": controller, "feedback": feedback,
            "fidelities": sorted({r.fidelity for r in runs}), "passed": sum(r.passed for r in runs),
            "runs": len(runs), "failures": failures,
            "worst_overshoot": None if worst_os is None else
            (worst_os.metrics.overshoot, worst_os.scenario, worst_os.fidelity),
            "worst_settling": None if worst_st is None else
            (worst_st.metrics.settling_beats, worst_st.scenario, worst_st.fidelity),
            "wind_step_settling": max((w for w in wind if w is not None), default=None),
            "seconds": seconds}


def line(s: dict) -> str:
    fails = "; ".join(f"{f['scenario']}/{f['fidelity']} {f['criterion']} "
                      f"{'never' if f['value'] is None else format(f['value'], '.4g')} > {f['limit']:.4g}"
                      for f in s["failures"]) or "-"
    os_ = s["worst_overshoot"]
    st = s["worst_settling"]
    os_text = "-" if os_ is None else f"{os_[0]:.1%} ({os_[1]}, {os_[2]})"
    st_text = "-" if st is None else f"{st[0]} ({st[1]}, {st[2]})"
    return (f"| {s['position']} | {s['vehicle']} | {s['controller']} | {s['feedback']} | {','.join(s['fidelities'])} "
            f"| {s['passed']}/{s['runs']} | {fails} | {os_text} | {st_text} | {s['wind_step_settling']} "
            f"| {s['seconds']:.0f} s |")


def margins_line(position: float, vehicle: str, controller: str, c) -> tuple[str, dict]:
    m = loop_margins(c)
    loops = {name: (lm.gain_reduction_margin, lm.gain_margin, lm.phase_margin_deg) for name, lm in m.loops.items()}
    text = (f"| {position} | {vehicle} | {controller} | margins | disk {m.disk_margin:.3f} "
            f"(gain ×{m.disk_gain_margin:.2f}, phase {m.disk_phase_margin:.1f}°) | "
            + ", ".join(f"{n}: [{lo:.2f}, {hi:.3g}] {ph:.0f}°" for n, (lo, hi, ph) in loops.items()) + " |")
    return text, {"position": position, "vehicle": vehicle, "controller": controller, "disk_margin": m.disk_margin,
                  "disk_gain_margin": m.disk_gain_margin, "disk_phase_margin": m.disk_phase_margin, "loops": loops}


def readme_tables(position: float, vehicles, controllers, scenarios, sensors, seed: int) -> None:
    """The README's tables that depend on the weights: "Default criteria" (linear fidelity: the x
    step's overshoot / settling, the worst settling but the wind step's, the wind step's settling)
    and "Sensors, estimator and actuators" (averaged fidelity, full state / LQG: the x step's
    settling, the head-on gust's and the turbulence's peak attitude)."""
    by_name = {s.name: s for s in scenarios}
    print(f"\nposition {position} R, linear: | vehicle | controller | x step overshoot / settling | "
          "worst settling but the wind step | wind step settling |")
    for vehicle in vehicles:
        for name in controllers:
            runs = {r.scenario: r.metrics for r in
                    verify(design_for(vehicle, spec_with_position(name, position)), scenarios, ("linear",),
                           margins=False).runs}
            worst = max((n for n in runs if n != WIND_STEP and runs[n].settling_beats is not None),
                        key=lambda n: runs[n].settling_beats)
            print(f"| {vehicle.replace('_', ' ')} | {name} | {runs['step_x'].overshoot:.1%} / "
                  f"{runs['step_x'].settling_beats:.0f} | {runs[worst].settling_beats:.0f} ({worst}) | "
                  f"{runs[WIND_STEP].settling_beats:.0f} |", flush=True)
    print(f"\nposition {position} R, averaged, full state / LQG (seed {seed}): | vehicle | step_x settling [beats] "
          "| gust_head_on peak attitude | turbulence peak attitude |")
    chosen = [by_name[n] for n in ("step_x", "gust_head_on", "turbulence")]
    for vehicle in vehicles:
        c = design_for(vehicle, spec_with_position("lqr", position))
        full, lqg = ({r.scenario: r.metrics for r in verify(law, chosen, ("averaged",), margins=False).runs}
                     for law in (c, output_feedback(c, sensors, seed=seed)))
        print(f"| {vehicle} | {full['step_x'].settling_beats:.0f} / {lqg['step_x'].settling_beats:.0f} | "
              + " | ".join(f"{math.degrees(full[n].peak_attitude):.2f}° / {math.degrees(lqg[n].peak_attitude):.2f}°"
                           for n in ("gust_head_on", "turbulence")) + " |", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--position", action="append", type=float, default=None, help="× R (default 0.7, 0.6, 0.5)")
    ap.add_argument("--vehicle", action="append", default=None)
    ap.add_argument("--controller", action="append", default=None)
    ap.add_argument("--fidelity", action="append", default=None, help="full-state fidelities (default all three)")
    ap.add_argument("--no-estimate", action="store_true", help="skip the runs on the Kalman estimate")
    ap.add_argument("--no-full-state", action="store_true", help="skip the full-state runs")
    ap.add_argument("--no-margins", action="store_true")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--log", default=None, help="append one JSON object per line to this file")
    ap.add_argument("--readme-tables", action="store_true", help="only the README's weight-dependent tables")
    a = ap.parse_args()
    scenarios = load_scenarios()
    sensors = load_sensors(None)
    if a.readme_tables:
        for position in a.position or (0.7, 0.5):
            readme_tables(position, a.vehicle or VEHICLES, a.controller or CONTROLLERS, scenarios, sensors, a.seed)
        return
    fidelities = tuple(a.fidelity or ("linear", "averaged", "resolved"))
    log = open(a.log, "a") if a.log else None
    print("| position [R] | vehicle | controller | feedback | fidelities | passed | failures | worst overshoot "
          "| worst settling [beats] | wind step settling | time |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for position in a.position or (0.7, 0.6, 0.5):
        for vehicle in a.vehicle or VEHICLES:
            for name in a.controller or CONTROLLERS:
                c = design_for(vehicle, spec_with_position(name, position))
                jobs = []
                if not a.no_full_state:
                    jobs.append(("full", c, fidelities))
                if not a.no_estimate and name in ESTIMATE_CONTROLLERS:
                    est = tuple(f for f in fidelities if f in ESTIMATE_FIDELITIES)
                    if est:
                        jobs.append(("estimate", output_feedback(c, sensors, seed=a.seed), est))
                for feedback, law, fids in jobs:
                    start = time.perf_counter()
                    result = verify(law, scenarios, fids, margins=False)
                    s = summary(result, position, vehicle, name, feedback, time.perf_counter() - start)
                    print(line(s), flush=True)
                    if log:
                        print(json.dumps(s), file=log, flush=True)
                if not a.no_margins:
                    text, m = margins_line(position, vehicle, name, c)
                    print(text, flush=True)
                    if log:
                        print(json.dumps({"margins": m}), file=log, flush=True)
    if log:
        log.close()


if __name__ == "__main__":
    main()
