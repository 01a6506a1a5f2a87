"""What output feedback costs: full-state feedback against the same law on the estimate, per vehicle.

    PYTHONPATH=. python benchmarks/output_feedback.py [--fidelity averaged] [--estimator kalman]

For each bundled vehicle, the LQR of controllers/lqg.toml's weights on the full state and as the lqg
spec (on the Kalman estimate of the default sensors), and the MPC of controllers/mpc.toml with the same
weights on the full state and on the estimate; per pair: the step_x settling time [wingbeats], the peak
attitude in gust_head_on [deg] and the RMS position error in the turbulence scenario [× R], seed 0.
Prints a Markdown table (full state / on the estimate), quoted in the README.
"""

from __future__ import annotations

import argparse
import dataclasses

import numpy as np

from mavctl.closed_loop import simulate
from mavctl.controllers import design_for, load_spec
from mavctl.controllers.spec import ESTIMATORS
from mavctl.metrics import compute_metrics
from mavctl.output_feedback import output_feedback
from mavctl.scenarios import load_scenarios
from mavctl.sensors import load_sensors
from mavctl.signals import FIDELITIES, STATE_INDEX

VEHICLES = ("fruit_fly", "hawkmoth", "stalk_eyed_fly", "bumblebee")
_POS = [STATE_INDEX[s] for s in ("x", "y", "z")]


def _row(law, scenarios, fidelity):
    plant = law.plant
    step = compute_metrics(simulate(law, scenarios["step_x"], fidelity), plant).settling_beats
    gust = compute_metrics(simulate(law, scenarios["gust_head_on"], fidelity), plant).peak_attitude
    run = simulate(law, scenarios["turbulence"], fidelity)
    rms = float(np.sqrt(np.nanmean(np.sum(run.x_mean[:, _POS] ** 2, axis=1)))) / plant.vehicle.wing_length
    return step, np.degrees(gust), rms


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fidelity", default="averaged", choices=FIDELITIES)
    parser.add_argument("--estimator", default="kalman", choices=ESTIMATORS)
    args = parser.parse_args()
    scenarios = {s.name: s for s in load_scenarios()}
    sensors = load_sensors()
    lqg = load_spec("lqg")
    specs = {"LQR / LQG": dataclasses.replace(lqg, type="lqr", estimator=None),
             "MPC / MPC on the estimate": dataclasses.replace(load_spec("mpc"), weights=lqg.weights)}
    print(f"{args.fidelity} fidelity, {args.estimator} estimator, default sensors, seed 0 (full state / on the estimate)\n")
    print("| vehicle | law | step_x settling [beats] | gust_head_on peak attitude [deg] | turbulence RMS position [R] |")
    print("| --- | --- | --- | --- | --- |")
    for vehicle in VEHICLES:
        for label, spec in specs.items():
            law = design_for(vehicle, spec)
            full = _row(law, scenarios, args.fidelity)
            est = _row(output_feedback(law, sensors, estimator=args.estimator), scenarios, args.fidelity)
            print(f"| {vehicle} | {label} | {full[0]:.0f} / {est[0]:.0f} | {full[1]:.2f} / {est[1]:.2f} | "
                  f"{full[2]:.3f} / {est[2]:.3f} |", flush=True)


if __name__ == "__main__":
    main()
