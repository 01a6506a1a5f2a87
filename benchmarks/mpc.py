#!/usr/bin/env python
"""Solve time per sample of the model-predictive controllers, as a fraction of a wingbeat.

Linear MPC (:mod:`mavctl.controllers.mpc`, spec ``controllers/mpc.toml``: horizon 20,
the full 12-state plant with 3 position integrators, 4 inputs; condensed QP of 120
variables and 196 rows solved by OSQP with warm starts) in a closed loop on the
ZOH-discretised fruit-fly plant (``plant.discrete()``), started from a perturbation of
the unstable modes (φ_b = θ_b = 10°, which saturates the inputs and rate limits for
the first wingbeats), for ``--steps`` samples.  Per sample it records the wall-clock
time of ``controller.step(x)`` (``time.perf_counter``: everything the closed-loop
simulator pays, Python included) and OSQP's own ``solve_time``.

In the same run the same MPC is formulated plainly in cvxpy — states and inputs as
variables in SI units, the dynamics as equality constraints, the initial state and the
previous input as parameters (DPP, so cvxpy canonicalises once), OSQP through cvxpy
with the same tolerances and warm starts — and run in its own closed loop from the same
perturbation (its integrators are plain: ξ⁺ = ξ + dt·(x, y, z); mavctl's controller
also turns the position error into the heading frame, a second-order difference
here).  The table gives median and p99 over the samples, in µs and as a fraction of
one fruit-fly wingbeat (1/218 s), and the speed-up of mavctl over cvxpy.

Run ``python benchmarks/mpc.py`` (``--help`` for the options).  The closed loops are
deterministic; each method runs one warm-up loop and ``--repeats`` (3) measured ones, and
a sample's time is its minimum over the repeats, which removes the preemptions of a
shared machine (the load average is printed with the table) but not its slowness.

Recorded run
------------
Default options, on the development machine (a 2-vCPU VM, load average ≈ 2.9, where a
plain Python loop runs 2–3 times slower than on a current desktop)::

    method                          median     p99  solver med  solver p99  med/beat  p99/beat  iter med/max
    linear MPC (mavctl, OSQP)      105.8µs   192µs     15.8µs      102µs     2.31%     4.19%       1/212
      of which: the 3 OSQP calls    51.0µs    64µs     15.1µs       24µs     1.11%     1.39%         1/1
    same MPC, plain cvxpy (OSQP)  5317.1µs  5984µs    629.6µs     1230µs   115.91%   130.45%          -

cvxpy is 50 times slower (and its first solve, which compiles the problem, takes
250 ms).  The target median ≤ 100 µs is missed on this machine by ~6%.  What limits it
is Python, not the QP: near hover the shifted warm start is the optimum and OSQP stops
after one iteration (16 µs of its own time); the three osqp-python calls around it
(``update``, ``warm_start``, ``solve``: argument checks, constant look-ups, building the
result namespace) take another ~35 µs, and mavctl's ~25 numpy operations per sample
and the base class's error and integrator helpers (~11 µs) the remaining ~55 µs.  The
p99 comes from the first wingbeats of the transient, where inputs and rate limits
saturate and ADMM needs up to ~200 iterations (termination checked every iteration).
The tolerance of ``controllers/mpc.toml`` (1e-5) matters: at 1e-7 the steps after the
transient, where the heading-frame rotation of the position error (base class) makes
the plant differ slightly from the prediction model, take ~10 iterations instead of 1
(median over the first 100 samples 237 µs instead of 106 µs).

Adding a controller: write a ``bench_<name>(...) -> Timing`` next to
:func:`bench_linear_mpc` and append its result to the list in :func:`main`; the table
and its comparison column take any number of rows.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import osqp

try:
    import mavctl  # noqa: F401
except ImportError:  # run from a source checkout without installing
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from mavctl.controllers import design  # noqa: E402
from mavctl.controllers.base import INTEGRATED  # noqa: E402
from mavctl.controllers.mpc import BOUNDED, MPCController  # noqa: E402
from mavctl.plant import Plant, build_plant  # noqa: E402
from mavctl.signals import STATES  # noqa: E402

#: One fruit-fly wingbeat [s] (n = 218 Hz, Table II of Cheng & Deng 2011).
FRUIT_FLY_WINGBEAT = 1.0 / 218.0
DEG = math.pi / 180.0
#: The median target per sample of the linear MPC [s].
TARGET_MEDIAN = 1e-4


@dataclass(frozen=True)
class Timing:
    """Per-sample timings of one method.

    name : str
    wall : array [s] — wall clock per sample (``time.perf_counter``)
    solver : array [s] or None — the QP solver's own time per sample
    iterations : array or None — solver iterations per sample
    note : str — anything the reader of the table needs (failures, set-up cost)
    part : bool — the row measures a part of the row above
    """

    name: str
    wall: np.ndarray
    solver: np.ndarray | None = None
    iterations: np.ndarray | None = None
    note: str = ""
    part: bool = False  # a part of the row above (no comparison column)

    @staticmethod
    def stats(samples: np.ndarray | None) -> tuple[float, float]:
        if samples is None or len(samples) == 0:
            return math.nan, math.nan
        return float(np.median(samples)), float(np.percentile(samples, 99))


def perturbation(attitude: float = 10 * DEG) -> np.ndarray:
    """φ_b = θ_b = ``attitude``: both unstable oscillations (modes 2 and 5) excited."""
    x0 = np.zeros(len(STATES))
    x0[STATES.index("phi_b")] = x0[STATES.index("theta_b")] = attitude
    return x0


def discrete_plant(plant: Plant, dt: float) -> tuple[np.ndarray, np.ndarray]:
    sysd = plant.discrete(dt=dt)
    return np.asarray(sysd.A), np.asarray(sysd.B)


# -- linear MPC (mavctl, OSQP) -------------------------------------------------------------

def bench_linear_mpc(plant: Plant, spec: str = "mpc", steps: int = 300, x0: np.ndarray | None = None,
                     repeats: int = 3) -> tuple[Timing, MPCController]:
    """mavctl's linear MPC in a closed loop on ``plant.discrete()``; returns (timing, controller).

    The loop is deterministic (``reset()``); it runs once to warm up and ``repeats`` times
    measured, and each sample's time is its minimum over the repeats (what the sample
    costs, without the preemptions of a shared machine).
    """
    controller = design(plant, spec)
    Ad, Bd = discrete_plant(plant, controller.dt)
    x0 = perturbation() if x0 is None else x0
    wall, solver = np.full((repeats, steps), np.inf), np.full((repeats, steps), np.inf)
    for run in range(-1, repeats):            # run −1 warms caches up
        controller.reset()
        x = x0.copy()
        iterations = []
        for k in range(steps):
            t0 = time.perf_counter()
            u = controller.step(x)
            t1 = time.perf_counter()
            last = controller.last
            if run >= 0:
                wall[run, k], solver[run, k] = t1 - t0, last.solve_time
            iterations.append(last.iterations)
            x = Ad @ x + Bd @ u
    note = f"{controller.fallbacks} fallbacks, {controller.inaccurate} inaccurate; final |x|∞ {np.abs(x).max():.1e}"
    return (Timing("linear MPC (mavctl, OSQP)", wall.min(axis=0), solver.min(axis=0), np.array(iterations), note),
            controller)


def bench_osqp_calls(controller: MPCController, repeats: int = 2000) -> Timing:
    """The floor under :func:`bench_linear_mpc`: the three osqp-python calls of one sample
    (``update(q, l, u)``, ``warm_start(x, y)``, ``solve()``) on the controller's QP, warm-started
    at the optimum so that OSQP stops after one iteration, without the controller around them."""

    qp = controller.qp
    solver = osqp.OSQP()
    q, lower, upper = np.zeros(qp.n_variables), qp.lower.copy(), qp.upper.copy()
    solver.setup(qp.P, q, qp.A, lower, upper, **controller.settings)
    e = np.zeros(qp.n_states)
    e[STATES.index("theta_b")] = 1 * DEG
    g = qp.G @ e
    q[:qp.n_v] = g[:qp.n_v]
    lower[qp.attitude_rows] -= g[qp.n_v:qp.n_tail]
    upper[qp.attitude_rows] -= g[qp.n_v:qp.n_tail]
    solver.update(q=q, l=lower, u=upper)
    res = solver.solve(raise_error=False)
    x, y = res.x, res.y
    wall, own, iterations = [], [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        solver.update(q=q, l=lower, u=upper)
        solver.warm_start(x=x, y=y)
        res = solver.solve(raise_error=False)
        wall.append(time.perf_counter() - t0)
        own.append(res.info.solve_time)
        iterations.append(res.info.iter)
    return Timing("  of which: the 3 OSQP calls", np.array(wall), np.array(own), np.array(iterations),
                  "update + warm_start + solve through osqp-python at the optimum (1 iteration), "
                  f"{repeats} repeats; the rest of a sample is mavctl's Python", part=True)


# -- the same MPC, written plainly in cvxpy -------------------------------------------------

def cvxpy_mpc(controller: MPCController):
    """The controller's QP as a plain cvxpy problem: ``(problem, x0 parameter, u_prev parameter, U)``.

    States and inputs are variables, the dynamics equality constraints.  They are scaled
    by their Bryson scales (x̃ = x √Q_ii, ũ = u √R_jj): in SI the weights span ten decades
    and OSQP reaches no solution within the iteration limit at these tolerances.  The
    parameters x0 and u_prev and the variable U stay in SI.
    """
    import cvxpy as cp

    plant, d = controller.plant, controller.design
    A, B, dt = controller.design_model()
    Q, R, P = d.Q, d.R, d.P
    mpc = d.options
    N, (nx, m) = mpc.horizon, B.shape
    lim = plant.limits
    sx, su = 1 / np.sqrt(np.diag(Q)), 1 / np.sqrt(np.diag(R))
    As, Bs = A * sx / sx[:, None], B * su / sx[:, None]
    Ps = P * np.outer(sx, sx)
    Ps = 0.5 * (Ps + Ps.T)
    rate = lim.per_beat(dt) / su
    lo, hi = lim.lower / su, lim.upper / su
    att = [STATES.index(s) for s in BOUNDED]
    b = mpc.attitude_bound / sx[att]
    rho = mpc.soft_penalty

    X = cp.Variable((nx, N + 1))
    V = cp.Variable((m, N))
    E = cp.Variable((len(att), N))            # bound violation as a fraction of the bound
    x0 = cp.Parameter(nx)
    u_prev = cp.Parameter(m)
    cost = cp.quad_form(X[:, N], Ps) + rho * cp.sum_squares(E)
    constraints = [X[:, 0] == cp.multiply(1 / sx, x0)]
    for k in range(N):
        cost += cp.sum_squares(X[:, k]) + cp.sum_squares(V[:, k])
        constraints += [X[:, k + 1] == As @ X[:, k] + Bs @ V[:, k],
                        V[:, k] >= lo, V[:, k] <= hi,
                        cp.abs(V[:, k] - (cp.multiply(1 / su, u_prev) if k == 0 else V[:, k - 1])) <= rate,
                        cp.abs(X[att, k + 1] - cp.multiply(b, E[:, k])) <= b]
    U = cp.multiply(su[:, None], V)
    return cp.Problem(cp.Minimize(cost), constraints), x0, u_prev, U


def bench_cvxpy(controller: MPCController, steps: int = 300, x0: np.ndarray | None = None,
                repeats: int = 3) -> Timing:
    """The cvxpy formulation in its own closed loop (plain integrators), OSQP through cvxpy;
    per-sample minimum over ``repeats`` measured loops after one warm-up loop."""
    import cvxpy as cp

    plant, mpc = controller.plant, controller.design.options
    problem, x0_par, u_prev_par, U = cvxpy_mpc(controller)
    Ad, Bd = discrete_plant(plant, controller.dt)
    pos = [STATES.index(s) for s in INTEGRATED]
    options = dict(solver=cp.OSQP, warm_start=True, eps_abs=mpc.tolerance, eps_rel=mpc.tolerance,
                   max_iter=mpc.max_iterations, polish=False)
    x0 = perturbation() if x0 is None else x0
    t0 = time.perf_counter()
    x0_par.value, u_prev_par.value = np.zeros(x0_par.shape), np.zeros(u_prev_par.shape)
    problem.solve(**options)                  # compiles the problem (DPP) once
    compile_time = time.perf_counter() - t0
    failures, statuses = 0, set()
    lim, rate = plant.limits, plant.limits.per_beat(controller.dt)
    wall, solver = np.full((repeats, steps), np.inf), np.full((repeats, steps), np.inf)
    for run in range(-1, repeats):
        x, xi, u_prev = x0.copy(), np.zeros(len(pos)), np.zeros(U.shape[0])
        for k in range(steps):
            x0_par.value = np.concatenate([x, xi]) if controller.integral else x
            u_prev_par.value = u_prev
            t0 = time.perf_counter()
            problem.solve(**options)
            t1 = time.perf_counter()
            if run >= 0:
                wall[run, k] = t1 - t0
                solver[run, k] = problem.solver_stats.solve_time or math.nan
            if problem.status not in ("optimal", "optimal_inaccurate") or U.value is None:
                failures += run == repeats - 1
                statuses.add(problem.status)
                u = np.clip(-controller.K @ x0_par.value, np.maximum(lim.lower, u_prev - rate),
                            np.minimum(lim.upper, u_prev + rate))  # the saturated LQR law
            else:
                u = U.value[:, 0]
            if controller.integral:
                xi = xi + controller.dt * x[pos]
            u_prev = u
            x = Ad @ x + Bd @ u
    failed = f"{failures} solves not optimal" + (f" ({', '.join(sorted(statuses))}; saturated LQR used)"
                                                  if failures else "")
    note = f"first solve (compiles) {compile_time * 1e3:.0f} ms; {failed}; final |x|∞ {np.abs(x).max():.1e}"
    return Timing("same MPC, plain cvxpy (OSQP)", wall.min(axis=0), solver.min(axis=0), None, note)


# -- the table ------------------------------------------------------------------------------

def format_table(rows: list[Timing], wingbeat: float = FRUIT_FLY_WINGBEAT) -> str:
    head = (f"{'method':32} {'median':>9} {'p99':>9} {'solver med':>10} {'solver p99':>10} "
            f"{'med/beat':>9} {'p99/beat':>9} {'iter med/max':>12} {'vs row 1':>8}")
    lines = [head, "-" * len(head)]
    base = Timing.stats(rows[0].wall)[0]  # the comparison column divides by this
    for r in rows:
        med, p99 = Timing.stats(r.wall)
        smed, sp99 = Timing.stats(r.solver)
        it = "-" if r.iterations is None else f"{np.median(r.iterations):.0f}/{np.max(r.iterations):.0f}"
        ratio = "-" if r.part else f"{med / base:.1f}x"
        lines.append(f"{r.name:32} {med * 1e6:7.1f}µs {p99 * 1e6:7.0f}µs {smed * 1e6:8.1f}µs {sp99 * 1e6:8.0f}µs "
                     f"{med / wingbeat:9.2%} {p99 / wingbeat:9.2%} {it:>12} {ratio:>8}")
    lines.append("(median and p99 over the samples of a closed loop, each sample's time its minimum over the repeats; "
                 "wall clock of one controller step; "
                 "solver: the QP solver's own time; /beat: of one fruit-fly wingbeat, 1/218 s; "
                 "vs row 1: median of the row over the first row's, i.e. how many times slower)")
    for r in rows:
        if r.note:
            lines.append(f"  {r.name}: {r.note}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--vehicle", default="fruit_fly", help="bundled vehicle name or file (default fruit_fly)")
    ap.add_argument("--spec", default="mpc", help="linear MPC spec (default: controllers/mpc.toml)")
    ap.add_argument("--steps", type=int, default=300, help="closed-loop samples per method (default 300)")
    ap.add_argument("--attitude", type=float, default=10.0, help="initial φ_b = θ_b [deg] (default 10)")
    ap.add_argument("--repeats", type=int, default=3,
                    help="measured closed loops per method; a sample's time is its minimum (default 3)")
    ap.add_argument("--no-cvxpy", action="store_true", help="skip the cvxpy baseline")
    ap.add_argument("--no-nmpc", action="store_true", help="skip the nonlinear MPC")
    ap.add_argument("--nmpc-beats", type=int, default=150, help="closed-loop wingbeats of the NMPC run (default 150)")
    args = ap.parse_args(argv)

    plant = build_plant(args.vehicle)
    x0 = perturbation(args.attitude * DEG)
    rows: list[Timing] = []
    linear, controller = bench_linear_mpc(plant, args.spec, args.steps, x0, args.repeats)
    rows.append(linear)
    rows.append(bench_osqp_calls(controller))
    if not args.no_cvxpy:
        rows.append(bench_cvxpy(controller, args.steps, x0, args.repeats))
    # further controllers (NMPC, …): rows.append(bench_<name>(...))

    qp = controller.qp
    load = ", ".join(f"{v:.2f}" for v in os.getloadavg())
    print(f"{plant.vehicle.name}: linear MPC '{controller.name}', horizon {qp.horizon}, "
          f"{qp.n_states} states ({len(STATES)} + {qp.n_states - len(STATES)} integrators), {qp.n_inputs} inputs; "
          f"QP {qp.n_variables} variables × {qp.n_rows} rows; {args.steps} closed-loop samples from "
          f"φ_b = θ_b = {args.attitude:g}°; wingbeat of this vehicle {plant.dt * 1e3:.3f} ms")
    print(f"load average {load} on {os.cpu_count()} CPUs\n")
    print(format_table(rows))
    med = Timing.stats(linear.wall)[0]
    verdict = "met" if med <= TARGET_MEDIAN else "NOT met"
    print(f"\ntarget: linear MPC median ≤ {TARGET_MEDIAN * 1e6:.0f} µs per sample — {verdict} "
          f"({med * 1e6:.1f} µs, {med / FRUIT_FLY_WINGBEAT:.1%} of a fruit-fly wingbeat)")
    if not args.no_nmpc:
        sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
        from nmpc_bench import bench_nmpc

        nm = bench_nmpc(species=(plant.vehicle.name,), beats=args.nmpc_beats,
                        plants={plant.vehicle.name: build_plant(plant.vehicle, method="analytical",
                                                                model=plant.model, trim=plant.trim)})
        print(f"\nnonlinear MPC (CasADi, {nm['settings'].get('solver')}/{nm['settings'].get('qpsol')}, "
              f"horizon {nm['settings'].get('horizon')}, {nm['steps']} closed-loop samples from "
              f"φ_b = θ_b = 0.1 rad on the averaged model):")
        print(f"  median {nm['median_s'] * 1e3:.3f} ms ({nm['median_wingbeats']:.1%} of a fruit-fly wingbeat), "
              f"p99 {nm['p99_s'] * 1e3:.3f} ms ({nm['p99_wingbeats']:.1%}), solver median "
              f"{nm['solver_median_s'] * 1e3:.3f} ms, {nm['fallbacks']} fallbacks; "
              f"{nm['median_s'] / med:.1f}x the linear MPC's median")
        ok = nm["median_s"] < FRUIT_FLY_WINGBEAT
        print(f"target: NMPC median below one fruit-fly wingbeat ({FRUIT_FLY_WINGBEAT * 1e3:.2f} ms), aiming for 1 ms "
              f"— {'met' if ok else 'NOT met'}{' (and below 1 ms)' if nm['median_s'] <= 1e-3 else ''}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
