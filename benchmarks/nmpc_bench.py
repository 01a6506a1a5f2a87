#!/usr/bin/env python
"""Solve time of the nonlinear MPC per sample, and how close its prediction model is.

:func:`bench_nmpc` runs the NMPC of a spec (default ``controllers/nmpc.toml``) in closed
loop on the plant's nonlinear averaged model (``AveragedDynamics(plant.model).beat``),
150 wingbeats from φ_b = θ_b = 0.1 rad per vehicle, and times every ``controller.step()``
with ``time.perf_counter`` (wall clock: the whole step — Python, conversions, the NLP
solve, the warm-start shift; the plant simulation is not timed).  One untimed run per
vehicle comes first (allocation, caches).  It returns the median and 99th percentile in
seconds and as a fraction of one fruit-fly wingbeat (1/218 s); ``benchmarks/mpc.py``
calls it.  ``python benchmarks/nmpc_bench.py`` prints them (``--help`` for options:
``--compare`` times the solver variants below, ``--accuracy`` prints the prediction-model
study quoted in :mod:`mavctl.controllers.nmpc`, ``--modes`` the closed-loop poles that
replace the open-loop modes 2 and 5).  First it compares the two ways of computing the
default real-time iteration in the same run (:func:`compare_paths`, ``--repeats`` alternating
rounds, 0: skip): sqpmethod itself (``NMPCController(direct=False)``, before) and the direct
iteration (:mod:`mavctl.controllers.nmpc.rti`, the default since issue 14, after).

Before / after (issue 14), this script's first lines, all four vehicles pooled (600 steps a
round), 5 alternating rounds, median of the round medians (and the rounds) in ms, the same
run; the machine shared (load 1–4)::

    path                                          median   rounds                              p99
    sqpmethod, hpipm (before)                     0.727    0.698 0.723 0.791 0.808 0.727       (3.2)
    direct real-time iteration, hpipm (after)     0.507    0.503 0.513 0.534 0.507 0.495       0.97
    speed-up                                      1.43x

An earlier run under more load: 0.741 → 0.529 ms (1.40×).  Where the direct iteration's time
goes (fruit fly, one warm-started step repeated, thread CPU time, minimum of 1500): the QP
(hpipm through CasADi's ``conic``, 3 interior-point iterations) ~0.21 ms — as much as in
sqpmethod, the floor of both; the QP data at the warm start (one SX function: ∇f, g, J, H and
the convergence test's numbers, ~35k operations) ~0.08 ms; f, g and ∇f + Jᵀλ at the new
iterate for sqpmethod's convergence test and status (reverse mode, ~22k operations) ~0.045
ms; Python (parameters, warm-start shift, input checks, integrators, and the cache misses
after each CasADi call) ~0.1 ms.  sqpmethod spends ~0.45 ms besides the QP (a second
Jacobian, the multipliers in p it computes for nothing, its bookkeeping and the DM
conversions).  Both give the same inputs (tests/test_nmpc_rti.py; bit for bit in these runs).
The table below was recorded with sqpmethod, before the direct iteration: its RTI rows
without jit now take the direct path.

Recorded on the development machine (2 cores, shared with other jobs while measured: the
p99 carries their noise), horizon 10, ``step()`` median / p99 in ms (and in fruit-fly
wingbeats, 4.587 ms).  First two rows: this script, all four vehicles pooled (600
steps); the per-step cost is the same for every vehicle (same problem size).  The others:
``--compare``, fruit fly, 150 steps::

    variant (sqpmethod, real-time iteration unless named)   median         p99
    hpipm, Gauss-Newton (controllers/nmpc.toml)             0.86 (0.19)    1.0  (0.22)
    the same, jit = true                                    0.55 (0.12)    0.73 (0.16)
    qrqp (the schema's default QP solver)                   1.75 (0.38)    1.96
    osqp                                                    1.83 (0.40)    2.27
    hpipm, exact Hessian (regularised)                      1.00 (0.22)    (5.2)
    hpipm, rate_limits = true                               0.98 (0.21)    1.23
    hpipm, integrator exponential-rk2                       2.07 (0.45)    (11)
    hpipm, integrator rk4                                   7.7  (1.7)     (12)
    hpipm, wrench_model "averaged" (4 strips x 4 nodes)     4.4  (0.97)    (12)
    hpipm, horizon 20                                       1.39 (0.30)    1.42
    qrqp, up to 50 SQP iterations (converged)               1.82 (0.40)    (12)
    ipopt, converged                                        3.7  (0.80)    (9.6)
    fatrop, converged (exact Hessian)                       3.1  (0.67)    3.2

(p99 in parentheses: inflated by other jobs on the machine during that run.)  Where the
default's time goes per step: the QP (hpipm; 208 variables, 168 rows) ~0.20 ms; two
evaluations of the constraint Jacobian (sqpmethod evaluates it again after the step)
~0.21 ms on CasADi's virtual machine, 0.02 ms compiled — hence the jit row; sqpmethod's
bookkeeping and the Python call ~0.3 ms.  The prediction model dominates the variants:
a constraint Jacobian costs ~5k operations per stage with the quadratic wrench and
exponential Euler, ~25k with rk4, ~30k with the 4 x 4 average.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np
from scipy.optimize import linear_sum_assignment

try:
    import mavctl  # noqa: F401
except ImportError:  # run from a source checkout without installing
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from mavctl.controllers import design  # noqa: E402
from mavctl.controllers.base import bryson_weights  # noqa: E402
from mavctl.controllers.lqr import lqr_gain  # noqa: E402
from mavctl.controllers.nmpc import NMPCController, averaged_wrench, prediction_model, quadratic_wrench  # noqa: E402
from mavctl.controllers.spec import ControllerSpec, load_spec  # noqa: E402
from mavctl.dynamics import AveragedDynamics  # noqa: E402
from mavctl.linear import submatrix  # noqa: E402
from mavctl.modes import modal_analysis  # noqa: E402
from mavctl.plant import Plant, build_plant, kinematic_parameters, mixer_matrix  # noqa: E402
from mavctl.signals import STATES  # noqa: E402

SPECIES: tuple[str, ...] = ("fruit_fly", "hawkmoth", "stalk_eyed_fly", "bumblebee")
#: One fruit-fly wingbeat [s] (218 Hz), the unit of the speed targets.
FRUIT_FLY_WINGBEAT = 1.0 / 218.0
I_PHI, I_THETA = STATES.index("phi_b"), STATES.index("theta_b")

#: Variants of ``--compare``: label -> [nmpc] overrides.
VARIANTS: dict[str, dict[str, Any]] = {
    "RTI hpipm (nmpc.toml)": {},
    "RTI hpipm jit": {"jit": True},
    "RTI qrqp": {"qpsol": "qrqp"},
    "RTI osqp": {"qpsol": "osqp"},
    "RTI hpipm exact Hessian": {"hessian": "exact"},
    "RTI hpipm exponential-rk2": {"integrator": "exponential-rk2"},
    "RTI hpipm rk4": {"integrator": "rk4"},
    "RTI hpipm averaged 4x4": {"wrench_model": "averaged"},
    "converged qrqp": {"qpsol": "qrqp", "max_iterations": 50},
    "ipopt converged": {"solver": "ipopt", "max_iterations": 100},
    "fatrop converged": {"solver": "fatrop", "max_iterations": 100},
    "RTI hpipm rate limits": {"rate_limits": True},
    "RTI hpipm horizon 20": {"horizon": 20},
}


def _spec(spec: str | ControllerSpec, overrides: dict[str, Any] | None) -> ControllerSpec:
    s = load_spec(spec)
    return dataclasses.replace(s, nmpc=dataclasses.replace(s.nmpc, **overrides)) if overrides else s


def _initial_state() -> np.ndarray:
    x = np.zeros(len(STATES))
    x[I_PHI] = x[I_THETA] = 0.1
    return x


def _run(controller, plant: Plant, beats: int) -> tuple[list[float], list[float], np.ndarray]:
    beat = AveragedDynamics(plant.model).beat
    controller.reset()
    x = _initial_state()
    step_times, solve_times = [], []
    for _ in range(beats):
        t0 = time.perf_counter()
        u = controller.step(x)
        step_times.append(time.perf_counter() - t0)
        solve_times.append(controller.last_solve_time)
        x = np.array(beat(x, kinematic_parameters(plant.trim_params, plant.inputs, u), np.zeros(3))).ravel()
    return step_times, solve_times, x


def bench_nmpc(species: tuple[str, ...] = SPECIES, spec: str | ControllerSpec = "nmpc",
               overrides: dict[str, Any] | None = None, beats: int = 150,
               plants: dict[str, Plant] | None = None, direct: bool = True,
               designs: dict[str, Any] | None = None) -> dict[str, Any]:
    """Time the NMPC's ``step()`` in closed loop; the numbers benchmarks/mpc.py prints.

    Parameters
    ----------
    species : vehicles to run (pooled in the summary)
    spec : controller spec, bundled name or path (default "nmpc")
    overrides : dict, optional — entries replacing the spec's ``[nmpc]`` ones (e.g. {"jit": True})
    beats : closed-loop wingbeats per vehicle
    plants : dict, optional — prebuilt plants by vehicle name
    direct : the direct real-time iteration where the spec allows it (False: sqpmethod itself,
        ``NMPCController(direct=False)``)
    designs : dict, optional — prebuilt NMPC designs by vehicle name (``overrides`` then unused)

    Returns
    -------
    dict with
        ``median_s``, ``p99_s``, ``max_s`` — per step() [s], all vehicles pooled;
        ``median_wingbeats``, ``p99_wingbeats`` — the same ÷ one fruit-fly wingbeat (1/218 s);
        ``solver_median_s`` — inside the NLP solver call only;
        ``steps``, ``fallbacks`` — counts;  ``settings`` — the [nmpc] table used;
        ``per_species`` — {vehicle: {median_s, p99_s, median_wingbeats, p99_wingbeats,
        fallbacks, final_state_max}}
    """
    s = _spec(spec, overrides)
    all_steps, all_solves, per, fallbacks = [], [], {}, 0
    for name in species:
        plant = (plants or {}).get(name) or build_plant(name, method=s.design_model)
        d = (designs or {}).get(name) or design(plant, s).design
        c = NMPCController(d, direct=direct)
        _run(c, plant, min(beats, 20))           # untimed warm-up
        steps, solves, x = _run(c, plant, beats)
        fallbacks += c.fallbacks
        all_steps += steps
        all_solves += solves
        st = np.array(steps)
        per[name] = {"median_s": float(np.median(st)), "p99_s": float(np.percentile(st, 99)),
                     "median_wingbeats": float(np.median(st) / FRUIT_FLY_WINGBEAT),
                     "p99_wingbeats": float(np.percentile(st, 99) / FRUIT_FLY_WINGBEAT),
                     "fallbacks": int(c.fallbacks), "final_state_max": float(np.abs(x).max())}
    st = np.array(all_steps)
    return {"controller": s.name, "settings": dataclasses.asdict(s.nmpc), "direct": bool(direct), "steps": int(st.size),
            "fallbacks": int(fallbacks),
            "median_s": float(np.median(st)), "p99_s": float(np.percentile(st, 99)), "max_s": float(st.max()),
            "median_wingbeats": float(np.median(st) / FRUIT_FLY_WINGBEAT),
            "p99_wingbeats": float(np.percentile(st, 99) / FRUIT_FLY_WINGBEAT),
            "solver_median_s": float(np.median(all_solves)), "per_species": per}


def compare_paths(species: tuple[str, ...] = SPECIES, spec: str | ControllerSpec = "nmpc", beats: int = 150,
                  repeats: int = 3, plants: dict[str, Plant] | None = None) -> dict[str, Any]:
    """The direct real-time iteration against sqpmethod (before, ``direct=False``), the same run:
    ``repeats`` alternating rounds of :func:`bench_nmpc`; per path the medians and p99s of the rounds
    and their median; ``speedup`` = sqpmethod's median ÷ the direct one's (of the round medians)."""
    rounds: dict[str, list[dict[str, Any]]] = {"sqpmethod": [], "direct": []}
    s = load_spec(spec)
    designs = {name: design((plants or {}).get(name) or build_plant(name, method=s.design_model), s).design
               for name in species}
    for _ in range(repeats):
        for label, direct in (("sqpmethod", False), ("direct", True)):
            rounds[label].append(bench_nmpc(species, s, beats=beats, plants=plants, direct=direct, designs=designs))
    out: dict[str, Any] = {}
    for label, rs in rounds.items():
        med = [r["median_s"] for r in rs]
        out[label] = {"median_s": float(np.median(med)), "p99_s": float(np.median([r["p99_s"] for r in rs])),
                      "round_medians_s": med, "fallbacks": [r["fallbacks"] for r in rs]}
    out["speedup"] = out["sqpmethod"]["median_s"] / out["direct"]["median_s"]
    return out


# -- prediction-model accuracy --------------------------------------------------------------

def prediction_accuracy(plant: Plant, spec: str | ControllerSpec = "nmpc", samples: int = 200,
                        seed: int = 0) -> dict[str, Any]:
    """How close the NMPC's prediction models are to the plant's averaged model (the module doc's study)."""


    s = load_spec(spec)
    v = plant.vehicle
    rng = np.random.default_rng(seed)
    p0, M = plant.trim_params, mixer_matrix(plant.inputs)
    m = len(plant.inputs)
    U, n, R = v.mean_flapping_speed, plant.flap_frequency, v.wing_length
    w = s.weights
    half = 0.5 * (plant.limits.upper - plant.limits.lower)
    box = np.concatenate([[w.velocity * U] * 3, [w.rate * n] * 3, w.input * half])
    norm = np.array([1, 1, 1, 1 / R, 1 / R, 1 / R]) / v.weight
    quad = quadratic_wrench(plant)
    coarse = averaged_wrench(plant, s.nmpc.n_strips, s.nmpc.points_per_halfstroke)

    def exact(z):
        return np.array(plant.model.averaged(z[:6], p0 + M @ z[6:])).ravel()

    out: dict[str, Any] = {"wrench_error": {}}
    for size in (0.5, 1.0, 2.0):
        err = {"linear": 0.0, "quadratic": 0.0, "averaged": 0.0}
        for _ in range(samples):
            z = size * box * rng.uniform(-1, 1, 6 + m)
            W = exact(z)
            err["linear"] = max(err["linear"], np.abs((quad.W0 + quad.J @ z - W) * norm).max())
            err["quadratic"] = max(err["quadratic"], np.abs((quad(z[:6], z[6:]) - W) * norm).max())
            err["averaged"] = max(err["averaged"],
                                  np.abs((np.array(coarse(z[:6], z[6:])).ravel() - W) * norm).max())
        out["wrench_error"][size] = err

    # Jacobians of the wrench at hover and at a perturbed point
    zs = ca.SX.sym("z", 6 + m)
    W_plant = plant.model.averaged(zs[:6], p0 + ca.mtimes(ca.DM(M), zs[6:]))
    jac = {"plant": ca.Function("jp", [zs], [ca.jacobian(W_plant, zs)]),
           "quadratic": ca.Function("jq", [zs], [ca.jacobian(quad(zs[:6], zs[6:]), zs)]),
           "averaged": ca.Function("ja", [zs], [ca.jacobian(coarse(zs[:6], zs[6:]), zs)])}
    zp = np.concatenate([[0.05 * U, -0.05 * U, 0.05 * U, 0.02 * n, -0.02 * n, 0.02 * n], 0.25 * half])
    out["jacobian_error"] = {}
    for label, z in (("hover", np.zeros(6 + m)), ("perturbed", zp)):
        Jp = np.array(jac["plant"](z)) * norm[:, None] * box[None, :]
        out["jacobian_error"][label] = {
            k: float(np.linalg.norm(np.array(jac[k](z)) * norm[:, None] * box[None, :] - Jp) / np.linalg.norm(Jp))
            for k in ("quadratic", "averaged")}

    # (A, B) of the averaged model vs the plant's blade-element linearization
    be_plant = build_plant(v.name, method="blade-element", model=plant.model, trim=plant.trim)
    sysd = be_plant.discrete(dt=s.sample_wingbeats * plant.dt)
    Ad, Bd = np.asarray(sysd.A), np.asarray(sysd.B)
    out["linearization_error"] = {}
    for label, over in (("quadratic", {}), ("averaged", {"wrench_model": "averaged"})):
        pm = prediction_model(plant, _spec(s, over))
        A, B = pm.linearize()
        out["linearization_error"][label] = {"A": float(np.linalg.norm(A - Ad) / np.linalg.norm(Ad)),
                                             "B": float(np.linalg.norm(B - Bd) / np.linalg.norm(Bd))}

    # 10-beat predictions along LQR recoveries from 0.1 rad in phi_b, theta_b
    Q, Rw = bryson_weights(plant, s, integral=False)
    K = lqr_gain(Ad, Bd, Q, Rw, plant.dt).K
    scale = 1 / np.sqrt(np.diag(Q))
    fine = AveragedDynamics(plant.model, steps_per_beat=8)
    x = _initial_state()
    traj, us = [x], []
    for _ in range(60):
        u = plant.limits.clip(-K @ x)
        us.append(u)
        x = np.array(fine.beat(x, kinematic_parameters(p0, plant.inputs, u), np.zeros(3))).ravel()
        traj.append(x)
    models = {"default": prediction_model(plant, s),
              "quadratic rk4": prediction_model(plant, _spec(s, {"integrator": "rk4"})),
              "quadratic exponential-rk2": prediction_model(plant, _spec(s, {"integrator": "exponential-rk2"})),
              "averaged exponential-euler": prediction_model(plant, _spec(s, {"wrench_model": "averaged"}))}
    out["horizon_error"] = {}
    for label, pm in list(models.items()) + [("linear", None)]:
        worst = 0.0
        for k0 in range(0, 50, 5):
            xp = [traj[k0]]
            for k in range(10):
                u = us[k0 + k]
                xp.append(Ad @ xp[-1] + Bd @ u if pm is None else np.array(pm.step(xp[-1], u)).ravel())
            worst = max(worst, np.abs((np.array(xp) - np.array(traj[k0:k0 + 11]))[:, :9] / scale[:9]).max())
        out["horizon_error"][label] = float(worst)
    return out


# -- the poles that replace modes 2 and 5 ---------------------------------------------------------

def replaced_modes(controller) -> dict[int, dict[str, complex]]:
    """Open-loop modes 2 and 5 of the linearized prediction model and the closed-loop poles they become.

    Both members of each open-loop pair are followed along the root locus of A − αBK,
    α = 0 → 1 (K: the NMPC's law near hover), so "replaces" is the continuous deformation
    of that open-loop pair; a pair may end as two real poles.  Returns {mode: {open_z,
    open_s_per_wingbeat, closed_z: [2], closed_s_per_wingbeat: [2]}}, s per wingbeat = λ/n.
    """


    pm = controller.prediction
    Ac = pm.continuous_jacobians[0]
    dt = controller.dt
    n = controller.plant.flap_frequency
    A, B = pm.linearize()
    k = len(controller.K[0]) - A.shape[0]
    Aa = np.block([[A, np.zeros((A.shape[0], k))], [dt * np.eye(k, A.shape[0], 9), np.eye(k)]]) if k else A
    Ba = np.vstack([B, np.zeros((k, B.shape[1]))])
    target = {}
    for sub in ("longitudinal", "lateral"):
        for mode in modal_analysis(submatrix(Ac, sub), sub, controller.plant.vehicle):
            if mode.number in (2, 5):
                target[mode.number] = mode.eigenvalue
    z = np.linalg.eigvals(Aa)
    tracked = {}
    for num, lam in target.items():   # both members of the pair
        i = int(np.argmin(np.abs(z - np.exp(lam * dt))))
        j = int(np.argmin(np.abs(z - np.exp(np.conj(lam) * dt)) + 1e9 * (np.arange(len(z)) == i)))
        tracked[num] = (i, j)
    for alpha in np.linspace(0, 1, 401)[1:]:
        zn = np.linalg.eigvals(Aa - alpha * Ba @ controller.K)
        rows, cols = linear_sum_assignment(np.abs(z[:, None] - zn[None, :]))
        perm = dict(zip(rows, cols))
        z = zn[[perm[i] for i in range(len(z))]]
    out = {}
    for num, lam in target.items():
        zc = sorted((complex(z[i]) for i in tracked[num]), key=lambda q: (-q.imag, -q.real))
        out[num] = {"open_z": complex(np.exp(lam * dt)), "open_s_per_wingbeat": complex(lam / n),
                    "closed_z": zc, "closed_s_per_wingbeat": [complex(np.log(q) / (dt * n)) for q in zc]}
    return out


def _fmt(z: complex) -> str:
    return f"{z.real:+.4f}{z.imag:+.4f}j"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--spec", default="nmpc", help="controller spec, bundled name or path (default nmpc)")
    ap.add_argument("--species", default=",".join(SPECIES), help="comma-separated vehicles")
    ap.add_argument("--beats", type=int, default=150, help="closed-loop wingbeats per vehicle")
    ap.add_argument("--jit", action="store_true", help="also time the spec with jit = true")
    ap.add_argument("--repeats", type=int, default=3,
                    help="alternating rounds of sqpmethod (before) and the direct real-time iteration (after)")
    ap.add_argument("--compare", action="store_true", help="time the solver variants (fruit fly)")
    ap.add_argument("--accuracy", action="store_true", help="print the prediction-model accuracy study")
    ap.add_argument("--modes", action="store_true", help="print the closed-loop poles replacing modes 2 and 5")
    args = ap.parse_args(argv)
    species = tuple(s for s in args.species.split(",") if s)
    plants = {s: build_plant(s, method=load_spec(args.spec).design_model) for s in species}

    def show(label, r):
        print(f"{label:34s} median {r['median_s'] * 1e3:6.3f} ms ({r['median_wingbeats']:.3f} wingbeats)   "
              f"p99 {r['p99_s'] * 1e3:6.3f} ms ({r['p99_wingbeats']:.3f})   solver median "
              f"{r['solver_median_s'] * 1e3:.3f} ms   steps {r['steps']}   fallbacks {r['fallbacks']}")

    print(f"NMPC step() time, closed loop from phi_b = theta_b = 0.1 rad, {args.beats} beats per vehicle; "
          f"one fruit-fly wingbeat = {FRUIT_FLY_WINGBEAT * 1e3:.3f} ms")
    if args.repeats > 0:
        cmp = compare_paths(species, args.spec, args.beats, args.repeats, plants)
        for label in ("sqpmethod", "direct"):
            c = cmp[label]
            print(f"{label + (' (before)' if label == 'sqpmethod' else ' RTI (after)'):34s} median "
                  f"{c['median_s'] * 1e3:6.3f} ms   p99 {c['p99_s'] * 1e3:6.3f} ms   rounds "
                  + " ".join(f"{m * 1e3:.3f}" for m in c["round_medians_s"]) + f"   fallbacks {c['fallbacks']}")
        print(f"{'speed-up (median of round medians)':34s} {cmp['speedup']:.2f}x")
    r = bench_nmpc(species, args.spec, beats=args.beats, plants=plants)
    show(f"{args.spec} ({', '.join(species)})", r)
    for name, p in r["per_species"].items():
        print(f"    {name:16s} median {p['median_s'] * 1e3:6.3f} ms  p99 {p['p99_s'] * 1e3:6.3f} ms  "
              f"fallbacks {p['fallbacks']}  final max|x| {p['final_state_max']:.2e}")
    if args.jit:
        show(f"{args.spec} + jit", bench_nmpc(species, args.spec, {"jit": True}, args.beats, plants))
    if args.compare:
        first = species[0]
        for label, over in VARIANTS.items():
            show(label, bench_nmpc((first,), args.spec, over, args.beats, plants))
    if args.accuracy:
        for name in species:
            a = prediction_accuracy(plants[name], args.spec)
            print(f"\n{name}: wrench error (max over components, / mg and / mg R) at random points")
            for size, e in a["wrench_error"].items():
                print(f"    {size:3.1f} box: linear {e['linear']:.2e}  quadratic {e['quadratic']:.2e}  "
                      f"averaged {e['averaged']:.2e}")
            for label, e in a["jacobian_error"].items():
                print(f"    dW/dz at {label}: quadratic {e['quadratic']:.2e}  averaged {e['averaged']:.2e}")
            for label, e in a["linearization_error"].items():
                print(f"    (A, B) of the {label} prediction model vs the plant's: A {e['A']:.2e}  B {e['B']:.2e}")
            print("    10-beat prediction error (/ Bryson box) along LQR recoveries: "
                  + "  ".join(f"{k} {v:.2e}" for k, v in a["horizon_error"].items()))
    if args.modes:
        print("\nclosed-loop poles replacing modes 2 and 5 (z-plane; s per wingbeat = ln z)")
        for name in species:
            c = design(plants[name], args.spec)
            for num, d in sorted(replaced_modes(c).items()):
                zc, sc = d["closed_z"], d["closed_s_per_wingbeat"]
                print(f"    {name:16s} mode {num}: open z {_fmt(d['open_z'])}  s/n {_fmt(d['open_s_per_wingbeat'])}"
                      f"  ->  closed z {', '.join(_fmt(q) for q in zc)}  s/n {', '.join(_fmt(q) for q in sc)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
