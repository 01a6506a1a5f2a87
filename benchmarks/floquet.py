#!/usr/bin/env python
"""Periodic hover trim and Floquet analysis of the bundled vehicles: the README's tables.

For each vehicle this prints

1. the periodic trim (trim variable, Δ from the averaged trim, scaled residual, in-beat
   peak-to-peak of u, w, q, θ_b);
2. per mode: averaged λ/n (cycle-averaged strip model), Floquet exponent λ/n, |λ|/n,
   relative difference and verdict;
3. convergence in the in-beat RK4 steps (18 → 36 → 72): the largest relative change of
   an exponent;
4. the period-compression limit: the largest gap |λ_floquet − λ_avg| [1/s] with the
   wingbeat k times faster at the same mean dynamics, and k·gap (→ constant: 1/k);
5. drift of a 400-beat resolved hover from the orbit: open loop (beats until the state
   leaves 1e-6 U: the orbit is unstable) and held by a discrete LQR on the Floquet plant
   (stroke amplitude, differential and offset; see tests/test_periodic.py);
6. the jump of the one-beat map when the split cycle leaves 0.5 by 1e-15.

Run ``python benchmarks/floquet.py [species ...]``.
"""

from __future__ import annotations

import sys
import time

import numpy as np
import scipy.linalg

from mavctl import floquet as fq
from mavctl import periodic as per
from mavctl.plant import build_plant, kinematic_parameters
from mavctl.scales import state_scales
from mavctl.signals import STATE_INDEX as I
from mavctl.vehicle import bundled_vehicles

STEPS = (18, 36, 72)
FACTORS = (1, 2, 4, 8, 16)
HOLD_INPUTS = ("stroke_amplitude", "stroke_amplitude_differential", "stroke_offset")


def c(z: complex) -> str:
    return f"{z.real:+.4f}{z.imag:+.4f}j" if z.imag else f"{z.real:+.4f}        "


def hold_gain(plant, pt):
    keep = [i for i in range(12) if i != I["psi_b"]]
    Phi, G, _ = fq.floquet_plant(plant, HOLD_INPUTS, periodic=pt)
    Phi, G = Phi[np.ix_(keep, keep)], G[keep]
    cols = [plant.inputs.index(u) for u in HOLD_INPUTS]
    Q = np.diag(1 / state_scales(plant.vehicle, plant.flap_frequency)[keep] ** 2)
    R = np.diag(1 / (plant.limits.upper - plant.limits.lower)[cols] ** 2)
    X = scipy.linalg.solve_discrete_are(Phi, G, Q, R)
    K = np.zeros((len(plant.inputs), 12))
    K[np.ix_(cols, keep)] = np.linalg.solve(R + G.T @ X @ G, G.T @ X @ Phi)
    return K


def drift(plant, pt, K, beats=400):
    """(worst |ν − ν0|/U, worst beat-mean |velocity|/U, beats within 1e-6 U)."""
    d = per.resolved_dynamics(plant, pt.steps_per_beat)
    U, x0 = plant.vehicle.mean_flapping_speed, pt.orbit_state
    x, worst, worst_mean, within = x0.copy(), 0.0, 0.0, beats
    for k in range(beats):
        x1 = np.array(d.beat(x, kinematic_parameters(pt.params, plant.inputs, -K @ (x - x0)), np.zeros(3))[0]).ravel()
        worst_mean = max(worst_mean, np.max(np.abs(x1[9:12] - x[9:12])) * pt.flap_frequency / U)
        worst = max(worst, np.max(np.abs(x1[:3] - x0[:3])) / U)
        if max(worst, worst_mean) > 1e-6 and within == beats:
            within = k
        if not np.all(np.isfinite(x1)) or worst > 1:
            break
        x = x1
    return worst, worst_mean, within


def split_cycle_jump(plant, pt) -> float:
    d = per.resolved_dynamics(plant, pt.steps_per_beat)
    s = state_scales(plant.vehicle, plant.flap_frequency)
    s[9:] = plant.vehicle.wing_length
    u = np.zeros(len(plant.inputs))
    u[plant.inputs.index("split_cycle_differential")] = 1e-15
    f = lambda du: np.array(d.beat(pt.orbit_state, kinematic_parameters(pt.params, plant.inputs, du),  # noqa: E731
                                   np.zeros(3))[0]).ravel()
    return float(np.max(np.abs((f(u) - f(0 * u)) / s)))


def study(species: str) -> None:
    t0 = time.process_time()
    plant = build_plant(species)
    pt = per.periodic_trim(plant)
    print(f"\n## {species} (n = {plant.flap_frequency:g} Hz, trim variable {pt.variable})")
    unit, k = ("deg", 180 / np.pi) if pt.variable == "stroke_amplitude" else ("Hz", 1.0)
    print(f"periodic trim ({pt.steps_per_beat} steps): {pt.value * k:.4f} {unit} "
          f"(averaged {pt.averaged_value * k:.4f}, delta {pt.delta * k:+.4f}); stroke offset {np.degrees(pt.stroke_offset):+.5f} deg "
          f"(averaged {np.degrees(pt.averaged_stroke_offset):+.5f}); residual {pt.residual:.1e} "
          f"in {pt.iterations} iterations")
    print("in-beat peak-to-peak: " + ", ".join(f"{s} {pt.peak_to_peak[s]:.3g}" for s in ("u", "w", "q", "theta_b"))
          + "  [m/s, rad/s, rad]")
    analyses = {m: fq.floquet_analysis(plant, steps_per_beat=m) for m in STEPS}
    fa = analyses[fq.FLOQUET_STEPS_PER_BEAT]
    print(f"Floquet ({fa.steps_per_beat} steps): averaging valid: {fa.averaging_valid}")
    print("mode  name                          averaged λ/n        Floquet λ/n         |λ|/n   rel.diff  verdict")
    for m in fa.modes:
        verdict = "ok" if m.valid else ("STABILITY DIFFERS" if not m.agrees else "differs")
        print(f"{m.number:>4}  {m.name:<29} {c(m.averaged_nondimensional)}  {c(m.exponent_nondimensional)}  "
              f"{m.speed:.3f}  {100 * m.relative_difference:6.2f}%  {verdict}")
    for w in fa.warnings:
        print("warning:", w)
    for a, b in zip(STEPS, STEPS[1:]):
        change = max(abs(x.exponent - y.exponent) / abs(y.exponent)
                     for x, y in zip(analyses[a].modes, analyses[b].modes))
        print(f"convergence {a} -> {b} steps: largest relative change of an exponent {100 * change:.3f}%")
    gaps = []
    for f in FACTORS:
        modes = fq.compressed_analysis(plant, f, steps_per_beat=STEPS[0])
        gaps.append(max(abs(m.exponent - m.averaged_eigenvalue) for m in modes))
    print("compression k:    " + "  ".join(f"{f:>8d}" for f in FACTORS))
    print("max gap [1/s]:    " + "  ".join(f"{g:8.3g}" for g in gaps))
    print("k * gap [1/s]:    " + "  ".join(f"{f * g:8.3g}" for f, g in zip(FACTORS, gaps)))
    held = drift(plant, pt, hold_gain(plant, pt))
    free = drift(plant, pt, np.zeros((len(plant.inputs), 12)))
    print(f"400 beats from the orbit, held: worst |ν−ν0|/U {held[0]:.1e}, worst beat-mean speed/U {held[1]:.1e}; "
          f"open loop: within 1e-6 U for {free[2]} beats")
    print(f"split cycle 0.5 -> 0.5 + 1e-15: one-beat map jumps by {split_cycle_jump(plant, pt):.1e} (scaled)")
    print(f"CPU time {time.process_time() - t0:.1f} s")


def main(argv: list[str]) -> None:
    for species in argv or bundled_vehicles():
        study(species)


if __name__ == "__main__":
    main(sys.argv[1:])
