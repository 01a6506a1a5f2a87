#!/usr/bin/env python
"""Speed of the wingbeat-resolved model (b), and the resolution it needs.

Closed-loop verification simulates model (b), :class:`mavctl.dynamics.ResolvedDynamics`
(the nonlinear 6-DOF body driven by the instantaneous blade-element wrench), over
hundreds of wingbeats, many times.  This script

1. chooses a resolution (S strips per wing, M RK4 steps per beat) by a convergence
   study against a 4x finer run (4S, 4M), and
2. reports wingbeats simulated per CPU-second (``time.process_time``; median over
   repeats) for the CasADi ``beat`` function at that resolution, next to a plain numpy
   evaluation of the same model (a Python RK4 loop over
   :func:`mavctl.blade_element.wing_wrench`, :func:`mavctl.dynamics.airspeed` and
   :func:`mavctl.dynamics.rigid_body_rhs` on numpy values) in the same run, after
   checking that both give the same state after one beat.

Run ``python benchmarks/stroke_resolved.py`` (``--help`` for the options).

Chosen resolution
-----------------
**n_strips = 4, steps_per_beat = 18** (fruit fly): the cheapest candidate (cost S·M)
whose wingbeat-averaged response stays within 1% of the 4x finer run (16 strips,
72 steps) in all three scenarios below, over every horizon of 20 to 30 beats.
Recorded run (this script, default options; e as defined under "Metric")::

    S   M    pitch     velocity  control   worst     (K=30 only)
    4  12    4.63e-02  1.84e-02  2.18e-02  4.63e-02  1.79e-02
    4  13    1.53e-01  7.16e-02  1.45e-01  1.53e-01  1.39e-01
    4  14    2.38e-02  9.47e-03  1.14e-02  2.38e-02  9.63e-03
    4  16    1.35e-02  5.39e-03  8.13e-03  1.35e-02  7.86e-03
    4  18    8.25e-03  3.30e-03  6.88e-03  8.25e-03  6.68e-03   <- chosen
    4  20    5.32e-03  2.15e-03  5.99e-03  5.99e-03  5.83e-03
    6  18    8.25e-03  3.30e-03  6.88e-03  8.25e-03  6.68e-03

The speed measured in the same run (CasADi ``beat`` against the numpy loop) is in the
README's speed section.

Why:

* The error is set by the steps per beat.  The strip count hardly matters: the strips
  reproduce the wing's r̂1, r̂2, r̂3 exactly, and at hover the strip forces and moments
  are polynomials of degree ≤ 3 in the radius, so any S ≥ 4 (the minimum the strip
  model accepts) gives the hover wrench, and the trim, exactly (trimmed parameters at
  S = 4 and 16 agree to 3e-17); away from hover the Gauss–Jacobi rule converges fast:
  S = 6 instead of 4 at M = 18 changes the response by ≤ 2e-5.  S = 4 is the cheapest.
* M must be even, so that the stroke reversals of the symmetric trim (t̂ = 0 and 0.5,
  where the angle of attack has a kink) fall on step boundaries; RK4 is then 4th order
  inside each half-stroke (pitch scenario: error ÷ 2.5 from M = 16 to 20, (20/16)^4 =
  2.4).  Odd M puts a reversal inside a step: M = 13 is 6–13x worse than M = 14.
  Where the relative velocity reverses off the grid (body velocity, split-cycle input)
  the effective angle of attack jumps there and the convergence is slower.
* The horizon matters.  The periodic hover of model (b) at the (averaged-model) trim
  climbs slowly, w̄ ≈ 0.010 m/s, and the resolution error in that climb rate is what
  dominates the velocity group while the perturbation response is still small: the
  pitch scenario at M = 14 is within 1% at K = 30 beats (0.96%) but 2.4% at K = 20.
  The criterion is therefore taken over every horizon K = 20..30 (the range the issue
  suggests), which M = 18 meets with margin (worst 0.83%) and M = 16 does not (1.35%).
  (Down to K = 1 beat it needs M = 22: e = 1.6%, 1.1%, 0.7% at M = 18, 20, 22.)
* Larger excursions need more steps: with the control inputs ten times larger (1°,
  0.01; angles past 1 rad, rates near 50 rad/s) M = 18, 20, 24 give 1.6%, 1.3%, 0.9%.

Hence :class:`mavctl.dynamics.ResolvedDynamics` defaults to ``steps_per_beat=18`` and
recommends ``BladeElementModel(vehicle, n_strips=4)``.  Other vehicles may need other
resolutions: rerun this script (``--vehicle``, ``--candidates``).

Scenarios
---------
Each resolution is trimmed on its own strip model (``mavctl.trim.trim(vehicle, model)``),
then started on the *periodic hover orbit* of model (b) at that resolution: the state
at t̂ = 0 (u, v, w, p, q, r, φ_b, θ_b; ψ_b and the position are neutral and start at 0)
to which one beat at trim returns, found by Newton's method on ``beat`` with a
finite-difference Jacobian (CasADi's own Jacobian is NaN at x = 0, from atan2(0, 0) at
the reversal).  Starting at x = 0 instead would put the body off the orbit (q must
start near +6.8 rad/s for the beat-mean pitch rate to vanish), and the response would
be this start-up transient rather than the perturbation.  From the orbit, open loop,
no wind, for ``--scenario-beats`` (30) beats (the hover is unstable: the largest
Floquet multiplier is ≈ 1.06 per beat; the beat means stay below ≈ 0.2 rad and
10 rad/s):

* pitch: θ_b += 0.05 rad;
* velocity: (u, v, w) += (0.02, 0.02, 0.02) m/s (longitudinal and lateral);
* control: inputs (conventions §5) held at stroke_amplitude = 0.1°,
  stroke_amplitude_differential = 0.1°, stroke_offset = 0.1°,
  split_cycle_differential = 0.001.

Metric
------
Let x̄_k be the ``x_mean`` output of ``beat`` for beat k = 1, 2, … (the state averaged
over the beat) at resolution (S, M), and x̄ref_k the same at (4S, 4M).  For a horizon
of K beats and each group G of the attitude/velocity states — body velocity (u, v, w)
[m/s], body rates (p, q, r) [rad/s] and attitude (φ_b, θ_b, ψ_b) [rad] — ::

    e_G(K) = max_{k ≤ K} |x̄_k[G] − x̄ref_k[G]|₂ / max_{k ≤ K} |x̄ref_k[G]|₂

(grouping makes each ratio unit-free).  A scenario's relative difference is
e = max over G and over K = 20..30 (``--shortest-horizon``, ``--scenario-beats``) of
e_G(K); the "K=30 only" column takes K = 30 alone.  A resolution passes when every
scenario's e is ≤ 1%.  Candidates are ranked by cost S·M; the cheapest passing one is
chosen.
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
from pathlib import Path

import numpy as np

try:
    import mavctl  # noqa: F401
except ImportError:  # run from a source checkout without installing
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from mavctl import blade_element as be  # noqa: E402
from mavctl import dynamics as dyn  # noqa: E402
from mavctl.plant import kinematic_parameters  # noqa: E402
from mavctl.scales import DEG  # noqa: E402
from mavctl.signals import INPUTS, STATE_INDEX  # noqa: E402
from mavctl.simulators import ORBIT_STATES, periodic_orbit  # noqa: E402
from mavctl.trim import trim  # noqa: E402
from mavctl.vehicle import load_vehicle  # noqa: E402

#: The resolution recorded in the docstring (n_strips, steps_per_beat).
DOCUMENTED = (4, 18)
TOLERANCE = 0.01
REFINEMENT = 4
GROUPS = {"velocity": slice(0, 3), "rates": slice(3, 6), "attitude": slice(6, 9)}


def control_params(trim_params: np.ndarray, **inputs: float) -> np.ndarray:
    """The parameter vector :data:`mavctl.blade_element.PARAMETERS` for the §5 inputs about trim."""
    return kinematic_parameters(np.asarray(trim_params, dtype=float), INPUTS,
                                np.array([inputs.get(name, 0.0) for name in INPUTS]))


SCENARIOS = {
    "pitch": dict(state={"theta_b": 0.05}, inputs={}),
    "velocity": dict(state={"u": 0.02, "v": 0.02, "w": 0.02}, inputs={}),
    "control": dict(state={}, inputs={"stroke_amplitude": 0.1 * DEG, "stroke_amplitude_differential": 0.1 * DEG,
                                      "stroke_offset": 0.1 * DEG, "split_cycle_differential": 0.001}),
}


class Resolution:
    """Model (b) at one resolution: trim, periodic hover orbit, simulation."""

    _trims: dict = {}

    def __init__(self, vehicle, n_strips: int, steps_per_beat: int):
        self.vehicle, self.n_strips, self.steps_per_beat = vehicle, n_strips, steps_per_beat
        self.model = be.BladeElementModel(vehicle, n_strips=n_strips)
        key = (vehicle.name, n_strips)
        if key not in Resolution._trims:
            Resolution._trims[key] = be.parameter_vector(trim(vehicle, self.model).kinematics)
        self.params = Resolution._trims[key]
        self.dynamics = dyn.ResolvedDynamics(self.model, steps_per_beat=steps_per_beat)
        self.beat = self.dynamics.beat
        self._orbit = None

    def step(self, x, params, wind=np.zeros(3)):
        x_next, x_mean = self.beat(x, params, wind)
        return np.asarray(x_next).ravel(), np.asarray(x_mean).ravel()

    @property
    def orbit(self) -> np.ndarray:
        """State at t̂ = 0 of the periodic hover at trim (Newton, finite-difference Jacobian)."""
        if self._orbit is None:
            x = periodic_orbit(self.beat, self.params)
            r = self.step(x, self.params)[0][:ORBIT_STATES] - x[:ORBIT_STATES]
            if np.max(np.abs(r)) >= 1e-13:
                raise RuntimeError(f"periodic hover orbit not found at S={self.n_strips}, M={self.steps_per_beat}")
            self._orbit = x
        return self._orbit

    def scenario(self, name: str, n_beats: int) -> np.ndarray:
        """(n_beats, 12) beat means of a scenario."""
        spec = SCENARIOS[name]
        x = self.orbit.copy()
        for state, value in spec["state"].items():
            x[STATE_INDEX[state]] += value
        params = control_params(self.params, **spec["inputs"])
        means = []
        for _ in range(n_beats):
            x, x_mean = self.step(x, params)
            means.append(x_mean)
        return np.array(means)


def relative_difference(means: np.ndarray, reference: np.ndarray) -> dict[str, float]:
    """e_G per group over all the beats given (see the module docstring)."""
    return {g: float(np.max(np.linalg.norm(means[:, s] - reference[:, s], axis=1))
                     / np.max(np.linalg.norm(reference[:, s], axis=1))) for g, s in GROUPS.items()}


def horizon_difference(means: np.ndarray, reference: np.ndarray, shortest: int) -> float:
    """e of a scenario: max over groups and over the horizons K = shortest .. len(means)."""
    return max(max(relative_difference(means[:K], reference[:K]).values())
               for K in range(shortest, len(means) + 1))


# -- the plain numpy evaluation of model (b) ------------------------------------------------

class NumpyResolved:
    """``ResolvedDynamics.beat`` written as a Python RK4 loop over numpy evaluations."""

    def __init__(self, model: be.BladeElementModel, steps_per_beat: int):
        self.vehicle = model.vehicle
        self.radii, self.areas = np.asarray(model.strips.radii), np.asarray(model.strips.areas)
        self.options = dict(wing_base_height=model.vehicle.wing_base_height, air_density=model.vehicle.air_density,
                            neglect_base_translation=model.neglect_base_translation, force_model=model.force_model)
        self.steps_per_beat = steps_per_beat

    def rhs(self, x, phase: float, k, wind):
        """dx/dt̂ = ẋ / n at phase t̂."""
        nu = dyn.airspeed(x, wind)
        total = [0.0] * 6
        for _side, s, wing in k.wings():
            part = be.wing_wrench(phase, nu, wing, k.flap_frequency, s, self.radii, self.areas, **self.options)
            total = [a + b for a, b in zip(total, part)]
        return np.array(dyn.rigid_body_rhs(x, total, self.vehicle), dtype=float) / k.flap_frequency

    def beat(self, x, params, wind):
        M = self.steps_per_beat
        k = be.kinematics_from_vector(np.asarray(params, dtype=float))
        wind = np.asarray(wind, dtype=float)
        h = 1.0 / M
        x0 = x = np.asarray(x, dtype=float)
        inner = np.zeros_like(x0)
        for i, t0 in enumerate(np.arange(M) / M):
            t0 = float(t0)
            k1 = self.rhs(x, t0, k, wind)
            k2 = self.rhs(x + 0.5 * h * k1, t0 + 0.5 * h, k, wind)
            k3 = self.rhs(x + 0.5 * h * k2, t0 + 0.5 * h, k, wind)
            k4 = self.rhs(x + h * k3, t0 + 1.0 * h, k, wind)
            x = x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
            if i < M - 1:
                inner = inner + x
        return x, (0.5 * x0 + inner + 0.5 * x) / M


# -- timing ------------------------------------------------------------------------------

def wingbeats_per_second(beat, x0, params, wind, n_beats: int, repeats: int, restart: int) -> list[float]:
    """Wingbeats per CPU-second of chained simulation (restarted at x0 every ``restart`` beats)."""
    rates = []
    for _ in range(repeats):
        start = time.process_time()
        x = x0
        for i in range(n_beats):
            if i % restart == 0:
                x = x0
            x_next, _x_mean = beat(x, params, wind)
            x = np.asarray(x_next).ravel()
        elapsed = time.process_time() - start
        rates.append(n_beats / elapsed)
    return rates


def parse_resolution(text: str) -> tuple[int, int]:
    try:
        s, m = text.lower().split("x")
        return int(s), int(m)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected STRIPSxSTEPS, e.g. 4x16, got {text!r}") from None


def chosen_section() -> str:
    doc = __doc__
    start = doc.index("Chosen resolution")
    return doc[start:doc.index("Scenarios\n---------")].rstrip()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--vehicle", default="fruit_fly", help="vehicle name or file (default fruit_fly)")
    ap.add_argument("--candidates", type=lambda t: [parse_resolution(c) for c in t.split(",")],
                    default=[(4, 12), (4, 13), (4, 14), (4, 16), (4, 18), (4, 20), (6, 18)],
                    help="comma-separated STRIPSxSTEPS resolutions of the convergence study "
                         "(default 4x12,4x13,4x14,4x16,4x18,4x20,6x18)")
    ap.add_argument("--scenario-beats", type=int, default=30,
                    help="beats per convergence scenario: the longest horizon (default 30)")
    ap.add_argument("--shortest-horizon", type=int, default=20,
                    help="the shortest horizon K over which e is taken (default 20)")
    ap.add_argument("--resolution", type=parse_resolution, default=None,
                    help="time at this STRIPSxSTEPS instead of the one chosen by the study")
    ap.add_argument("--skip-convergence", action="store_true",
                    help="skip the study; time at --resolution or at the documented %dx%d" % DOCUMENTED)
    ap.add_argument("--repeats", type=int, default=7, help="timing repeats; the median is reported (default 7)")
    ap.add_argument("--beats", type=int, default=1000, help="CasADi beats per timing repeat (default 1000)")
    ap.add_argument("--numpy-beats", type=int, default=20, help="numpy beats per timing repeat (default 20)")
    ap.add_argument("--restart", type=int, default=25,
                    help="timed simulations restart from the initial state every this many beats (default 25)")
    args = ap.parse_args(argv)
    if not 1 <= args.shortest_horizon <= args.scenario_beats:
        ap.error('need 1 <= --shortest-horizon <= --scenario-beats')

    vehicle = load_vehicle(args.vehicle)
    print(f"Wingbeat-resolved model (b) of {vehicle.name}: {vehicle.flap_frequency:g} Hz")
    print()

    chosen = args.resolution
    if not args.skip_convergence:
        K0, K1 = args.shortest_horizon, args.scenario_beats
        print(f"Convergence: relative difference e of the beat means vs ({REFINEMENT}S, {REFINEMENT}M), "
              f"from the periodic hover orbit, open loop, over horizons K = {K0}..{K1} beats")
        print("  e = max over K and groups G of max_k<=K |xbar_k[G] - xref_k[G]| / max_k<=K |xref_k[G]|,")
        print("  G = (u,v,w), (p,q,r), (phi_b,theta_b,psi_b)")
        names = list(SCENARIOS)
        header = (f"{'S':>3} {'M':>4} " + " ".join(f"{n:>9}" for n in names)
                  + f" {'worst':>9}  {'pass':>4}   {f'(K={K1} only)':>12}")
        print(header)
        results = []
        for S, M in sorted(args.candidates, key=lambda r: (r[0] * r[1], r)):
            coarse = Resolution(vehicle, S, M)
            fine = Resolution(vehicle, REFINEMENT * S, REFINEMENT * M)
            errors, last = {}, {}
            for name in names:
                a, b = coarse.scenario(name, K1), fine.scenario(name, K1)
                errors[name] = horizon_difference(a, b, K0)
                last[name] = max(relative_difference(a, b).values())
            worst = max(errors.values())
            results.append((S, M, worst))
            print(f"{S:>3} {M:>4} " + " ".join(f"{errors[n]:>9.2e}" for n in names)
                  + f" {worst:>9.2e}  {'yes' if worst <= TOLERANCE else 'no':>4}   {max(last.values()):>12.2e}",
                  flush=True)
        passing = [(S, M) for S, M, worst in results if worst <= TOLERANCE]
        study_choice = passing[0] if passing else None
        print()
        if study_choice is None:
            print(f"No candidate is within {TOLERANCE:.0%}; refine --candidates.")
        else:
            print(f"Cheapest within {TOLERANCE:.0%} (cost S*M): n_strips={study_choice[0]}, "
                  f"steps_per_beat={study_choice[1]}"
                  + ("" if study_choice == DOCUMENTED else f"  (differs from the documented {DOCUMENTED})"))
        chosen = chosen or study_choice
        print()
    chosen = chosen or DOCUMENTED
    S, M = chosen

    # -- same state after one beat -----------------------------------------------------------
    res = Resolution(vehicle, S, M)
    reference = NumpyResolved(res.model, M)
    x0 = res.orbit.copy()
    x0 += np.array([0.01, -0.02, 0.015, 0.5, -0.8, 0.3, 0.02, -0.03, 0.01, 0.0, 0.0, 0.0])
    params = control_params(res.params, stroke_amplitude=0.5 * DEG, stroke_amplitude_differential=0.3 * DEG,
                            stroke_offset=-0.4 * DEG, split_cycle_differential=0.003)
    wind = np.array([0.1, -0.05, 0.02])
    xc, mc = res.step(x0, params, wind)
    xn, mn = reference.beat(x0, params, wind)
    d_next = float(np.linalg.norm(xc - xn) / np.linalg.norm(xn))
    d_mean = float(np.linalg.norm(mc - mn) / np.linalg.norm(mn))
    print(f"Check at n_strips={S}, steps_per_beat={M} (perturbed state, inputs and wind), one beat:")
    print(f"  |x_next(casadi) - x_next(numpy)| / |x_next| = {d_next:.2e}")
    print(f"  |x_mean(casadi) - x_mean(numpy)| / |x_mean| = {d_mean:.2e}")
    if not (d_next < 1e-9 and d_mean < 1e-9):
        print("  MISMATCH: the numpy and CasADi evaluations disagree")
        return 1
    print()

    # -- speed --------------------------------------------------------------------------------
    start_state, trim_params, no_wind = res.orbit.copy(), res.params, np.zeros(3)
    res.beat(start_state, trim_params, no_wind)  # warm up
    casadi_rates = wingbeats_per_second(res.beat, start_state, trim_params, no_wind,
                                        args.beats, args.repeats, args.restart)
    numpy_rates = wingbeats_per_second(reference.beat, start_state, trim_params, no_wind,
                                       args.numpy_beats, args.repeats, args.restart)
    c, n = statistics.median(casadi_rates), statistics.median(numpy_rates)
    print(f"Speed: wingbeats per CPU-second (time.process_time), median of {args.repeats} repeats "
          f"({args.beats} CasADi / {args.numpy_beats} numpy beats each)")
    rows = [("CasADi ResolvedDynamics.beat", c, casadi_rates), ("numpy RK4 loop (wing_wrench)", n, numpy_rates)]
    print(f"  {'implementation':<30} {'resolution':<12} {'wingbeats/s':>12} {'range':>19} {'vs numpy':>9}")
    for label, rate, all_rates in rows:
        spread = f"{min(all_rates):.0f}-{max(all_rates):.0f}"
        print(f"  {label:<30} {f'S={S}, M={M}':<12} {rate:>12.0f} {spread:>19} {rate / n:>8.1f}x")
    print()
    print(chosen_section())
    return 0


if __name__ == "__main__":
    sys.exit(main())
